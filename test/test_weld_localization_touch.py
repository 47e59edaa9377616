"""Touch sensing (Algorithm 1) state machine and the initial torch pose."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from weld_core.errors import ConfigError
from weld_core.frames import Pose, rotation_angle_deg
from weld_core.groove import VGroove
from weld_localization.torch_pose import (TorchPoseParameters, approach_poses,
                                          initial_torch_pose, joint_from_torch_pose)
from weld_localization.touch_sensing import (MoveKind, TouchSearch, TouchSensingParameters)


def surface_z(x_mm, standoff_mm=15.0, edge_gap_mm=3.0, groove=VGroove(10.0, 60.0, 2.0, 1.0)):
    """Top of the work under the wire, Z of {W} relative to the start pose.

    The marker lies on the right plate, W1 ``edge_gap_mm`` right of the groove's
    top edge; the groove opens toward -X of {W}.
    """
    half_top = groove.top_width_mm() / 2.0
    centre = -edge_gap_mm - half_top            # seam middle in {W} x
    u = x_mm - centre                           # across the seam from its middle
    if abs(u) >= half_top:
        height = groove.thickness_mm
    elif abs(u) <= groove.root_gap_mm / 2.0:
        height = 0.0                            # backing seen through the gap
    else:
        height = groove.root_face_mm + (abs(u) - groove.root_gap_mm / 2.0) / groove.bevel_slope
    return -standoff_mm - (groove.thickness_mm - height)


def run(search, surface, start_touching=False):
    search.start(start_touching)
    moves = []
    while (move := search.next_move()) is not None:
        moves.append(move)
        search.report(move.z_mm <= surface(move.x_mm))
        assert len(moves) < 500
    return moves


def run_guarded(search, surface):
    """Drive a guarded search: a probe stops exactly at the surface (the robot's touch stop)."""
    search.start(False)
    moves = []
    while (move := search.next_move()) is not None:
        moves.append(move)
        if move.kind is MoveKind.PROBE:
            top = search._probe_top_mm
            contact = surface(move.x_mm)
            touched = move.z_mm <= contact <= top
            search.report(touched, move.x_mm, contact if touched else move.z_mm)
        else:
            search.report(False)
        assert len(moves) < 500
    return moves


def test_a_guarded_search_touches_at_the_surface_with_one_move_per_probe():
    search = TouchSearch(TouchSensingParameters(), guarded=True)
    moves = run_guarded(search, surface_z)
    assert search.status == 'found', search.message
    # each touch is the surface itself, not a step below it
    assert all(z == pytest.approx(surface_z(x)) for x, z in search.touches_mm)
    probes = [m for m in moves if m.kind is MoveKind.PROBE]
    assert len(probes) == len(search.touches_mm)
    assert probes[0].z_mm == -TouchSensingParameters().max_descent_mm


def test_a_guarded_search_fails_clearly_on_nothing_below_and_on_a_touch_at_its_start():
    search = TouchSearch(TouchSensingParameters(max_descent_mm=10.0), guarded=True)
    run_guarded(search, lambda x: -100.0)
    assert search.status == 'failed' and 'maximum descent of 10 mm' in search.message
    search = TouchSearch(TouchSensingParameters(), guarded=True)
    run_guarded(search, lambda x: 0.0)
    assert search.status == 'failed' and 'touched where the probe began' in search.message


def test_finds_the_groove_and_never_drags_the_wire():
    search = TouchSearch(TouchSensingParameters())
    moves = run(search, surface_z)
    assert search.status == 'found', search.message
    x, z = search.groove_point_mm
    assert z < surface_z(0.0) - 2.0           # lower than the plate top: inside the groove
    assert x < -3.0                            # beyond the groove edge
    assert search.touched_z_mm[0] == pytest.approx(-15.0, abs=3.0)
    # every lateral move starts from a retracted height above the surface under it
    for previous, move in zip(moves, moves[1:]):
        if move.kind is MoveKind.LATERAL:
            assert previous.kind is MoveKind.RETRACT
            assert move.z_mm > surface_z(move.x_mm) and move.z_mm > surface_z(previous.x_mm)
    assert moves[-1].kind is MoveKind.FINAL_RETRACT
    lateral = [m.x_mm for m in moves if m.kind is MoveKind.LATERAL]
    assert lateral == [-5.0 * k for k in range(1, len(lateral) + 1)]


@settings(max_examples=300, deadline=None)
@given(gap=st.floats(0.5, 4.5), standoff=st.floats(5.0, 25.0),
       thickness=st.floats(8.0, 25.0), angle=st.floats(60.0, 90.0))
def test_groove_found_over_many_geometries(gap, standoff, thickness, angle):
    # the design envelope of Algorithm 1 with its defaults: the marker edge within one
    # lateral step of the groove, and a groove opening of at least two lateral steps
    groove = VGroove(thickness, angle, 2.0, 1.0)
    search = TouchSearch(TouchSensingParameters())
    run(search, lambda x: surface_z(x, standoff, gap, groove))
    assert search.status == 'found', search.message
    x, z = search.groove_point_mm
    assert z < -standoff - 2.0


def test_too_narrow_groove_is_a_clear_failure_not_a_wrong_point():
    # 5.6 mm opening: the 5 mm steps land on the shallow bevel, the 3 mm probe steps
    # hide the 2.75 mm drop, and the next step is on the far plate
    groove = VGroove(6.0, 40.0, 2.0, 1.0)
    search = TouchSearch(TouchSensingParameters(max_lateral_mm=30.0))
    run(search, lambda x: surface_z(x, 5.0, 4.0, groove))
    assert search.status == 'failed' and 'lateral travel' in search.message


def test_tilted_plate_uses_the_larger_threshold():
    p = TouchSensingParameters()
    assert TouchSearch(p, plate_b_deg=6.0).threshold_mm == 4.0
    assert TouchSearch(p, plate_b_deg=-6.0).threshold_mm == 4.0
    assert TouchSearch(p, plate_b_deg=4.0).threshold_mm == 2.0


def test_flat_plate_without_groove_fails_at_max_lateral_travel():
    search = TouchSearch(TouchSensingParameters(max_lateral_mm=20.0))
    run(search, lambda x: -15.0)
    assert search.status == 'failed'
    assert 'lateral travel' in search.message
    assert search.groove_point_mm is None


def test_nothing_below_fails_at_max_descent():
    search = TouchSearch(TouchSensingParameters(max_descent_mm=12.0))
    moves = run(search, lambda x: -100.0)
    assert search.status == 'failed' and 'maximum descent' in search.message
    assert min(m.z_mm for m in moves) >= -12.0


def test_touching_at_start_and_stuck_input_fail():
    search = TouchSearch()
    run(search, surface_z, start_touching=True)
    assert search.status == 'failed' and 'already touches' in search.message
    stuck = TouchSearch()
    stuck.start(False)
    stuck.report(True)      # first probe touches
    stuck.report(True)      # still touching after the retract
    assert stuck.status == 'failed' and 'retract' in stuck.message


def test_bad_parameters_are_rejected():
    with pytest.raises(ConfigError, match='retract_mm'):
        TouchSensingParameters(retract_mm=2.0, step_down_mm=3.0)
    with pytest.raises(ConfigError, match='step_down_mm'):
        TouchSensingParameters(step_down_mm=0.0)
    with pytest.raises(ConfigError, match='unknown'):
        TouchSensingParameters.from_dict({'step_mm': 1})


def test_initial_torch_pose_work_and_travel_angles():
    joint = Pose.from_kuka(500.0, -100.0, 20.0, 7.0, 3.0, -4.0)
    tcp = initial_torch_pose(joint, TorchPoseParameters(standoff_mm=15.0))
    w = joint.rotation
    wire = tcp.rotation[:, 0]                       # TCP X is along the wire
    # 90 deg work angle: the wire lies in the Y-Z plane of {W}
    assert abs(wire @ w[:, 0]) < 1e-9
    # 10 deg forehand travel angle: tilted from -Z of {W} toward +Y (the weld direction)
    assert np.degrees(np.arccos(-wire @ w[:, 2])) == pytest.approx(10.0, abs=1e-9)
    assert wire @ w[:, 1] > 0
    np.testing.assert_allclose(tcp.position_mm, joint.position_mm + 15.0 * w[:, 2], atol=1e-9)
    clearance, start = approach_poses(joint, TorchPoseParameters(standoff_mm=15.0,
                                                                 clearance_mm=50.0))
    np.testing.assert_allclose(clearance.position_mm - start.position_mm, 50.0 * w[:, 2],
                               atol=1e-9)
    assert rotation_angle_deg(clearance.rotation.T @ start.rotation) < 1e-4
    back = joint_from_torch_pose(tcp, TorchPoseParameters(standoff_mm=15.0))
    assert back.translation_error_mm(joint) < 1e-9 and back.rotation_error_deg(joint) < 1e-4


def test_torch_parameters_validate():
    with pytest.raises(ConfigError, match='b_deg'):
        TorchPoseParameters(b_deg=90.0)
    with pytest.raises(ConfigError, match='unknown'):
        TorchPoseParameters.from_dict({'stand_off': 3})
    assert TorchPoseParameters.from_dict({'standoff_mm': '12'}).standoff_mm == 12.0
