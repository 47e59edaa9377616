"""Nodes qr_localizer and touch_sensing over real DDS, against in-process fakes of the
camera, the robot (RSI bridge action) and the welder's touch input."""

import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import SetBool
from weld_interfaces.action import MoveLinear, TouchSense
from weld_interfaces.msg import JointLocationArray, WelderState
from weld_interfaces.srv import Localize

from weld_core.conversions import (array_to_image, image_to_array, intrinsics_to_camera_info,
                                   msg_to_pose, pose_to_msg, pose_to_stamped, seconds_to_stamp)
from weld_core.frames import Pose
from weld_core.groove import VGroove
from weld_core.qos import IMAGE_QOS, LATCHED_QOS, STATE_QOS
from weld_localization.localization import marker_object_points
from weld_localization.qr_localizer_node import QrLocalizerNode
from weld_localization.synthetic import PinholeRenderer, look_at_marker, qr_texture
from weld_localization.torch_pose import TorchPoseParameters, initial_torch_pose
from weld_localization.touch_sensing_node import TouchSensingNode
from weld_core.action_client import ThreadSafeActionClient
from conftest import stop_spinning

K = np.array([[1400.0, 0.0, 640.0], [0.0, 1400.0, 512.0], [0.0, 0.0, 1.0]])
D = np.zeros(5)
M = 60.1
TCP = Pose.from_kuka(450.0, 0.0, 400.0, 0.0, 180.0 - 1e-9, 0.0)
HAND_EYE = Pose.from_kuka(-40.0, 10.0, 50.0, 0.0, 0.0, 0.0)


def wait_for(future, timeout_s=30.0):
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout_s), 'timed out'
    return future.result()


@pytest.fixture
def graph(ros_context):
    executor = MultiThreadedExecutor(num_threads=6, context=ros_context)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    thread = threading.Thread(target=executor.spin, daemon=True)
    yield add, thread
    stop_spinning(executor, thread, nodes)


class FakeCamera(Node):
    """Publishes one image (stamp 100.25 s), its camera_info and TCP poses around it."""

    def __init__(self, image, context):
        super().__init__('fake_camera', context=context)
        self.image = image
        self.image_pub = self.create_publisher(Image, '/camera/image_raw', IMAGE_QOS)
        self.info_pub = self.create_publisher(CameraInfo, '/camera/camera_info', IMAGE_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, '/rsi/tcp_pose', STATE_QOS)
        self.create_timer(0.1, self.tick)

    def tick(self):
        for t in np.arange(100.0, 100.6, 0.05):
            self.pose_pub.publish(pose_to_stamped(TCP, 'base', seconds_to_stamp(float(t))))
        stamp = seconds_to_stamp(100.25)
        self.info_pub.publish(intrinsics_to_camera_info(K, D, (1280, 1024), stamp))
        self.image_pub.publish(array_to_image(self.image, stamp))


def base_to_camera():
    return TCP.to_matrix() @ HAND_EYE.to_matrix()


def test_qr_localizer_returns_the_joints_in_sequence(ros_context, graph):
    add, thread = graph
    renderer = PinholeRenderer(K, D, (1280, 1024))
    placements, truth = [], {}
    for seq, offset in ((2, (80.0, 10.0)), (3, (-80.0, -30.0)), (1, (0.0, 40.0))):
        e_h_w = look_at_marker(340.0, 3.0 * seq, -4.0, 20.0 * seq, offset, M)
        placements.append((qr_texture(seq, f'J{seq}', M), e_h_w))
        truth[seq] = Pose.from_matrix(base_to_camera() @ e_h_w)
    add(FakeCamera(renderer.render(placements), ros_context))
    x, y, z, a, b, c = HAND_EYE.to_kuka()
    add(QrLocalizerNode(context=ros_context, parameter_overrides=[
        Parameter('hand_eye_file', value=''), Parameter('hand_eye_kuka', value=[x, y, z, a, b, c]),
        Parameter('expected_normal_base', value=[0.0, 0.0, 0.0])]))
    client_node = add(Node('client', context=ros_context))
    latched, debug = [], []
    client_node.create_subscription(JointLocationArray, '/localization/joints',
                                    latched.append, LATCHED_QOS)
    client_node.create_subscription(Image, '/localization/debug_image', debug.append, IMAGE_QOS)
    client = client_node.create_client(Localize, '/localization/localize')
    thread.start()
    assert client.wait_for_service(timeout_sec=10.0)
    response = wait_for(client.call_async(Localize.Request(timeout=5.0)))
    assert response.success, response.message
    assert [j.sequence_number for j in response.joints] == [1, 2, 3]
    for joint in response.joints:
        pose = msg_to_pose(joint.pose)
        assert pose.translation_error_mm(truth[joint.sequence_number]) < 1.5
        assert pose.rotation_error_deg(truth[joint.sequence_number]) < 1.0
        assert joint.header.frame_id == 'base' and joint.name == f'J{joint.sequence_number}'
        assert joint.reprojection_error_px < 1.0
        # corners I1..I4 where the true marker projects (u1, v1, ..., u4, v4)
        e_h_w = np.linalg.inv(base_to_camera()) @ truth[joint.sequence_number].to_matrix()
        expected = renderer.project(marker_object_points(M), e_h_w)
        np.testing.assert_allclose(np.reshape(joint.corners_px, (4, 2)), expected, atol=1.0)
    deadline = time.monotonic() + 10.0
    while (not latched or not debug) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert latched and [j.sequence_number for j in latched[-1].joints] == [1, 2, 3]
    # the debug image: the frame in colour with the detections drawn (green outlines)
    assert debug and (debug[-1].encoding, debug[-1].width, debug[-1].height) == \
        ('bgr8', 1280, 1024)
    drawn = image_to_array(debug[-1])
    u, v = np.round(np.reshape(response.joints[0].corners_px, (4, 2))[0]).astype(int)
    patch = drawn[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3)
    assert any((p[1] > 200) and (p[0] < 80) and (p[2] < 80) for p in patch)


def test_qr_localizer_refuses_two_markers_with_one_sequence_number(ros_context, graph):
    add, thread = graph
    renderer = PinholeRenderer(K, D, (1280, 1024))
    add(FakeCamera(renderer.render([
        (qr_texture(4, 'a', M), look_at_marker(340.0, offset_mm=(-90.0, 0.0))),
        (qr_texture(4, 'b', M), look_at_marker(340.0, offset_mm=(90.0, 0.0)))]), ros_context))
    add(QrLocalizerNode(context=ros_context, parameter_overrides=[
        Parameter('expected_normal_base', value=[0.0, 0.0, 0.0])]))
    client_node = add(Node('client', context=ros_context))
    client = client_node.create_client(Localize, '/localization/localize')
    thread.start()
    assert client.wait_for_service(timeout_sec=10.0)
    response = wait_for(client.call_async(Localize.Request(timeout=5.0)))
    assert not response.success and not response.joints
    assert 'sequence number 4' in response.message


def test_qr_localizer_reports_no_marker(ros_context, graph):
    add, thread = graph
    add(FakeCamera(np.full((1024, 1280), 120, np.uint8), ros_context))
    add(QrLocalizerNode(context=ros_context))
    client_node = add(Node('client', context=ros_context))
    client = client_node.create_client(Localize, '/localization/localize')
    thread.start()
    assert client.wait_for_service(timeout_sec=10.0)
    response = wait_for(client.call_async(Localize.Request(timeout=5.0)))
    assert not response.success
    assert 'no joint marker' in response.message


GROOVE = VGroove(thickness_mm=10.0, groove_angle_deg=60.0, root_gap_mm=2.0, root_face_mm=1.5)
# {W} in base: the marker on the right plate's top, its W1 3 mm from the groove edge
JOINT = Pose.from_kuka(500.0, 30.0, GROOVE.thickness_mm, 8.0, 0.0, 0.0)
EDGE_GAP_MM = 3.0


def surface_height_mm(point_base):
    """Top of the work below a point in base (the groove runs along Y of {W})."""
    x_w = JOINT.inverse().transform_points(point_base)[0, 0]
    u = x_w + EDGE_GAP_MM + GROOVE.top_width_mm() / 2.0
    half = GROOVE.top_width_mm() / 2.0
    if abs(u) >= half:
        h = GROOVE.thickness_mm
    elif abs(u) <= GROOVE.root_gap_mm / 2.0:
        h = 0.0
    else:
        h = GROOVE.root_face_mm + (abs(u) - GROOVE.root_gap_mm / 2.0) / GROOVE.bevel_slope
    return h


class FakeCell(Node):
    """The RSI bridge's move_linear (instant moves; a guarded one stops at the first
    point touching, to 0.01 mm) and the welder's touch input."""

    def __init__(self, start, context, sensing_switch=True):
        super().__init__('fake_cell', context=context)
        self.pose = start
        self.moves = []
        group = ReentrantCallbackGroup()
        self.sensing = False
        self.sensing_switches = []
        self.contacts = []
        self.state_pub = self.create_publisher(WelderState, '/welder/state', STATE_QOS)
        self.create_timer(0.02, self.publish_state, callback_group=group)
        ActionServer(self, MoveLinear, '/rsi/move_linear', self.execute, callback_group=group)
        if sensing_switch:
            self.create_service(SetBool, '/welder/touch_sensing', self.switch_sensing,
                                callback_group=group)

    def touching(self, pose=None):
        pose = pose or self.pose
        return bool(pose.position_mm[2] <= surface_height_mm(pose.position_mm))

    def publish_state(self):
        # the input is live only with the sensing on, as the welder's
        self.state_pub.publish(WelderState(touching=self.sensing and self.touching()))

    def switch_sensing(self, request, response):
        self.sensing = request.data
        self.sensing_switches.append(request.data)
        response.success = True
        return response

    def execute(self, goal_handle):
        target = msg_to_pose(goal_handle.request.target.pose)
        # the wire must not be dragged sideways while touching
        self.moves.append((self.touching(), self.pose, target))
        touched = False
        if goal_handle.request.stop_on_touch:
            start = self.pose.position_mm
            steps = int(np.ceil(np.linalg.norm(target.position_mm - start) / 0.01))
            for k in range(steps + 1):
                point = Pose(start + (target.position_mm - start) * k / max(steps, 1),
                             target.quaternion_xyzw)
                if self.touching(point):
                    target, touched = point, True
                    self.contacts.append(point)
                    break
        self.pose = target
        goal_handle.succeed()
        result = MoveLinear.Result(success=True, message='ok', touched=touched)
        result.final_pose = pose_to_stamped(target, 'base', self.get_clock().now().to_msg())
        return result


def touch_sense(ros_context, graph, sensing_switch=True, mode='guarded'):
    """Run touch sensing from the initial torch pose against a fake cell: (cell, result)."""
    add, thread = graph
    start = initial_torch_pose(JOINT, TorchPoseParameters(standoff_mm=12.0))
    cell = add(FakeCell(start, ros_context, sensing_switch))
    add(TouchSensingNode(context=ros_context,
                         parameter_overrides=[Parameter('search_mode', value=mode)]))
    client_node = add(Node('client', context=ros_context))
    client = ThreadSafeActionClient(client_node, TouchSense, '/touch_sensing/touch_sense')
    thread.start()
    assert client.wait_for_server(timeout_sec=10.0)
    handle = wait_for(client.send_goal_async(TouchSense.Goal(start_pose=pose_to_msg(start))))
    assert handle.accepted
    return cell, wait_for(handle.get_result_async(), 60.0).result


@pytest.mark.parametrize('mode', ['guarded', 'steps'])
def test_touch_sensing_ends_in_the_groove(ros_context, graph, mode):
    cell, result = touch_sense(ros_context, graph, mode=mode)
    assert result.success, result.message
    groove = np.array([result.groove_point.x, result.groove_point.y, result.groove_point.z]) * 1e3
    x_w = JOINT.inverse().transform_points(groove)[0, 0]
    assert -EDGE_GAP_MM - GROOVE.top_width_mm() < x_w < -EDGE_GAP_MM   # between the groove edges
    assert groove[2] < GROOVE.thickness_mm - 2.0                          # below the plate top
    assert result.touches == len(result.touched_z) >= 2
    for touching_before, before, after in cell.moves:
        lateral = np.linalg.norm((after.position_mm - before.position_mm)[:2])
        assert not (touching_before and lateral > 0.5), 'wire dragged while touching'
    assert not cell.touching()   # lifted off at the end
    if mode == 'guarded':
        # every touch where the robot stopped on it, at the surface; the welder's
        # switch is not used (the bridge switches the sensing with each probe)
        assert cell.sensing_switches == []
        assert [round(z * 1e3, 6) for z in result.touched_z] == \
            [round(c.position_mm[2], 6) for c in cell.contacts]
        for contact in cell.contacts:
            assert 0.0 <= surface_height_mm(contact.position_mm) - contact.position_mm[2] < 0.011
    else:
        assert cell.sensing_switches == [True, False]


def test_touch_sensing_without_the_welders_switch_fails_before_any_move(ros_context, graph):
    cell, result = touch_sense(ros_context, graph, sensing_switch=False, mode='steps')
    assert not result.success
    assert '/welder/touch_sensing is not available' in result.message
    assert cell.moves == []
