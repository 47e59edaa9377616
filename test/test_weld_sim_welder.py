"""Welder model: bead area, volume conservation, fill levels, weaving, touch, arc refusal."""

import math
from pathlib import Path

import numpy as np
import pytest

from weld_core.frames import Pose, homogeneous
from weld_sim.errors import ArcRefusedError
from weld_sim.scene import load_scene
from weld_sim.welder_model import WelderModel, WelderSpec, bead_area_mm2, water_fill
from weld_sim.workpiece import DepositGrid, surface_height_mm, wall_height_mm

PAPER = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'paper_three_joints.yaml'


@pytest.fixture(scope='module')
def scene():
    return load_scene(PAPER, seed=5)


def tcp_at(joint, x_mm, y_mm, z_mm):
    """A torch pointing straight down (+X of tcp = -Z of {S}) with its wire tip at a point of {S}."""
    down = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])   # Ry(90): x -> -z
    m = joint.seam_pose.to_matrix() @ homogeneous(down, [x_mm, y_mm, z_mm])
    return Pose.from_matrix(m)


def weld_pass(model, joint, y0, y1, speed_mm_s, wfs_mm_s, dt_s=0.02, x_of_t=None, z_mm=3.0):
    steps = int(round((y1 - y0) / (speed_mm_s * dt_s)))
    model.reset_path()
    for k in range(steps + 1):
        t = k * dt_s
        x = 0.0 if x_of_t is None else x_of_t(t)
        model.deposit_step(tcp_at(joint, x, y0 + speed_mm_s * t, z_mm), wfs_mm_s, dt_s)
    return (steps + 1) * dt_s       # the first pose deposits one step in place


def test_bead_area_formula_matches_the_paper_parameters():
    # 1.2 mm wire, 76.63 mm/s wire feed, 5 mm/s travel, a_H 1.03
    assert bead_area_mm2(1.2, 76.63, 5.0, 1.03) == pytest.approx(
        math.pi * 0.36 * 76.63 / 5.0 * 1.03)
    with pytest.raises(ValueError):
        bead_area_mm2(1.2, 76.63, 0.0)


@pytest.mark.parametrize('speed, wfs', [(5.0, 76.63), (5.5, 68.3), (3.0, 120.0)])
def test_deposited_area_per_length_matches_the_model_and_volume_is_conserved(scene, speed, wfs):
    model = WelderModel(scene)
    joint = scene.joints[0]
    duration = weld_pass(model, joint, 40.0, 110.0, speed, wfs)
    grid = model.deposits[joint.sequence]
    expected = bead_area_mm2(1.2, wfs, speed, 1.03)
    middle = grid.area_mm2[int(50 / grid.dy_mm):int(100 / grid.dy_mm)]
    np.testing.assert_allclose(middle, expected, rtol=1e-9)
    volume = grid.area_mm2.sum() * grid.dy_mm
    assert volume == pytest.approx(WelderSpec().wire_area_mm2 * wfs * duration * 1.03, rel=1e-9)
    # the metal lies in the groove: the level is flat and equals the groove model's fill height
    row = grid.top_mm[int(90 / grid.dy_mm)]
    level = np.nanmax(row)
    groove = joint.groove.at(90.0)
    wide = WelderModel(scene, WelderSpec(bead_width_mm=80.0))
    weld_pass(wide, joint, 40.0, 110.0, speed, wfs)
    wide_level = np.nanmax(wide.deposits[joint.sequence].top_mm[int(90 / grid.dy_mm)])
    assert wide_level == pytest.approx(groove.fill_height_for_area_mm(expected), abs=0.05)
    assert level >= wide_level - 1e-9


def test_water_fill_places_exactly_the_area():
    rng = np.random.default_rng(0)
    for _ in range(50):
        surface = rng.uniform(0.0, 10.0, 40)
        area = rng.uniform(0.1, 200.0)
        level = water_fill(surface, area, 0.25)
        assert np.sum(np.clip(level - surface, 0.0, None)) * 0.25 == pytest.approx(area)


def test_weaving_spreads_the_bead(scene):
    joint = scene.joints[0]
    plain, woven = WelderModel(scene, WelderSpec(bead_width_mm=3.0)), \
        WelderModel(scene, WelderSpec(bead_width_mm=3.0))
    # fill the root first so the cap layer is on a flat floor
    for m in (plain, woven):
        m.deposit_volume(joint.sequence, 0.0, 300.0, 0.0, 300.0 * 60.0)
    weld_pass(plain, joint, 50.0, 150.0, 5.0, 60.0, z_mm=9.0)
    weld_pass(woven, joint, 50.0, 150.0, 5.0, 60.0, z_mm=9.0,
              x_of_t=lambda t: 4.0 * math.sin(2 * math.pi * 1.3 * t))
    b = int(100 / plain.deposits[1].dy_mm)
    x = plain.deposits[1].x_mm
    before = WelderModel(scene, WelderSpec(bead_width_mm=3.0))
    before.deposit_volume(joint.sequence, 0.0, 300.0, 0.0, 300.0 * 60.0)
    base = before.deposits[1].top_mm[b]
    grew_plain = np.flatnonzero(np.nan_to_num(plain.deposits[1].top_mm[b] - base, nan=0) > 1e-6)
    grew_woven = np.flatnonzero(np.nan_to_num(woven.deposits[1].top_mm[b] - base, nan=0) > 1e-6)
    assert np.ptp(x[grew_woven]) > np.ptp(x[grew_plain]) + 2.0
    np.testing.assert_allclose(plain.deposits[1].area_mm2[b], woven.deposits[1].area_mm2[b],
                               rtol=0.05)


def test_touch_on_plates_walls_backing_and_beads(scene):
    model = WelderModel(scene)
    joint = scene.joints[0]
    g = joint.groove
    top = g.thickness_mm
    assert not model.touching(tcp_at(joint, -40.0, 100.0, top + 0.5))
    assert model.touching(tcp_at(joint, -40.0, 100.0, top - 0.1))
    # above the gap at plate height: the wire hangs in the open groove
    assert not model.touching(tcp_at(joint, 0.0, 100.0, top - 2.0))
    # down to the backing through the gap
    assert model.touching(tcp_at(joint, 0.0, 100.0, -0.01))
    # into the left bevel (wire vertical, tip just inside the wall)
    x_wall = -g.root_gap_mm / 2 - (8.0 - g.root_face_mm) * g.bevel_slope
    assert model.touching(tcp_at(joint, x_wall - 0.3, 100.0, 8.0))
    assert not model.touching(tcp_at(joint, x_wall + 0.3, 100.0, 8.0))
    # a bead raises the floor
    assert not model.touching(tcp_at(joint, 0.0, 100.0, 3.0))
    weld_pass(model, joint, 80.0, 120.0, 5.0, 76.63)
    assert model.touching(tcp_at(joint, 0.0, 100.0, 3.0))


def test_arc_on_is_refused_with_a_reason(scene):
    model = WelderModel(scene)
    joint = scene.joints[0]
    at_work = tcp_at(joint, 0.0, 100.0, 3.0)
    assert model.check_arc_on(at_work, 76.63, 144.0, 21.9) == joint.sequence
    with pytest.raises(ArcRefusedError, match='above the work'):
        model.check_arc_on(tcp_at(joint, 0.0, 100.0, 60.0), 76.63, 144.0, 21.9)
    with pytest.raises(ArcRefusedError, match='wire feed speed 5000'):
        model.check_arc_on(at_work, 5000.0, 144.0, 21.9)
    with pytest.raises(ArcRefusedError, match='voltage nan'):
        model.check_arc_on(at_work, 76.63, 144.0, float('nan'))
    with pytest.raises(ArcRefusedError, match='not over any workpiece'):
        model.check_arc_on(Pose.from_kuka(0.0, 0.0, 300.0, 0.0, 90.0, 0.0), 76.63, 144.0, 21.9)


def test_an_arc_over_a_beads_start_strikes_the_bead(scene):
    # every pass of a joint starts where the beads below it start: a wire tip a hair
    # before a bead's first bin is over its edge, and the arc strikes the bead (it
    # reaches arc_reach_mm around the wire), not the bare groove 8 mm below
    model = WelderModel(scene)
    joint = scene.joints[0]
    for _ in range(4):                                   # four beads from y = 40 mm on
        weld_pass(model, joint, 40.0, 100.0, 5.0, 76.63)
    grid = model.deposits[joint.sequence]
    first = int(np.flatnonzero(grid.area_mm2 > 0)[0])
    edge_mm = first * grid.dy_mm
    level = float(surface_height_mm(joint, grid, np.zeros(1), np.array([edge_mm + 5.0]))[0])
    bare = float(surface_height_mm(joint, grid, np.zeros(1), np.array([edge_mm - 5.0]))[0])
    assert level - bare > 8.0
    at_edge = tcp_at(joint, 0.0, edge_mm - 0.01, level + 1.0)
    assert model.tip_distance_to_work_mm(at_edge)[0] == pytest.approx(1.0, abs=0.3)
    assert model.check_arc_on(at_edge, 76.63, 144.0, 21.9) == joint.sequence
    beyond = tcp_at(joint, 0.0, edge_mm - model.spec.arc_reach_mm - 1.0, level + 1.0)
    with pytest.raises(ArcRefusedError, match='above the work'):
        model.check_arc_on(beyond, 76.63, 144.0, 21.9)


def test_deposit_payload_round_trip_and_surface(scene):
    model = WelderModel(scene)
    joint = scene.joints[2]
    weld_pass(model, joint, 10.0, 60.0, 5.0, 76.63)
    grid = model.deposits[joint.sequence]
    copy = DepositGrid.from_payload(grid.to_payload())
    np.testing.assert_array_equal(np.isnan(copy.top_mm), np.isnan(grid.top_mm))
    np.testing.assert_allclose(copy.top_mm[np.isfinite(copy.top_mm)],
                               grid.top_mm[np.isfinite(grid.top_mm)], atol=1e-5)
    np.testing.assert_allclose(copy.area_mm2, grid.area_mm2)
    h = surface_height_mm(joint, copy, np.array([0.0]), np.array([30.0]))
    assert h[0] > wall_height_mm(joint, 0.0, 30.0) + 1.0
