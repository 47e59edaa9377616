"""Laser profiler model: points on the true surfaces, range, occlusion, deposits, seeds."""

from pathlib import Path

import numpy as np
import pytest

from weld_core.conversions import pointcloud2_to_profile, profile_to_pointcloud2, seconds_to_stamp
from weld_core.frames import Pose
from weld_sim.calibration import CellCalibration
from weld_sim.profiler_kernel import cut_in_sensor
from weld_sim.profiler_model import ProfilerModel, ProfilerSpec
from weld_sim.scene import load_scene, random_scene
from weld_sim.welder_model import WelderModel
from weld_sim.workpiece import surface_height_mm

PAPER = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'paper_three_joints.yaml'
CAL = CellCalibration()


def initial_sensor_pose(joint, dx_mm=0.0, dy_mm=0.0, lift_mm=0.0):
    """The sensor at the paper's initial torch pose (A 90, B 80, C 0 in {W}) over a joint."""
    tcp = joint.qr_pose() @ Pose.from_kuka(dx_mm, dy_mm, lift_mm, 90.0, 80.0, 0.0)
    return tcp @ CAL.hand_laser


def residuals(joint, sensor, profile, deposits=None):
    v = profile.valid
    pts = sensor.transform_points(np.stack([profile.x_mm[v], np.zeros(v.sum()),
                                            profile.z_mm[v]], axis=1))
    local = joint.seam_pose.inverse().transform_points(pts)
    grid = None if deposits is None else deposits[joint.sequence]
    h = surface_height_mm(joint, grid, local[:, 0], local[:, 1])
    return local[:, 2] - h, local


@pytest.fixture(scope='module')
def scene():
    return load_scene(PAPER, seed=4)


def test_noise_free_points_lie_exactly_on_the_true_surfaces(scene):
    model = ProfilerModel(scene)
    for joint in scene.joints:
        sensor = initial_sensor_pose(joint, dx_mm=-17.0)
        profile = model.render(sensor, None, None)
        assert profile.x_mm.size == 1280
        res, local = residuals(joint, sensor, profile)
        assert profile.valid.sum() > 1000
        # vertical root faces make the height field ambiguous exactly at the wall
        on_face = np.abs(np.abs(local[:, 0]) - joint.groove.root_gap_mm / 2.0) < 1e-6
        assert np.abs(res[~on_face]).max() < 1e-6
        # the profile crosses the groove: it sees the backing through the gap
        assert np.any(np.abs(local[:, 2]) < 1e-6)


def test_noisy_points_lie_on_the_surfaces_within_the_noise(scene):
    model = ProfilerModel(scene)
    rng = np.random.default_rng(7)
    joint = scene.joints[0]
    sensor = initial_sensor_pose(joint, dx_mm=-17.0)
    res, _ = residuals(joint, sensor, model.render(sensor, None, rng))
    inliers = np.abs(res) < 5 * 0.02 * 1.1
    assert inliers.mean() > 0.99               # only a few specular outliers
    assert np.std(res[inliers]) == pytest.approx(0.02, rel=0.25)


def test_measuring_range_and_the_drivers_lost_points(scene):
    model = ProfilerModel(scene)
    joint = scene.joints[0]
    spec = model.spec
    profile = model.render(initial_sensor_pose(joint), None, None)
    assert not profile.valid[-2:].any()
    z = profile.z_mm[profile.valid]
    assert z.min() >= spec.z_start_mm and z.max() <= spec.z_end_mm
    # the line is 83.1 mm long at 190 mm and 143.5 mm at 455 mm
    slopes = spec.ray_slopes
    assert (slopes[-1] * (spec.z_start_mm - spec.apex_z_mm) * 2) == pytest.approx(83.1)
    assert (slopes[-1] * (spec.z_end_mm - spec.apex_z_mm) * 2) == pytest.approx(143.5)
    # lifted by 250 mm the plates are beyond the range: nothing valid
    far = model.render(initial_sensor_pose(joint, lift_mm=250.0), None, None)
    assert far.valid.sum() == 0


def test_walls_occlude_a_receiver_looking_across_the_groove(scene):
    joint = scene.joints[0]
    sensor = initial_sensor_pose(joint, dx_mm=-17.0)
    plain = ProfilerModel(scene).render(sensor, None, None)
    sideways = ProfilerModel(scene, ProfilerSpec(receiver_offset_mm=(-400.0, 0.0, 20.0)))
    occluded = sideways.render(sensor, None, None)
    lost = plain.valid & ~occluded.valid
    assert lost.sum() > 10
    # the lost points are on the groove walls and floor, not on the plate tops
    _, local = residuals(joint, sensor, plain)
    lost_local = local[lost[plain.valid]]
    half_top = joint.groove.top_width_mm() / 2.0
    assert np.all(np.abs(lost_local[:, 0]) <= half_top + 0.1)


def test_the_profile_sees_the_welders_deposit(scene):
    joint = scene.joints[0]
    welder = WelderModel(scene)
    y_w = joint.qr_in_seam().position_mm[1]
    welder.deposit_volume(joint.sequence, y_w - 40, y_w + 80, 0.0, 120 * 17.85)
    sensor = initial_sensor_pose(joint, dx_mm=-17.0)
    model = ProfilerModel(scene)
    profile = model.render(sensor, welder.deposits, None)
    res, local = residuals(joint, sensor, profile, welder.deposits)
    assert np.abs(res).max() < 1e-6
    bottom = local[np.abs(local[:, 0]) < 0.5, 2]
    groove = joint.groove.at(float(np.median(local[:, 1])))
    assert bottom.min() == pytest.approx(groove.fill_height_for_area_mm(17.85), abs=0.3)


def test_same_seed_same_profile_and_driver_layout(scene):
    model = ProfilerModel(scene)
    sensor = initial_sensor_pose(scene.joints[1], dx_mm=-17.0)
    a = model.render(sensor, None, np.random.default_rng(3))
    b = model.render(sensor, None, np.random.default_rng(3))
    c = model.render(sensor, None, np.random.default_rng(4))
    np.testing.assert_array_equal(a.z_mm, b.z_mm)
    assert not np.array_equal(np.nan_to_num(a.z_mm), np.nan_to_num(c.z_mm))
    msg = profile_to_pointcloud2(a.x_mm, a.z_mm, seconds_to_stamp(2.0), 'scancontrol',
                                 a.intensity)
    raw = np.frombuffer(bytes(msg.data), dtype=np.float32).reshape(1280, 8)
    assert np.isposinf(raw[~a.valid, 2]).all() and (raw[:, 1] == 0.0).all()
    x, z = pointcloud2_to_profile(msg)
    np.testing.assert_allclose(z[a.valid], a.z_mm[a.valid], atol=1e-3)


def test_random_placements_render_on_their_surfaces():
    for seed in range(5):
        scene = random_scene(seed, taper=True, misalignment=True)
        joint = scene.joints[0]
        sensor = initial_sensor_pose(joint, dx_mm=-15.0)
        profile = ProfilerModel(scene).render(sensor, None, None)
        res, local = residuals(joint, sensor, profile)
        on_face = np.abs(np.abs(local[:, 0]) - 1.6) < 1.6   # near the root faces (taper)
        assert profile.valid.sum() > 500
        # a tapered gap is cut at the cross-section where the plane meets the seam
        # centre: the few mm the plane spans along the seam shift the walls by < 0.02 mm
        assert np.abs(res[~on_face]).max() < 0.02


def test_the_cut_of_an_outline_is_clipped_to_the_joints_length():
    # a laser plane oblique to the seam: x/2 + y = 0 in {S}; along the outline's
    # segment (x -10..10 at z 0) y runs from 5 to -5, so only x <= 0 lies on the joint
    a = 0.5
    x_sc = np.array([1.0, -a, 0.0]) / np.hypot(1.0, a)
    y_sc = np.array([a, 1.0, 0.0]) / np.hypot(1.0, a)
    rotation = np.column_stack([x_sc, y_sc, [0.0, 0.0, 1.0]])
    outline = np.array([[[-10.0, 0.0], [10.0, 0.0]]])
    cut = cut_in_sensor(outline, rotation, np.array([0.0, 0.0, 100.0]), 100.0)
    np.testing.assert_allclose(cut, [[-10.0 * np.hypot(1.0, a), -100.0, 0.0, -100.0]],
                               atol=1e-12)
    # the joint's far end: nothing of this segment lies at y >= 10
    assert cut_in_sensor(outline, rotation, np.array([0.0, 10.0, 100.0]), 4.0).shape == (0, 4)
