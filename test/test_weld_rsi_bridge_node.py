"""rsi_bridge and sim_cell as ROS 2 nodes: the action, the correction topic, stop, a stalled executor.

One test runs both nodes in this process (fast mode); one runs sim_cell in
another process (real time), as on a cell. The true TCP is read from
sim_cell's ``/sim/tcp_pose_true`` (published for the record) and its controller.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped, Vector3
from weld_core.action_client import ThreadSafeActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from weld_core.conversions import msg_to_pose, pose_to_stamped
from weld_core.frames import Pose
from weld_core.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS
from weld_interfaces.action import MoveLinear
from weld_interfaces.msg import PoseCorrection, RobotState
from weld_rsi_bridge.rsi_bridge_node import RsiBridgeNode
from weld_sim.sim_cell_node import SimCellNode

from conftest import REPO_ROOT, child_env

START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)


class Spinner:
    """Spins an executor on a thread; ``pause`` stalls it (a blocked ROS side)."""

    def __init__(self, context, nodes):
        self.executor = MultiThreadedExecutor(num_threads=4, context=context)
        for node in nodes:
            self.executor.add_node(node)
        self.running = True
        self.paused = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running:
            if self.paused.is_set():
                time.sleep(0.01)
                continue
            self.executor.spin_once(timeout_sec=0.02)

    def stop(self):
        self.running = False
        self.thread.join(timeout=2.0)
        self.executor.shutdown()


def wait_for(future, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while not future.done():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.01)
    return future.result()


class Client(Node):
    def __init__(self, context):
        super().__init__('rsi_test_client', context=context)
        self.move = ThreadSafeActionClient(self, MoveLinear, '/rsi/move_linear')
        self.correction = self.create_publisher(PoseCorrection, '/rsi/correction', COMMAND_QOS)
        self.stop = self.create_client(Trigger, '/rsi/stop')
        self.truth: PoseStamped | None = None
        self.state: RobotState | None = None
        self.status: dict = {}
        self.create_subscription(PoseStamped, '/sim/tcp_pose_true',
                                 lambda m: setattr(self, 'truth', m), STATE_QOS)
        self.create_subscription(RobotState, '/rsi/state', lambda m: setattr(self, 'state', m),
                                 STATE_QOS)
        self.create_subscription(String, '/sim/rsi_status',
                                 lambda m: setattr(self, 'status', json.loads(m.data)), LATCHED_QOS)

    def goal(self, frame, speed_m_s=0.03, accel=0.5, weave_width=0.0):
        goal = MoveLinear.Goal(target=pose_to_stamped(Pose.from_kuka(*frame), 'base',
                                                      self.get_clock().now().to_msg()),
                               speed=speed_m_s, acceleration=accel, weave_width=weave_width,
                               weave_frequency=2.0 if weave_width else 0.0)
        assert self.move.wait_for_server(timeout_sec=10.0)
        handle = wait_for(self.move.send_goal_async(goal))
        assert handle.accepted
        return wait_for(handle.get_result_async(), 60.0).result


def truth_pose(client: Client) -> Pose:
    return msg_to_pose(client.truth.pose)


def config_path(mode):
    return str(REPO_ROOT / 'config' / 'rsi' / 'sim' / f'RSI_EthernetConfig_{mode}.xml')


def test_nodes_in_process_fast_mode(ros_context):
    bridge = RsiBridgeNode(context=ros_context, parameter_overrides=[
        Parameter('rsi_config', value=config_path('relative')), Parameter('port', value=0),
        Parameter('bind_ip', value='127.0.0.1'), Parameter('robot_ip', value='127.0.0.1')])
    sim = SimCellNode(context=ros_context, parameter_overrides=[
        Parameter('rsi_config', value=config_path('relative')), Parameter('fast_mode', value=True),
        Parameter('pc_ip', value='127.0.0.1'), Parameter('pc_port', value=bridge.server.port),
        Parameter('max_real_time_factor', value=10.0)])
    client = Client(ros_context)
    spinner = Spinner(ros_context, [bridge, sim, client])
    try:
        # a state from before the link settles may say not connected (the fast-mode
        # controller holds its first datagram until the sensor answers): wait for one
        # that says connected
        deadline = time.monotonic() + 10
        while (client.truth is None or client.state is None or not client.state.connected) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert client.state is not None and client.state.connected

        target = (370.0, 180.0, 160.0, 3.0, 88.0, 0.0)
        result = client.goal(target)
        assert result.success, result.message
        # the true pose arrives over DDS a few cycles after the result on a loaded machine
        deadline = time.monotonic() + 5.0
        while truth_pose(client).translation_error_mm(Pose.from_kuka(*target)) >= 0.01 \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        truth = truth_pose(client)
        assert truth.translation_error_mm(Pose.from_kuka(*target)) < 0.01
        assert truth.rotation_error_deg(Pose.from_kuka(*target)) < 0.01
        assert msg_to_pose(result.final_pose.pose).translation_error_mm(Pose.from_kuka(*target)) < 0.01
        assert result.position_error < 1e-5

        # Out of limits: refused with a reason, no motion.
        before = sim.robot.position_mm.copy()
        refused = client.goal((370.0, 180.0, 900.0, 3.0, 88.0, 0.0))
        assert not refused.success and 'workspace' in refused.message
        refused = client.goal(target, speed_m_s=1.0)
        assert not refused.success and 'speed' in refused.message
        assert np.array_equal(sim.robot.position_mm, before)

        # Each correction is applied exactly once.
        for dx in (0.001, 0.0005):
            client.correction.publish(PoseCorrection(translation=Vector3(x=dx, y=0.0, z=-0.0002)))
        # applied at correction_rate_mm_s: wait for it to settle (a loaded machine is slow)
        expected = np.array([1.5, 0.0, -0.4])
        deadline = time.monotonic() + 20.0
        while (time.monotonic() < deadline
               and not np.allclose(sim.robot.position_mm - before, expected, atol=1e-4)):
            time.sleep(0.1)
        time.sleep(0.5)          # and nothing more arrives: each correction applied once
        assert np.allclose(sim.robot.position_mm - before, expected, atol=1e-4)
        assert client.state.correction_translation.x == pytest.approx(0.0015, abs=1e-9)

        # Cancel decelerates to a stop short of the target.
        far = (370.0, 330.0, 160.0, 3.0, 88.0, 0.0)
        goal = MoveLinear.Goal(target=pose_to_stamped(Pose.from_kuka(*far), 'base',
                                                      client.get_clock().now().to_msg()),
                               speed=0.01, acceleration=0.5)
        goal_handle = wait_for(client.move.send_goal_async(goal))
        time.sleep(0.3)
        wait_for(goal_handle.cancel_goal_async())
        response = wait_for(goal_handle.get_result_async())
        assert response.status == GoalStatus.STATUS_CANCELED
        assert response.result.message == 'cancelled'
        stopped_y = sim.robot.position_mm[1]
        assert 180.0 < stopped_y < 330.0 - 1.0
        time.sleep(0.3)
        assert sim.robot.position_mm[1] == stopped_y               # it stays stopped

        # A stalled ROS side (executor blocked for 1 s): replies go on, the robot never times out.
        delay_before = sim.robot.delay
        cycles_before = sim.robot.cycles
        spinner.paused.set()
        time.sleep(1.0)
        spinner.paused.clear()
        time.sleep(0.2)
        assert sim.robot.active
        assert sim.robot.cycles - cycles_before > 100
        assert sim.robot.delay - delay_before < 0.05 * (sim.robot.cycles - cycles_before)

        # /rsi/stop sends the RSI stop signal: the controller ends RSI.
        assert client.stop.wait_for_service(timeout_sec=5.0)
        response = wait_for(client.stop.call_async(Trigger.Request()))
        assert response.success
        deadline = time.monotonic() + 5
        while sim.robot.active and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not sim.robot.active and 'stop signal' in sim.robot.stop_reason
        # /sim/rsi_status comes at 5 Hz of a node that may wait for a loaded CPU
        deadline = time.monotonic() + 5.0
        while client.status.get('active') is not False and time.monotonic() < deadline:
            time.sleep(0.05)
        assert client.status.get('active') is False
    finally:
        spinner.stop()
        for node in (client, sim, bridge):
            node.destroy_node()


def test_sim_cell_in_another_process_real_time(ros_context):
    bridge = RsiBridgeNode(context=ros_context, parameter_overrides=[
        Parameter('rsi_config', value=config_path('absolute')),
        Parameter('correction_mode', value='absolute'), Parameter('port', value=0),
        Parameter('bind_ip', value='127.0.0.1')])
    process = subprocess.Popen(
        [sys.executable, '-m', 'weld_sim.sim_cell_node', '--ros-args',
         '-p', f'rsi_config:={config_path("absolute")}', '-p', 'correction_mode:=absolute',
         '-p', 'pc_ip:=127.0.0.1', '-p', f'pc_port:={bridge.server.port}'],
        env=child_env(), cwd=str(REPO_ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    client = Client(ros_context)
    spinner = Spinner(ros_context, [bridge, client])
    try:
        deadline = time.monotonic() + 20
        while (client.truth is None or not bridge.server.connected) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert bridge.server.connected, 'sim_cell never connected'
        target = (360.0, 215.0, 150.0, 0.0, 90.0, 0.0)
        result = client.goal(target, speed_m_s=0.02)
        assert result.success, result.message
        time.sleep(0.3)
        truth = truth_pose(client)
        assert truth.translation_error_mm(Pose.from_kuka(*target)) < 0.01
        assert truth.rotation_error_deg(Pose.from_kuka(*target)) < 0.01
        assert client.status.get('active') is True and client.status.get('mode') == 'absolute'
    finally:
        spinner.stop()
        client.destroy_node()
        bridge.destroy_node()
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def test_welder_channels_the_rsi_config_lacks_stop_the_bridge_at_start(ros_context, tmp_path):
    channels = tmp_path / 'welder_io.yaml'
    channels.write_text('outputs: {arc_on: {field: DiO, bit: 0}}\n'
                        'inputs: {arc_established: {field: Weld.Arc}}\n')
    with pytest.raises(SystemExit) as stop:
        RsiBridgeNode(context=ros_context, parameter_overrides=[
            Parameter('rsi_config', value=config_path('relative')), Parameter('port', value=0),
            Parameter('bind_ip', value='127.0.0.1'),
            Parameter('welder_io_file', value=str(channels))])
    assert stop.value.code == 2
