"""laser_profiler node: /laser/scan_seam on the paper's three joints.

The cell here is an in-process stand-in: a MoveLinear action server that moves
the TCP in 0.5 mm steps (simulated stamps), publishing /rsi/tcp_pose and, for
every step, a profile rendered by weld_sim's ProfilerModel of the paper's
scene at the true sensor pose (noise, dropouts, outliers, occlusion). The
node under test is the real one, over DDS. (The same scans against the
simulated cell, sim_cell + rsi_bridge over RSI UDP, are in
test_weld_laser_sim_scan.py.)
"""
import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2

from weld_core.conversions import (msg_to_point, msg_to_pose, pose_to_msg, pose_to_stamped,
                                   profile_to_pointcloud2, seconds_to_stamp)
from weld_core.frames import Pose, rotation_y, homogeneous
from weld_core.qos import SENSOR_QOS, STATE_QOS
from weld_interfaces.action import MoveLinear, ScanSeam
from weld_laser.laser_profiler_node import LaserProfilerNode
from weld_sim.calibration import CellCalibration
from weld_sim.profiler_model import ProfilerModel
from weld_sim.scene import load_scene
from weld_core.action_client import ThreadSafeActionClient
from conftest import stop_spinning

SCENE = load_scene('config/scenes/paper_three_joints.yaml')
HAND_LASER = CellCalibration().hand_laser
STEP_MM = 1.0
APPROACH_MM_S = 100.0   # moves at this speed are approaches: coarse steps


class FakeCell(Node):
    """MoveLinear server + TCP pose + rendered profiles, in simulated time."""

    def __init__(self, context, start: Pose):
        super().__init__('fake_cell', context=context)
        group = ReentrantCallbackGroup()
        self.pose = start
        self.t = time.time()   # stamps run ahead of the wall clock, as sim time may
        self.model = ProfilerModel(SCENE)
        self.rng = np.random.default_rng(11)
        self.pose_pub = self.create_publisher(PoseStamped, '/rsi/tcp_pose', STATE_QOS)
        self.cloud_pub = self.create_publisher(PointCloud2, '/scancontrol_pointcloud', SENSOR_QOS)
        self.server = ActionServer(self, MoveLinear, '/rsi/move_linear', self._execute,
                                   callback_group=group)
        self.moves = []

    def _execute(self, handle):
        goal = handle.request
        target = msg_to_pose(goal.target.pose)
        speed = goal.speed * 1e3
        start = self.pose
        started_s = self.t
        self.moves.append((start, target, speed))
        distance = start.translation_error_mm(target)
        step_mm = STEP_MM if speed < APPROACH_MM_S else max(STEP_MM, distance / 10.0)
        steps = max(1, int(math.ceil(distance / step_mm)))
        dt = distance / steps / speed
        for i in range(1, steps + 1):
            f = i / steps
            # the profile half a step before the pose: it waits for this pose
            mid = _lerp(start, target, (i - 0.5) / steps)
            self._publish_profile(mid, self.t + 0.5 * dt)
            self.t += dt
            self.pose = _lerp(start, target, f)
            self.pose_pub.publish(pose_to_stamped(self.pose, 'base', seconds_to_stamp(self.t)))
            if i % 10 == 0:
                fb = MoveLinear.Feedback(progress=f)
                handle.publish_feedback(fb)
            time.sleep(0.003)   # best-effort profiles: do not outrun the subscriber
        finished_s = self.t
        # a few more poses so that the last profiles get tagged
        for _ in range(3):
            self.t += dt
            self.pose_pub.publish(pose_to_stamped(self.pose, 'base', seconds_to_stamp(self.t)))
        handle.succeed()
        # the path's cycles, as the bridge reports them
        return MoveLinear.Result(success=True, message='done',
                                 final_pose=pose_to_stamped(self.pose, 'base',
                                                            seconds_to_stamp(self.t)),
                                 started=seconds_to_stamp(started_s),
                                 finished=seconds_to_stamp(finished_s))

    def _publish_profile(self, tcp: Pose, stamp_s: float):
        profile = self.model.render(tcp @ HAND_LASER, rng=self.rng)
        self.cloud_pub.publish(profile_to_pointcloud2(profile.x_mm, profile.z_mm,
                                                      seconds_to_stamp(stamp_s)))


def _lerp(a: Pose, b: Pose, f: float) -> Pose:
    from scipy.spatial.transform import Rotation, Slerp
    q = Slerp([0, 1], Rotation.from_quat([a.quaternion_xyzw, b.quaternion_xyzw]))([f]).as_quat()[0]
    return Pose((1 - f) * a.position_mm + f * b.position_mm, q)


@pytest.fixture
def graph(ros_context):
    laser = LaserProfilerNode(context=ros_context, parameter_overrides=[
        Parameter('hand_laser_file', value=''),
        Parameter('hand_laser_xyz_mm', value=[float(v) for v in HAND_LASER.position_mm]),
        Parameter('hand_laser_quat_xyzw', value=[float(v) for v in HAND_LASER.quaternion_xyzw]),
        Parameter('max_scan_speed_mm_s', value=200.0),
        Parameter('approach_speed_mm_s', value=APPROACH_MM_S)])
    cell = FakeCell(ros_context, Pose.from_kuka(300.0, 0.0, 200.0, 0.0, 90.0, 0.0))
    client_node = Node('scan_client', context=ros_context)
    executor = MultiThreadedExecutor(num_threads=6, context=ros_context)
    for n in (laser, cell, client_node):
        executor.add_node(n)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield laser, cell, client_node
    stop_spinning(executor, thread, (laser, cell, client_node))


def _scan(client_node, goal, timeout_s=120.0):
    client = ThreadSafeActionClient(client_node, ScanSeam, '/laser/scan_seam')
    assert client.wait_for_server(timeout_sec=15.0)
    feedback = []
    handle_future = client.send_goal_async(goal, feedback_callback=feedback.append)
    _wait(handle_future, 10.0)
    handle = handle_future.result()
    if not handle.accepted:
        return None, feedback
    result_future = handle.get_result_async()
    _wait(result_future, timeout_s)
    return result_future.result().result, feedback


def _wait(future, timeout_s):
    end = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < end:
        time.sleep(0.02)
    assert future.done(), 'timed out'


def test_scan_seam_measures_the_papers_three_joints(graph):
    laser, cell, client_node = graph
    for joint in SCENE.joints:
        truth = joint.seam_pose
        g = joint.groove
        # goal frame: the true seam, 20 mm before its start, turned 1 deg about Y
        # (the tilt the compensation must find)
        frame = truth @ Pose(np.array([0.0, -20.0, 0.0])) @ Pose.from_matrix(
            homogeneous(rotation_y(1.0), np.zeros(3)))
        goal = ScanSeam.Goal(joint_sequence=joint.sequence, seam_frame=pose_to_msg(frame),
                             scan_length=0.340, speed=0.05, profile_spacing=0.001)
        result, feedback = _scan(client_node, goal)
        assert result is not None and result.success, result.message if result else 'rejected'
        f = result.features
        assert f.joint_sequence == joint.sequence and f.header.frame_id == 'base'
        assert f.thickness.value * 1e3 == pytest.approx(g.thickness_mm, abs=0.2)
        assert math.degrees(f.groove_angle.value) == pytest.approx(g.groove_angle_deg, abs=0.3)
        assert f.root_gap.value * 1e3 == pytest.approx(g.root_gap_mm, abs=0.2)
        assert f.root_face.value * 1e3 == pytest.approx(g.root_face_mm, abs=0.2)
        assert f.length * 1e3 == pytest.approx(g.length_mm, abs=1.5)
        assert f.thickness.samples > 250 and f.thickness.spread * 1e3 < 0.1
        start = msg_to_point(f.start_point)
        end = msg_to_point(f.end_point)
        inv = truth.inverse()
        assert np.abs(inv.transform_points(start)[0] - [0, 0, 0]).max() < 1.0
        assert np.abs(inv.transform_points(end)[0] - [0, g.length_mm, 0]).max() < 1.0
        assert math.degrees(f.top_tilt) == pytest.approx(-1.0, abs=0.1)
        assert len(result.seam_path.poses) > 250
        assert result.seam_path.header.frame_id == 'base'
        assert len(result.profiles) > 250 and feedback
    # the scan went forward and back, at the scan speed
    speeds = [m[2] for m in cell.moves]
    assert speeds.count(pytest.approx(50.0)) == 2 * len(SCENE.joints)
    # a re-scan (single pass) measures against the groove of the measuring scan and
    # never replaces it, whatever it sees: here joint 3 (9.87 mm) re-scanned as joint 1
    reference = laser._grooves[1]
    assert reference.thickness_mm == pytest.approx(SCENE.joint(1).groove.thickness_mm, abs=0.2)
    frame = SCENE.joint(3).seam_pose @ Pose(np.array([0.0, -20.0, 0.0]))
    rescan, _ = _scan(client_node, ScanSeam.Goal(joint_sequence=1, seam_frame=pose_to_msg(frame),
                                                 scan_length=0.340, speed=0.05,
                                                 profile_spacing=0.001, single_pass=True))
    assert rescan is not None and rescan.success and len(rescan.profiles) > 150
    assert laser._grooves[1] is reference


def test_bad_goal_is_rejected_and_robot_failure_is_reported(graph):
    laser, cell, client_node = graph
    frame = SCENE.joints[0].seam_pose
    too_fast = ScanSeam.Goal(joint_sequence=1, seam_frame=pose_to_msg(frame), scan_length=0.3,
                             speed=5.0, profile_spacing=0.001)
    result, _ = _scan(client_node, too_fast)
    assert result is None
    # a scan beside the joints: no groove anywhere -> failure with a reason, no crash
    away = Pose(np.array([-400.0, 0.0, -36.0]), frame.quaternion_xyzw)
    goal = ScanSeam.Goal(joint_sequence=1, seam_frame=pose_to_msg(away), scan_length=0.05,
                         speed=0.1, profile_spacing=0.001)
    result, _ = _scan(client_node, goal)
    assert result is not None and not result.success
    assert 'valid profiles' in result.message


def test_bad_hand_laser_file_is_a_clear_start_error(tmp_path, ros_domain_id):
    import subprocess
    import sys

    from conftest import child_env
    bad = tmp_path / 'hand_laser.yaml'
    broken = tmp_path / 'broken.yaml'
    bad.write_text('translation_mm: [1, 2]\n')
    broken.write_text('translation_mm: [1, 2\n')      # not YAML
    for path, reason in ((bad, 'kuka_abc_deg'), (broken, 'not valid YAML')):
        proc = subprocess.run(
            [sys.executable, '-c', 'from weld_laser.laser_profiler_node import main; main()',
             '--ros-args', '-p', f'hand_laser_file:={path}'],
            env=child_env(), capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert 'hand_laser_file' in proc.stderr and reason in proc.stderr, proc.stderr
        assert 'Traceback' not in proc.stderr
