"""Angle compensation (paper Algorithms 2 and 3): sign conventions, the paper's form, the node."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from weld_core.frames import Pose, homogeneous, rotation_x, rotation_y, rotation_z
from weld_localization.angle_compensation import (CompensationError, compensate,
                                                  paper_algorithm_2, paper_algorithm_3,
                                                  signed_error_about_x_deg,
                                                  signed_error_about_z_deg)

JOINT = Pose.from_kuka(400.0, -120.0, 35.0, 7.0, 0.5, -1.0)

slopes = st.floats(min_value=-0.5, max_value=0.5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(slopes, st.floats(min_value=50, max_value=400), st.floats(min_value=-20, max_value=20))
def test_signed_forms_agree_with_the_papers_branch_form(slope, dy, phi):
    dx = slope * dy
    assert paper_algorithm_2(phi, 0.0, dx, 0.0, dy) == pytest.approx(
        phi + signed_error_about_z_deg(dx, dy), abs=1e-9)
    # Algorithm 3 corrects the torch's C, whose sign is opposite to the frame's X rotation
    assert paper_algorithm_3(phi, 0.0, dx, 0.0, dy) == pytest.approx(
        phi - signed_error_about_x_deg(dx, dy), abs=1e-9)


def test_sign_conventions_are_the_documented_ones():
    # seam heading toward -X of {W}: positive rotation about Z
    assert signed_error_about_z_deg(-10.0, 300.0) > 0
    # seam rising toward its end: positive rotation about X
    assert signed_error_about_x_deg(+5.0, 300.0) > 0
    # exact values
    assert signed_error_about_z_deg(-300.0 * math.tan(math.radians(3)), 300.0) == \
        pytest.approx(3.0)


@settings(max_examples=100, deadline=None)
@given(st.floats(-10, 10), st.floats(-5, 5), st.floats(-5, 5), st.floats(-20, 20),
       st.floats(-20, 20), st.floats(100, 300))
def test_corrected_frame_recovers_the_true_seam_frame(ez, ex, ey, ox, oy, length):
    true_local = homogeneous(rotation_z(ez) @ rotation_x(ex) @ rotation_y(ey),
                             np.array([ox, oy, 0.0]))
    true_seam = JOINT @ Pose.from_matrix(true_local)
    start = true_seam.transform_points(np.zeros(3))[0]
    end = true_seam.transform_points(np.array([0.0, length, 0.0]))[0]
    result = compensate(JOINT, np.array([start, end]), ey)
    assert result.error_about_z_deg == pytest.approx(ez, abs=1e-6)
    assert result.error_about_x_deg == pytest.approx(ex, abs=1e-6)
    assert result.error_about_y_deg == pytest.approx(ey, abs=1e-9)
    assert result.seam_frame.translation_error_mm(true_seam) < 1e-6
    assert result.seam_frame.rotation_error_deg(true_seam) < 1e-4   # arccos resolution
    assert result.seam_length_mm == pytest.approx(length)


def test_three_points_fit_the_line_and_noise_averages_out():
    rng = np.random.default_rng(0)
    true_seam = JOINT @ Pose.from_matrix(homogeneous(rotation_z(4.0) @ rotation_x(-2.0),
                                                     np.zeros(3)))
    ys = np.array([0.0, 150.0, 300.0])
    pts = true_seam.transform_points(np.column_stack((np.zeros(3), ys, np.zeros(3))))
    result = compensate(JOINT, pts + rng.normal(0, 0.05, pts.shape))
    assert result.error_about_z_deg == pytest.approx(4.0, abs=0.05)
    assert result.error_about_x_deg == pytest.approx(-2.0, abs=0.05)


@pytest.mark.parametrize('points, match', [
    (np.zeros((1, 3)), 'two 3-D'),
    (np.array([[0, 0, 0], [0, 5, 0]], float), 'apart'),
    (np.array([[0, 0, 0], [np.nan, 5, 0]], float), 'finite'),
    (np.array([[0, 300, 0], [0, 0, 0]], float), '-Y'),
    (np.array([[0, 0, 0], [200, 300, 0]], float), 'exceeds'),
])
def test_bad_inputs_are_refused_with_a_reason(points, match):
    with pytest.raises(CompensationError, match=match):
        compensate(Pose(), points)


def test_node_serves_compensate(ros_context):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from weld_core.conversions import point_to_msg, pose_to_msg, msg_to_pose
    from weld_interfaces.srv import Compensate
    from weld_localization.angle_compensation_node import AngleCompensationNode

    server = AngleCompensationNode(context=ros_context)
    client_node = Node('compensation_client', context=ros_context)
    client = client_node.create_client(Compensate, '/angle_compensation/compensate')
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(server)
    executor.add_node(client_node)
    try:
        assert _wait(executor, client.wait_for_service, 10.0)
        true_seam = JOINT @ Pose.from_matrix(homogeneous(rotation_z(-3.0) @ rotation_x(1.0),
                                                         np.zeros(3)))
        start = true_seam.transform_points(np.zeros(3))[0]
        end = true_seam.transform_points(np.array([0.0, 300.0, 0.0]))[0]
        req = Compensate.Request(joint_pose=pose_to_msg(JOINT), start_point=point_to_msg(start),
                                 end_point=point_to_msg(end), top_tilt=math.radians(0.5))
        resp = _call(executor, client, req)
        assert resp.success, resp.message
        assert math.degrees(resp.error_about_z) == pytest.approx(-3.0, abs=1e-6)
        assert math.degrees(resp.error_about_x) == pytest.approx(1.0, abs=1e-6)
        assert math.degrees(resp.error_about_y) == pytest.approx(0.5, abs=1e-6)
        assert msg_to_pose(resp.seam_frame).translation_error_mm(true_seam) < 1e-3
        # a bad request is a failure with a reason, and the node keeps serving
        bad = Compensate.Request(joint_pose=pose_to_msg(JOINT), start_point=point_to_msg(end),
                                 end_point=point_to_msg(start))
        resp = _call(executor, client, bad)
        assert not resp.success and '-Y' in resp.message
        # parameter updates outside the range are rejected
        from rclpy.parameter import Parameter
        result = server.set_parameters([Parameter('max_correction_deg', value=90.0)])
        assert not result[0].successful
    finally:
        executor.shutdown()
        server.destroy_node()
        client_node.destroy_node()


def _wait(executor, predicate, timeout_s):
    import time
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate(timeout_sec=0.0):
            return True
        executor.spin_once(timeout_sec=0.1)
    return False


def _call(executor, client, request):
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.done(), 'service call timed out'
    return future.result()
