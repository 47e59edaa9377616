"""Planner: area conservation, layer order, symmetry, cost weights, re-planning, errors."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from weld_core.groove import VGroove, area_below_level_mm2
from weld_scheduler.bead_model import beads_to_cover
from weld_scheduler.errors import (CostWeightsError, GrooveOutOfRangeError, ScheduleError)
from weld_scheduler.planner import (PAPER_WEIGHTS, CostWeights, PlannerOptions, plan_schedule,
                                    replan)
from weld_scheduler.wps import load_procedure

REPO = Path(__file__).resolve().parents[1]
PROCEDURE = load_procedure(REPO / 'config' / 'wps' / 'paper_table_3_8.yaml')
NO_TRIM = dataclasses.replace(PROCEDURE, trim_cap_travel_speed=False)

# Loukas et al. 2022, Table 3.6: thickness, angle, gap, root face; passes welded; root offset.
PAPER_JOINTS = {
    1: (VGroove(15.28, 87.60, 2.09, 1.80, 300.0), 14, 3.78),
    2: (VGroove(15.10, 86.81, 2.10, 1.57, 300.0), 14, 3.35),
    3: (VGroove(9.87, 91.60, 2.22, 2.06, 300.0), 7, 3.34),
}
GROOVES = [VGroove(t, a, g, f, 300.0) for t, a, g, f in
           [(15.28, 87.6, 2.09, 1.8), (9.87, 91.6, 2.22, 2.06), (12.0, 60.0, 2.0, 1.5),
            (20.0, 110.0, 2.5, 1.0), (8.0, 120.0, 1.0, 0.5), (18.0, 75.0, 3.0, 3.0)]]
ALL = PlannerOptions(runners_up=100_000)


def independent_target_mm2(groove: VGroove, procedure) -> float:
    """Open area to the top from the section polyline plus the cap rectangle (not the planner's code)."""
    polyline = groove.cross_section_polyline(groove.top_width_mm() + 20.0)
    half = groove.top_width_mm() / 2.0 + procedure.cap_toe_overlap_mm
    return area_below_level_mm2(polyline, groove.thickness_mm) \
        + 2.0 * half * procedure.reinforcement_mm


@pytest.mark.parametrize('joint', sorted(PAPER_JOINTS))
def test_paper_joints_plan_close_to_the_paper(joint):
    groove, paper_passes, paper_root_offset = PAPER_JOINTS[joint]
    schedule = plan_schedule(groove, PROCEDURE, PAPER_WEIGHTS)
    assert abs(len(schedule.passes) - paper_passes) <= 1
    root_offset = schedule.layers[0].top_z_mm - groove.root_face_mm
    assert abs(root_offset - paper_root_offset) < 0.5
    assert schedule.passes[0].parameter_set == 'root'
    assert schedule.passes[1].parameter_set == 'second'


@pytest.mark.parametrize('groove', GROOVES)
def test_area_is_conserved(groove):
    schedule = plan_schedule(groove, PROCEDURE)
    target = independent_target_mm2(groove, PROCEDURE)
    assert schedule.target_area_mm2 == pytest.approx(target, rel=1e-9)
    cap = schedule.passes[-1]
    nominal = {s.name: s.travel_speed_mm_s for s in PROCEDURE.parameter_sets}
    if cap.travel_speed_mm_s != nominal[cap.parameter_set]:
        # Stated tolerance with a trimmed cap: exact up to rounding (1e-6 relative).
        assert schedule.planned_area_mm2 == pytest.approx(target, rel=1e-6)
    else:   # no trim inside the heat-input band: the cap overfills by less than one bead
        assert 0.0 <= schedule.planned_area_mm2 - target < cap.bead_area_mm2


@pytest.mark.parametrize('joint', sorted(PAPER_JOINTS))
def test_paper_joints_conserve_area_exactly(joint):
    groove = PAPER_JOINTS[joint][0]
    schedule = plan_schedule(groove, PROCEDURE)
    assert schedule.planned_area_mm2 == pytest.approx(independent_target_mm2(groove, PROCEDURE),
                                                      rel=1e-6)


@pytest.mark.parametrize('groove', GROOVES)
def test_area_without_trimming_overfills_by_less_than_a_bead(groove):
    schedule = plan_schedule(groove, NO_TRIM)
    excess = schedule.planned_area_mm2 - independent_target_mm2(groove, NO_TRIM)
    cap_bead = schedule.passes[-1].bead_area_mm2
    assert -1e-9 <= excess < cap_bead


@pytest.mark.parametrize('groove', GROOVES)
def test_layers_rise_and_stack(groove):
    schedule = plan_schedule(groove, PROCEDURE)
    bases = [layer.base_z_mm for layer in schedule.layers]
    assert all(b1 > b0 for b0, b1 in zip(bases, bases[1:]))
    for lower, upper in zip(schedule.layers, schedule.layers[1:]):
        assert upper.base_z_mm == pytest.approx(lower.top_z_mm)
    assert schedule.layers[-1].top_z_mm == pytest.approx(groove.thickness_mm + 1.0)
    heights = [p.height_mm for p in schedule.passes]
    assert heights == sorted(heights)
    assert [p.index for p in schedule.passes] == list(range(1, len(schedule.passes) + 1))


@pytest.mark.parametrize('groove', GROOVES)
def test_offsets_and_angles_are_symmetric(groove):
    schedule = plan_schedule(groove, PROCEDURE)
    for layer in schedule.layers:
        passes = [p for p in schedule.passes if p.layer == layer.number]
        offsets = np.array([p.offset_mm for p in passes])
        angles = np.array([p.work_angle_deg for p in passes])
        np.testing.assert_allclose(offsets, -offsets[::-1], atol=1e-9)
        np.testing.assert_allclose(angles, -angles[::-1], atol=1e-9)
        assert np.all(np.diff(offsets) >= 0)
        if len(passes) > 1:     # side passes tilt toward their own wall
            assert angles[0] < 0 < angles[-1]


def test_torch_pose_points_down_forward_and_toward_the_wall():
    schedule = plan_schedule(PAPER_JOINTS[1][0], PROCEDURE)
    for p in schedule.passes:
        wire = p.start_pose.rotation[:, 0]
        assert wire[2] < -0.9                       # down into the groove
        assert wire[1] > 0                          # forehand along +Y
        assert math.degrees(math.atan2(wire[0], -wire[2])) == pytest.approx(p.work_angle_deg,
                                                                            abs=1e-6)
        assert p.start_pose.position_mm[0] == pytest.approx(p.offset_mm)
        assert p.end_pose.position_mm[1] == pytest.approx(300.0)
        assert p.start_pose.position_mm[2] == pytest.approx(1.80 + p.height_mm)


def test_every_pass_keeps_the_procedure_limits():
    limits = PROCEDURE.limits
    for groove in GROOVES:
        for p in plan_schedule(groove, PROCEDURE).passes:
            assert limits.travel_speed_mm_s[0] <= p.travel_speed_mm_s <= limits.travel_speed_mm_s[1]
            assert limits.heat_input_kj_mm[0] <= p.heat_input_kj_mm <= limits.heat_input_kj_mm[1]
            assert p.heat_input_kj_mm == pytest.approx(
                0.8 * p.voltage_v * p.current_a / p.travel_speed_mm_s / 1000)
            assert p.arc_time_s == pytest.approx(300.0 / p.travel_speed_mm_s)


@pytest.mark.parametrize('groove', GROOVES)
@pytest.mark.parametrize('procedure', [PROCEDURE, NO_TRIM])
def test_pure_weights_pick_the_best_candidate_in_their_term(groove, procedure):
    for weights, term in [((1, 0, 0), 'passes'), ((0, 1, 0), 'consumable_g'),
                          ((0, 0, 1), 'arc_time_s')]:
        schedule = plan_schedule(groove, procedure, CostWeights(*weights), options=ALL)
        others = [getattr(r.cost, term) for r in schedule.runners_up]
        assert getattr(schedule.cost, term) <= min(others + [math.inf]) + 1e-9
        assert schedule.cost.total == pytest.approx(1.0)


def test_changing_the_weights_changes_the_choice_as_they_say():
    # Without cap trimming the cap overfills, so fewer passes (big beads) and less
    # wire (small beads) pull apart; the weights must decide between them.
    traded = 0
    for t, a in [(12.0, 110.0), (15.0, 75.0), (15.0, 90.0), (18.0, 60.0), (18.0, 90.0),
                 (20.0, 60.0), (20.0, 110.0)]:
        groove = VGroove(t, a, 2.0, 1.5, 300.0)
        fewest = plan_schedule(groove, NO_TRIM, CostWeights(1.0, 0.0, 0.0))
        leanest = plan_schedule(groove, NO_TRIM, CostWeights(0.0, 1.0, 0.0))
        paper = plan_schedule(groove, NO_TRIM, PAPER_WEIGHTS)
        assert len(fewest.passes) <= len(leanest.passes)
        assert leanest.total_consumable_g <= fewest.total_consumable_g + 1e-9
        assert len(paper.passes) == len(fewest.passes)     # C(80,5,15) favours fewest passes
        if len(fewest.passes) < len(leanest.passes):
            traded += 1
            assert leanest.total_consumable_g < fewest.total_consumable_g
    assert traded >= 1


def test_cost_breakdown_is_normalised_and_weighted():
    schedule = plan_schedule(PAPER_JOINTS[1][0], PROCEDURE, options=ALL)
    everything = [schedule.cost] + [r.cost for r in schedule.runners_up]
    best_time = min(c.arc_time_s for c in everything)
    assert schedule.cost.cost_time == pytest.approx(0.15 * schedule.cost.arc_time_s / best_time)
    assert all(r.cost.total >= schedule.cost.total - 1e-12 for r in schedule.runners_up)
    assert schedule.candidates_evaluated == len(schedule.runners_up) + 1


@pytest.mark.parametrize('weights', [(0.5, 0.2, 0.2), (0.9, 0.1, 0.1), (1.2, -0.1, -0.1),
                                     (float('nan'), 0.5, 0.5)])
def test_weights_must_sum_to_one(weights):
    with pytest.raises(CostWeightsError):
        CostWeights(*weights)


def test_weights_parse():
    assert CostWeights.parse('80,5,15') == PAPER_WEIGHTS
    assert CostWeights.parse('0.8, 0.05, 0.15') == PAPER_WEIGHTS
    for text in ('0.8,0.2', 'a,b,c', '0.5,0.5,0.5'):
        with pytest.raises(CostWeightsError):
            CostWeights.parse(text)


def test_groove_outside_the_procedure_is_refused():
    with pytest.raises(GrooveOutOfRangeError, match='thickness_mm'):
        plan_schedule(VGroove(40.0, 60.0, 2.0, 1.5, 300.0), PROCEDURE)


def test_replan_after_every_pass_finishes_the_joint():
    groove = PAPER_JOINTS[1][0]
    nominal = plan_schedule(groove, PROCEDURE)
    for done in range(1, len(nominal.passes)):
        rest = replan(nominal, PROCEDURE, completed_passes=done)
        assert rest.passes[0].index == done + 1
        welded = sum(p.bead_area_mm2 for p in nominal.passes[:done])
        if nominal.passes[done - 1].layer < nominal.layers[-1].number:   # below the cap
            assert welded + rest.target_area_mm2 == pytest.approx(nominal.target_area_mm2,
                                                                  rel=1e-9)
        if nominal.passes[done - 1].rescan_after:     # at a layer end: the plan carries on
            assert done + len(rest.passes) == len(nominal.passes)
        assert rest.layers[0].number == nominal.passes[done - 1].layer + 1
        excess = rest.planned_area_mm2 - rest.target_area_mm2
        cap, cap_layer = rest.passes[-1], rest.layers[-1]
        assert -1e-6 <= excess
        if excess >= cap.bead_area_mm2:     # only when the cap's width needs the extra beads
            width = cap_layer.right_wall_mm - cap_layer.left_wall_mm
            assert cap_layer.passes == beads_to_cover(width, cap.bead_width_mm,
                                                      PROCEDURE.bead_model)


def test_replan_from_a_measured_fill():
    groove = PAPER_JOINTS[1][0]
    nominal = plan_schedule(groove, PROCEDURE)
    # The paper measured 3.78 mm after the root pass: re-plan from there.
    rest = plan_schedule(groove, PROCEDURE, fill_height_mm=3.78, completed_passes=1)
    assert rest.start_fill_z_mm == pytest.approx(1.80 + 3.78)
    assert rest.passes[0].parameter_set == 'second'
    assert rest.passes[0].height_mm == pytest.approx(3.78)
    assert rest.target_area_mm2 == pytest.approx(
        nominal.target_area_mm2 - groove.area_mm2(1.80 + 3.78), rel=1e-9)
    # Less metal left than planned -> fewer or equal passes; a low fill -> more.
    high = plan_schedule(groove, PROCEDURE, fill_height_mm=9.0, completed_passes=5)
    low = plan_schedule(groove, PROCEDURE, fill_height_mm=6.0, completed_passes=5)
    assert len(high.passes) < len(low.passes)
    # Remaining-area input takes precedence and agrees with the height it implies.
    by_area = plan_schedule(groove, PROCEDURE, completed_passes=5,
                            remaining_area_mm2=groove.area_mm2() - groove.area_mm2(1.8 + 9.0))
    assert by_area.start_fill_z_mm == pytest.approx(1.8 + 9.0, abs=1e-6)
    assert len(by_area.passes) == len(high.passes)


def test_a_fixed_pass_that_closes_the_groove_is_its_cap():
    # a thin joint found nearly full after its root pass: less open area than the
    # fixed second pass deposits, but within the reinforcement: it closes the groove
    groove = VGroove(8.5, 90.0, 2.0, 1.8, 120.0)
    second = next(s for s in PROCEDURE.fixed_passes if s.name == 'second')
    nominal = plan_schedule(groove, PROCEDURE)
    bead = next(p.bead_area_mm2 for p in nominal.passes if p.parameter_set == 'second')
    open_mm2 = bead - 0.5 * nominal.reinforcement_area_mm2
    rest = plan_schedule(groove, PROCEDURE, remaining_area_mm2=open_mm2, completed_passes=1)
    assert [(p.parameter_set, p.layer) for p in rest.passes] == [(second.name, 2)]
    assert [layer.kind for layer in rest.layers] == ['cap']
    assert rest.planned_area_mm2 == pytest.approx(bead)
    assert groove.thickness_mm < rest.layers[0].top_z_mm < groove.thickness_mm + 1.0
    # beyond the reinforcement (a full groove; the bead is larger than the
    # reinforcement) the schedule is refused, with the areas named
    assert bead > nominal.reinforcement_area_mm2
    with pytest.raises(ScheduleError, match=r'overfills the groove: only 0.0 mm\^2 open'):
        plan_schedule(groove, PROCEDURE, completed_passes=1, remaining_area_mm2=0.0)


def test_groove_filled_to_the_top_still_gets_its_cap():
    groove = PAPER_JOINTS[3][0]
    rest = plan_schedule(groove, PROCEDURE, remaining_area_mm2=0.0, completed_passes=6)
    assert [layer.kind for layer in rest.layers] == ['cap']
    assert rest.target_area_mm2 == pytest.approx(rest.reinforcement_area_mm2)
    assert rest.layers[0].top_z_mm == pytest.approx(groove.thickness_mm + 1.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'fill_height_mm': 3.0}, 'completed_passes'),
    ({'completed_passes': -1}, 'completed_passes'),
    ({'completed_passes': 2, 'fill_height_mm': -1.0}, 'fill_height_mm'),
    ({'completed_passes': 2, 'remaining_area_mm2': 1e6}, 'remaining_area_mm2'),
    ({'completed_passes': 99}, 'exceeds'),
])
def test_inconsistent_replanning_inputs_are_refused(kwargs, match):
    with pytest.raises(ScheduleError, match=match):
        plan_schedule(PAPER_JOINTS[1][0], PROCEDURE, **kwargs)


def test_impossible_layer_is_refused():
    with pytest.raises(ScheduleError, match='passes'):
        plan_schedule(PAPER_JOINTS[1][0], PROCEDURE,
                      options=PlannerOptions(max_passes_per_layer=1))


def test_search_limit_keeps_parent_sets_deeper():
    schedule = plan_schedule(PAPER_JOINTS[1][0], PROCEDURE,
                             options=PlannerOptions(max_schedules=4, runners_up=100))
    fill_sets = [layer.parameter_set for layer in schedule.layers[2:]]
    assert len(set(fill_sets)) == 1
    assert schedule.candidates_evaluated <= 8
