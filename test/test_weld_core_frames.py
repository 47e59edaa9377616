"""Frames: round trips to 1e-9, KUKA A/B/C against hand-computed cases, gimbal lock."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from weld_core.errors import GeometryError
from weld_core.frames import (Pose, homogeneous, invert_homogeneous, kuka_abc_to_matrix,
                              matrix_to_kuka_abc, matrix_to_quaternion, quaternion_to_matrix,
                              rotation_angle_deg, slerp_quaternion)

angles = st.floats(min_value=-179.999, max_value=180.0, allow_nan=False)
b_angles = st.floats(min_value=-89.9, max_value=89.9, allow_nan=False)
coords = st.floats(min_value=-2000.0, max_value=2000.0, allow_nan=False)
unit_quaternions = st.lists(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False),
                            min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


def wrap_deg(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


@given(angles, b_angles, angles)
@settings(max_examples=300, deadline=None)
def test_kuka_abc_round_trip(a, b, c):
    got = matrix_to_kuka_abc(kuka_abc_to_matrix(a, b, c))
    for want, value in zip((a, b, c), got):
        assert abs(wrap_deg(value - want)) < 1e-9


@given(angles, st.sampled_from([90.0, -90.0]), angles)
@settings(max_examples=200, deadline=None)
def test_kuka_gimbal_lock_reconstructs_the_rotation(a, b, c):
    rotation = kuka_abc_to_matrix(a, b, c)
    a2, b2, c2 = matrix_to_kuka_abc(rotation)
    assert c2 == 0.0
    assert b2 == pytest.approx(b, abs=1e-9)
    np.testing.assert_allclose(kuka_abc_to_matrix(a2, b2, c2), rotation, atol=1e-9)


def test_kuka_hand_computed_cases():
    # A = 90: X -> Y, Y -> -X.
    np.testing.assert_allclose(kuka_abc_to_matrix(90, 0, 0),
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # B = 90: X -> -Z, Z -> X.
    np.testing.assert_allclose(kuka_abc_to_matrix(0, 90, 0),
                               [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    # C = 90: Y -> Z, Z -> -Y.
    np.testing.assert_allclose(kuka_abc_to_matrix(0, 0, 90),
                               [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    # The paper's initial torch pose A=90, B=80, C=0: the wire (TCP X) points
    # down with a 10 deg lead along +Y of {W}, the forehand travel angle.
    wire = kuka_abc_to_matrix(90, 80, 0) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(wire, [0.0, math.cos(math.radians(80)),
                                      -math.sin(math.radians(80))], atol=1e-12)
    # Order matters: Rz(A) Ry(B) Rx(C), not the reverse.
    r = kuka_abc_to_matrix(30, 20, 10)
    s30, c30 = math.sin(math.radians(30)), math.cos(math.radians(30))
    s20, c20 = math.sin(math.radians(20)), math.cos(math.radians(20))
    s10, c10 = math.sin(math.radians(10)), math.cos(math.radians(10))
    assert r[0, 0] == pytest.approx(c30 * c20)
    assert r[2, 0] == pytest.approx(-s20)
    assert r[2, 1] == pytest.approx(c20 * s10)
    assert r[1, 2] == pytest.approx(s30 * s20 * c10 - c30 * s10)


@given(unit_quaternions)
@settings(max_examples=300, deadline=None)
def test_quaternion_round_trip(q):
    q = np.array(q) / np.linalg.norm(q)
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    # q and -q are the same rotation.
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9
    assert back[3] >= 0.0


@given(unit_quaternions, coords, coords, coords)
@settings(max_examples=200, deadline=None)
def test_homogeneous_inverse_and_pose_round_trip(q, x, y, z):
    q = np.array(q) / np.linalg.norm(q)
    transform = homogeneous(quaternion_to_matrix(q), [x, y, z])
    np.testing.assert_allclose(invert_homogeneous(transform) @ transform, np.eye(4), atol=1e-9)
    pose = Pose.from_matrix(transform)
    np.testing.assert_allclose(pose.to_matrix(), transform, atol=1e-9)
    np.testing.assert_allclose((pose @ pose.inverse()).to_matrix(), np.eye(4), atol=1e-9)


@given(coords, coords, coords, angles, b_angles, angles)
@settings(max_examples=200, deadline=None)
def test_pose_kuka_round_trip(x, y, z, a, b, c):
    got = Pose.from_kuka(x, y, z, a, b, c).to_kuka()
    np.testing.assert_allclose(got[:3], (x, y, z), atol=1e-9)
    for want, value in zip((a, b, c), got[3:]):
        assert abs(wrap_deg(value - want)) < 1e-9


@given(unit_quaternions, unit_quaternions, st.floats(min_value=0.0, max_value=1.0),
       st.booleans(), st.booleans())
@settings(max_examples=300, deadline=None)
def test_slerp_matches_scipy_on_the_shorter_arc(q0, q1, fraction, flip, near):
    from scipy.spatial.transform import Rotation, Slerp

    q0 = np.array(q0) / np.linalg.norm(q0)
    q1 = np.array(q1) / np.linalg.norm(q1)
    if near:        # the nearly-equal branch: a thousandth of a degree apart
        q1 = (Rotation.from_quat(q0) * Rotation.from_rotvec(q1[:3] * 1e-5)).as_quat()
    # 180 deg apart the shortest path is not unique (scipy may turn either way)
    assume(abs(float(q0 @ q1)) > 1e-3)
    if flip:        # the same rotation as -q: still the shorter arc
        q1 = -q1
    want = Slerp([0.0, 1.0], Rotation.from_quat([q0, q1]))([fraction])[0]
    got = slerp_quaternion(q0, q1, fraction)
    assert np.linalg.norm(got) == pytest.approx(1.0, abs=1e-12)
    assert np.degrees((want.inv() * Rotation.from_quat(got)).magnitude()) < 1e-7
    for end, q in ((0.0, q0), (1.0, q1)):     # the ends are the two orientations
        at_end = Rotation.from_quat(slerp_quaternion(q0, q1, end))
        assert np.degrees((Rotation.from_quat(q).inv() * at_end).magnitude()) < 1e-7


def test_chain_and_errors():
    b_h_g = Pose.from_kuka(370, 210, 100, 90, 80, 0)
    g_h_e = Pose.from_kuka(-236.6, -48.9, -18.4, 10, 5, -3)
    e_h_w = Pose.from_kuka(5, -3, 350, 180, 0, 1)
    b_h_w = b_h_g @ g_h_e @ e_h_w
    np.testing.assert_allclose(b_h_w.to_matrix(),
                               b_h_g.to_matrix() @ g_h_e.to_matrix() @ e_h_w.to_matrix(),
                               atol=1e-9)
    assert b_h_w.translation_error_mm(b_h_w) == 0.0
    rotated = b_h_w @ Pose.from_kuka(0, 0, 0, 2.5, 0, 0)
    assert b_h_w.rotation_error_deg(rotated) == pytest.approx(2.5, abs=1e-9)
    assert rotation_angle_deg(np.eye(3)) == 0.0
    points = b_h_w.transform_points(np.array([[1.0, 2.0, 3.0]]))
    np.testing.assert_allclose(points[0], (b_h_w.to_matrix() @ [1, 2, 3, 1])[:3])


def test_invalid_inputs_raise():
    with pytest.raises(GeometryError):
        quaternion_to_matrix(np.zeros(4))
    with pytest.raises(GeometryError):
        Pose(np.array([np.nan, 0, 0]))
    pose = Pose(np.zeros(3), np.array([0, 0, 0, 2.0]))
    assert pose.quaternion_xyzw[3] == 1.0
    with pytest.raises(ValueError):
        pose.position_mm[0] = 1.0
