"""Seam scan evaluation (pure): pose interpolation, IQR per direction, start/end, frames."""
import math

import numpy as np
import pytest

from weld_core.frames import Pose, homogeneous, rotation_y
from weld_laser.laser_profiler_node import laser_lead_mm
from weld_laser.profile_features import ProfileFeatures, extract_profile_features
from weld_laser.seam_scan import (PoseBuffer, PoseInterpolationError, SeamScanError,
                                  aggregate_feature, cross_section_profile, evaluate_scan,
                                  iqr_keep, profiles_in_legs, tag_profile)
from weld_sim.calibration import CellCalibration
from weld_sim.profiler_model import ProfilerModel
from weld_sim.scene import load_scene

SCENE = load_scene('config/scenes/paper_three_joints.yaml')
HAND_LASER = CellCalibration().hand_laser
TCP_IN_SEAM = Pose.from_kuka(0.0, 0.0, 30.0, 90.0, 80.0, 0.0)


def test_pose_buffer_interpolates_position_and_rotation():
    buf = PoseBuffer(max_extrapolation_s=0.01)
    buf.add(1.0, Pose.from_kuka(0, 0, 0, 0, 0, 0))
    buf.add(2.0, Pose.from_kuka(10, 20, 30, 40, 0, 0))
    mid = buf.at(1.25)
    assert mid.position_mm == pytest.approx([2.5, 5.0, 7.5])
    assert mid.to_kuka()[3] == pytest.approx(10.0)
    assert buf.at(2.005).position_mm == pytest.approx([10, 20, 30])
    with pytest.raises(PoseInterpolationError):
        buf.at(2.5)
    buf.add(1.5, Pose(np.array([100.0, 0, 0])))      # out of order: sorted in
    assert buf.at(1.5).position_mm[0] == pytest.approx(100.0)
    with pytest.raises(PoseInterpolationError):
        PoseBuffer().at(0.0)


def test_iqr_rejects_outliers_per_direction():
    rng = np.random.default_rng(0)
    fwd = rng.normal(10.0, 0.02, 200)
    back = rng.normal(10.2, 0.02, 200)       # a direction-dependent offset
    fwd[:5] = 15.0
    back[:3] = 2.0
    values = np.concatenate((fwd, back, [np.nan]))
    dirs = np.concatenate((np.ones(200), -np.ones(200), [1]))
    stat = aggregate_feature(values, dirs)
    assert stat.rejected >= 8 and stat.samples == 400 - stat.rejected
    assert stat.value == pytest.approx(10.1, abs=0.01)
    # pooled, the offset between directions would widen the IQR; per direction it does not
    assert iqr_keep(np.array([1, 1, 1, 1, 50.0])).tolist() == [True] * 4 + [False]
    assert aggregate_feature(np.array([np.nan]), np.ones(1)).samples == 0


def test_profiles_belong_to_the_leg_whose_cycles_they_fall_in():
    features = ProfileFeatures(valid=False)
    tags = [tag_profile(t, features, Pose(), HAND_LASER, 280.0, direction)
            for t, direction in ((0.9, 1), (1.0, 1), (2.0, 1), (2.5, 1), (2.6, -1), (3.0, -1),
                                 (4.0, -1), (4.1, -1))]
    # legs: the first moved from 1.0 to 2.0 s, the second (backward) from 3.0 to 4.0 s;
    # the rests before, between and after (however long) belong to none, and a profile
    # tagged live with the wrong direction takes its leg's
    kept = profiles_in_legs(list(reversed(tags)), [(1.0, 2.0, 1), (3.0, 4.0, -1)])
    assert [(t.stamp_s, t.direction) for t in kept] == [(1.0, 1), (2.0, 1), (3.0, -1),
                                                          (4.0, -1)]
    assert profiles_in_legs(tags, []) == []


def _scan(joint, frame, ys, direction, rng):
    model = ProfilerModel(SCENE)
    lead = laser_lead_mm(TCP_IN_SEAM, HAND_LASER)
    tags = []
    for y in ys:
        tcp = frame @ Pose(np.array([0.0, y - lead, 0.0])) @ TCP_IN_SEAM
        prof = model.render(tcp @ HAND_LASER, rng=rng)
        s_in_ref = frame.inverse() @ tcp @ HAND_LASER
        f = extract_profile_features(*cross_section_profile(prof.x_mm, prof.z_mm, s_in_ref))
        tags.append(tag_profile(0.0, f, tcp, HAND_LASER, 280.0, direction, frame))
    return tags


@pytest.mark.parametrize('joint', SCENE.joints, ids=lambda j: j.name)
def test_scan_both_ways_finds_start_end_length_and_features(joint):
    rng = np.random.default_rng(joint.sequence)
    frame = joint.seam_pose @ Pose(np.array([0.0, -15.0, 0.0]))
    tags = _scan(joint, frame, np.arange(0.0, 331.0, 2.0), 1, rng)
    tags += _scan(joint, frame, np.arange(331.0, 0.0, -2.0), -1, rng)
    r = evaluate_scan(tags, frame, HAND_LASER)
    g = joint.groove
    assert r.start_detected and r.end_detected
    assert r.length_mm == pytest.approx(g.length_mm, abs=2.0)   # 2 mm profile spacing
    truth_inv = joint.seam_pose.inverse()
    assert truth_inv.transform_points(r.start_point_mm)[0] == pytest.approx([0, 0, 0], abs=1.0)
    assert truth_inv.transform_points(r.end_point_mm)[0] == pytest.approx([0, 300, 0], abs=1.0)
    assert r.features['thickness'].value == pytest.approx(g.thickness_mm, abs=0.2)
    assert r.features['groove_angle'].value == pytest.approx(g.groove_angle_deg, abs=0.3)
    assert r.features['root_gap'].value == pytest.approx(g.root_gap_mm, abs=0.2)
    assert r.features['root_face'].value == pytest.approx(g.root_face_mm, abs=0.2)
    assert r.top_tilt_about_y_deg == pytest.approx(0.0, abs=0.1)
    assert r.profiles_used > 250
    # the seam path lies on the true root line
    local = truth_inv.transform_points(r.seam_path_mm)
    assert np.abs(local[:, [0, 2]]).max() < 0.3


def test_oblique_laser_plane_is_projected_onto_the_cross_section():
    joint = SCENE.joints[0]
    tcp = joint.seam_pose @ Pose(np.array([0.0, 150.0, 0.0])) @ TCP_IN_SEAM
    prof = ProfilerModel(SCENE).render(tcp @ HAND_LASER)
    raw = extract_profile_features(prof.x_mm, prof.z_mm)
    s_in_ref = joint.seam_pose.inverse() @ tcp @ HAND_LASER
    projected = extract_profile_features(*cross_section_profile(prof.x_mm, prof.z_mm, s_in_ref))
    # the 10 deg travel angle stretches depths by 1/cos(10 deg) in the laser plane
    assert raw.thickness_mm == pytest.approx(joint.groove.thickness_mm / math.cos(
        math.radians(10.0)), abs=0.05)
    assert projected.thickness_mm == pytest.approx(joint.groove.thickness_mm, abs=0.05)


def test_tilt_about_y_sign_follows_the_reference_frame():
    joint = SCENE.joints[1]
    for delta in (-2.0, 1.5):
        frame = joint.seam_pose @ Pose.from_matrix(homogeneous(rotation_y(delta), np.zeros(3)))
        tags = _scan(joint, frame, [100.0, 140.0, 180.0, 220.0, 260.0], 1,
                     np.random.default_rng(0))
        assert np.mean([t.tilt_about_y_deg for t in tags]) == pytest.approx(-delta, abs=0.05)


def test_scan_without_grooves_is_an_error():
    frame = Pose(np.array([-400.0, 0.0, -36.0]))
    tags = [tag_profile(0.0, ProfileFeatures(valid=False, reason='no groove'), frame, HAND_LASER,
                        280.0, 1, frame) for _ in range(10)]
    with pytest.raises(SeamScanError, match='valid profiles'):
        evaluate_scan(tags, frame, HAND_LASER)
    with pytest.raises(SeamScanError, match='no profiles'):
        evaluate_scan([], frame, HAND_LASER)


def test_a_scan_across_joints_in_line_measures_the_one_at_the_anchor():
    # joints 2 and 1 of the paper scene lie in line, 35 mm apart: a scan along joint 2
    # runs on into joint 1
    joint_2, joint_1 = SCENE.joint(2), SCENE.joint(1)
    frame = joint_2.seam_pose @ Pose(np.array([0.0, -15.0, 0.0]))
    tags = _scan(joint_2, frame, np.arange(0.0, 421.0, 2.0), 1, np.random.default_rng(3))
    on_2 = evaluate_scan(tags, frame, HAND_LASER, anchor_y_mm=150.0)
    assert on_2.start_detected and on_2.end_detected
    assert on_2.length_mm == pytest.approx(joint_2.groove.length_mm, abs=2.0)
    truth_2 = joint_2.seam_pose.inverse()
    assert truth_2.transform_points(on_2.end_point_mm)[0][1] == pytest.approx(300.0, abs=1.0)
    # anchored on joint 1: its start is seen, its end lies beyond the scan
    on_1 = evaluate_scan(tags, frame, HAND_LASER, anchor_y_mm=400.0)
    assert on_1.start_detected and not on_1.end_detected
    start_in_1 = joint_1.seam_pose.inverse().transform_points(on_1.start_point_mm)[0]
    assert start_in_1[1] == pytest.approx(0.0, abs=1.0)


def test_start_and_end_blobs_of_a_partial_root_pass_do_not_cut_the_specimen_short():
    # A 60 mm root pass with a standing arc of 3 s where it struck and 3 s where it
    # stopped (fast mode's wall latency times its speed-up, or a tack weld's size):
    # two short filled stretches 60 mm apart inside one joint. Read as one gap, they
    # split the joint and a scan anchored at its start measured only its first 4 mm.
    from weld_sim.welder_model import WelderModel

    joint = SCENE.joint(1)
    welder = WelderModel(SCENE)
    torch_down = Pose.from_kuka(0.0, 0.0, 0.0, 90.0, 90.0, 0.0)
    wire_feed_mm_s, step_s = 41.66, 0.04             # the paper's root pass

    def weld(y_mm: float, seconds: float) -> None:
        # the wire tip 1 mm above the root line at y
        tcp = (joint.seam_pose @ Pose(np.array([0.0, y_mm, 1.0])) @ torch_down
               @ Pose(-welder.wire_tip_offset_mm))
        for _ in range(round(seconds / step_s)):
            welder.deposit_step(tcp, wire_feed_mm_s, step_s)

    weld(5.0, 3.0)                                   # the standing arc at the strike
    for y in np.arange(5.0, 65.0, 2.0 * step_s):     # 2 mm/s
        weld(float(y), step_s)
    weld(65.0, 3.0)                                  # and where the move ended
    model = ProfilerModel(SCENE)
    frame = joint.seam_pose @ Pose(np.array([0.0, -15.0, 0.0]))
    lead = laser_lead_mm(TCP_IN_SEAM, HAND_LASER)
    rng = np.random.default_rng(7)
    tags = []
    for y in np.arange(0.0, 331.0, 0.5):
        tcp = frame @ Pose(np.array([0.0, y - lead, 0.0])) @ TCP_IN_SEAM
        prof = model.render(tcp @ HAND_LASER, welder.deposits, rng=rng)
        s_in_ref = frame.inverse() @ tcp @ HAND_LASER
        f = extract_profile_features(*cross_section_profile(prof.x_mm, prof.z_mm, s_in_ref))
        tags.append(tag_profile(0.0, f, tcp, HAND_LASER, 280.0, 1, frame))
    result = evaluate_scan(tags, frame, HAND_LASER, anchor_y_mm=20.0)
    assert result.start_detected and result.end_detected
    assert result.length_mm == pytest.approx(joint.groove.length_mm, abs=1.0)
