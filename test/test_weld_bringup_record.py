"""The job record's pure parts: the welded layers, planned against deposited height."""

import pytest

from weld_bringup.record import (FillRecord, LayerRecord, PlanRecord, planned_level_mm,
                                 welded_layers)
from weld_core.groove import VGroove

GROOVE = VGroove(thickness_mm=10.0, groove_angle_deg=60.0, root_gap_mm=2.0, root_face_mm=1.0,
                 length_mm=300.0)


def _level(area_mm2: float) -> float:
    return GROOVE.fill_height_for_area_mm(area_mm2)


def test_each_bead_is_the_next_pass_of_the_plan_in_force():
    # plan 1: root (20 mm^2) and layer 2 (two beads of 15); re-planned after the root
    # from the measured fill, its layer 2 of two beads of 18
    plan_1 = PlanRecord(100, GROOVE, 0.0, ((1, 20.0), (2, 15.0), (2, 15.0)))
    measured = _level(21.0)
    plan_2 = PlanRecord(300, GROOVE, measured, ((2, 18.0), (2, 18.0)))
    fills = [FillRecord(50, 0.0, 0.0),                      # at start: no bead, not a pass
             FillRecord(200, 21.0, _level(21.0)),
             FillRecord(250, 21.0, _level(21.0)),           # another joint's bead: no change
             FillRecord(400, 39.5, _level(39.5)),
             FillRecord(500, 57.0, _level(57.0))]
    layers = welded_layers([plan_2, plan_1], fills)          # any order
    assert [(layer.layer, layer.passes) for layer in layers] == [(1, 1), (2, 2)]
    assert layers[0].planned_height_mm == pytest.approx(_level(20.0))
    assert layers[0].deposited_height_mm == pytest.approx(_level(21.0))
    start = GROOVE.area_mm2(measured)
    assert layers[1].planned_height_mm == pytest.approx(_level(start + 36.0) - measured)
    assert layers[1].deposited_height_mm == pytest.approx(_level(57.0) - _level(21.0))


def test_a_cap_above_the_top_is_a_slab_of_the_top_width():
    total = GROOVE.area_mm2()
    assert planned_level_mm(GROOVE, total) == pytest.approx(GROOVE.thickness_mm)
    assert planned_level_mm(GROOVE, total + 2.0 * GROOVE.top_width_mm()) == \
        pytest.approx(GROOVE.thickness_mm + 2.0)


def test_no_plan_no_layers():
    assert welded_layers([], [FillRecord(1, 5.0, 1.0)]) == ()
    assert LayerRecord(1, 1, 1.0, 1.0).passes == 1
