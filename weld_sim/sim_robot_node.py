"""sim_robot: the simulated KUKA controller, speaking RSI over UDP like a KR C4.

The controller runs on its own thread (:class:`weld_sim.rsi_robot.RsiRobotLoop`).
Real-time mode: a datagram every 4 (or 12) ms of wall clock. Fast mode: the
next datagram as soon as the reply is in; it then owns sim time and publishes
``/clock`` in cycle steps (every ``clock_every_n_cycles`` cycles), capped by
``max_real_time_factor`` and held in lockstep with the simulated sensors
(:mod:`weld_sim.pacing`): a cycle runs only while its sim time is within the
horizon every sensor last published on ``/sim/pace``.

Interfaces:
    topic ``/clock`` (rosgraph_msgs/Clock, fast mode)
    topic ``/sim/pace`` (std_msgs/Header, subscribed in fast mode): frame_id names the
        sensor, stamp is the sim time it can follow up to (zero: it does not pace)
    topic ``/sim/tcp_pose_true`` (geometry_msgs/PoseStamped, base, m): the true TCP pose
    topic ``/sim/rsi_status`` (std_msgs/String JSON, latched): active, stop reason, Delay, IPOC
    service ``/sim/rsi_reset`` (std_srvs/Trigger): restart RSI after a stop
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from weld_core.conversions import seconds_to_stamp, stamp_to_seconds
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import CLOCK_QOS, COMMAND_QOS, LATCHED_QOS, STATE_QOS
from weld_rsi_bridge.conversions import frame_to_stamped
from weld_rsi_bridge.protocol import load_rsi_config
from weld_sim.pacing import PaceGate
from weld_sim.rsi_robot import CorrectionLimits, KinematicModel, RsiRobot, RsiRobotLoop

DEFAULT_CONFIG = str(Path(__file__).resolve().parents[1] / 'config' / 'rsi' / 'sim' /
                     'RSI_EthernetConfig_relative.xml')
# A KR3 R540-reachable pose above the work, torch (TCP X) pointing down.
DEFAULT_START = [350.0, 200.0, 150.0, 0.0, 90.0, 0.0]


def _parameters() -> list[Param]:
    """The node's parameters: all read-only but max_real_time_factor."""
    return [
        Param('rsi_config', DEFAULT_CONFIG, 'RSI_EthernetConfig.xml of the controller',
              read_only=True),
        Param('correction_mode', 'relative', 'RSI_ON mode: relative or absolute', read_only=True),
        Param('cycle_ms', 4, 'RSI cycle, ms: 4 (#IPO_FAST) or 12 (#IPO)', 4, 12, read_only=True),
        Param('fast_mode', False, 'next datagram as soon as the reply is in; publish /clock',
              read_only=True),
        Param('fast_reply_timeout_ms', 50.0, 'fast mode: wait for a reply before counting the '
              'cycle late, ms', 1.0, 1000.0, read_only=True),
        Param('max_real_time_factor', 0.0, 'fast mode: cap of sim time / wall time (0: none)',
              0.0, 1000.0),
        Param('start_pose', DEFAULT_START, 'TCP pose where RSI starts: X, Y, Z mm, A, B, C deg',
              read_only=True),
        Param('tool_x_mm', 150.0, 'flange to TCP along flange X (kinematic model), mm',
              0.0, 500.0, read_only=True),
        Param('joints_every_n_cycles', 1, 'update AIPos (inverse kinematics) every N moving '
              'cycles; RIst is exact every cycle', 1, 1000, read_only=True),
        Param('timeout_cycles', 100, 'late cycles in a row that stop RSI (KSS29002)',
              1, 100000, read_only=True),
        Param('max_offset_mm', 1000.0, 'correction limit: total offset per axis from the RSI '
              'start, mm', 0.0, 5000.0, read_only=True),
        Param('max_offset_deg', 90.0, 'correction limit: total rotation from the RSI start, deg',
              0.0, 180.0, read_only=True),
        Param('max_step_mm', 2.0, 'correction limit: translation in one cycle, mm',
              0.0, 100.0, read_only=True),
        Param('max_step_deg', 1.0, 'correction limit: rotation in one cycle, deg',
              0.0, 90.0, read_only=True),
        Param('pc_ip', '', "override of the config's IP_NUMBER (empty: use it)", read_only=True),
        Param('pc_port', 0, "override of the config's PORT (0: use it)", 0, 65535,
              read_only=True),
        Param('clock_every_n_cycles', 1, 'fast mode: publish /clock every N cycles',
              1, 1000, read_only=True),
        Param('pose_every_n_cycles', 1, 'publish /sim/tcp_pose_true every N cycles',
              1, 1000, read_only=True),
        Param('rt_priority', 0, 'SCHED_FIFO priority of the controller thread, 1..99 (0: normal '
              'scheduling); where not permitted it runs normally and logs so', 0, 99,
              read_only=True),
        Param('pace_timeout_s', 5.0, 'fast mode: wall time a simulated sensor on /sim/pace may '
              'hold sim time without a new horizon before it is dropped, s', 0.1, 600.0,
              read_only=True),
        Param('sim_start_time_s', 1.0, 'fast mode: sim time at the first cycle, s',
              0.0, 1.0e9, read_only=True),
    ]


class SimRobotNode(Node):
    """The simulated RSI controller as a node (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides)."""
        super().__init__('sim_robot', **kwargs)
        p = declare(self, _parameters())
        config = load_rsi_config(p['rsi_config'])
        if len(p['start_pose']) != 6:
            raise ValueError('parameter start_pose needs 6 values: X, Y, Z mm, A, B, C deg')
        limits = CorrectionLimits(p['max_offset_mm'], p['max_offset_deg'], p['max_step_mm'],
                                  p['max_step_deg'])
        # Fast mode: IPOC (ms) is the sim time, so a bridge can stamp from it (stamp_from_ipoc).
        ipoc_start = int(round(p['sim_start_time_s'] * 1000)) if p['fast_mode'] else 435413237
        self.robot = RsiRobot(config, tuple(p['start_pose']), p['correction_mode'],
                              p['cycle_ms'] / 1000.0, p['timeout_cycles'], limits,
                              ipoc_start=ipoc_start,
                              model=KinematicModel(tool_x_mm=p['tool_x_mm']),
                              joints_every_n_cycles=p['joints_every_n_cycles'])
        self.robot.sim_time_s = p['sim_start_time_s']
        self._fast = p['fast_mode']
        self._clock_every = p['clock_every_n_cycles']
        self._pose_every = p['pose_every_n_cycles']
        self._clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS) if self._fast else None
        self._pose_pub = self.create_publisher(PoseStamped, '/sim/tcp_pose_true', STATE_QOS)
        self._status_pub = self.create_publisher(String, '/sim/rsi_status', LATCHED_QOS)
        self.create_service(Trigger, '/sim/rsi_reset', self._on_reset)
        self.pace_gate = PaceGate(timeout_s=p['pace_timeout_s'])
        if self._fast:
            self.create_subscription(Header, '/sim/pace', self._on_pace, COMMAND_QOS)
        address = (p['pc_ip'] or config.ip_number, p['pc_port'] or config.port)
        self.loop = RsiRobotLoop(self.robot, address, fast_mode=self._fast,
                                 fast_reply_timeout_s=p['fast_reply_timeout_ms'] / 1000.0,
                                 max_real_time_factor=p['max_real_time_factor'],
                                 on_cycle=self._on_cycle, rt_priority=p['rt_priority'],
                                 pace=self.pace_gate if self._fast else None)
        self._last_status = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.2, self._publish_status, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.loop.start()
        self.get_logger().info(
            f'simulated KUKA controller sending to {address[0]}:{address[1]} from port '
            f'{self.loop.address[1]} ({p["correction_mode"]}, {p["cycle_ms"]} ms, '
            f'{"fast mode" if self._fast else "real time"}), RSI started at {p["start_pose"]}')

    def _on_pace(self, msg: Header) -> None:
        was = self.pace_gate.sources
        self.pace_gate.update(msg.frame_id, stamp_to_seconds(msg.stamp), time.monotonic())
        if msg.frame_id not in was and msg.frame_id in self.pace_gate.sources:
            self.get_logger().info(f'sim time now waits for {msg.frame_id!r} too '
                                   f'(pacing: {", ".join(self.pace_gate.sources)})')

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'max_real_time_factor':
                self.loop.max_real_time_factor = float(parameter.value)
        return SetParametersResult(successful=True)

    def _stamp(self):
        return seconds_to_stamp(self.robot.sim_time_s) if self._fast else \
            self.get_clock().now().to_msg()

    def _on_cycle(self, robot: RsiRobot) -> None:
        # On the controller thread, after the cycle: publish the truth and the clock.
        if self._fast and robot.cycles % self._clock_every == 0:
            self._clock_pub.publish(ClockMsg(clock=seconds_to_stamp(robot.sim_time_s)))
        if robot.cycles % self._pose_every == 0:
            self._pose_pub.publish(frame_to_stamped(robot.frame, self._stamp()))

    def _publish_status(self) -> None:
        robot = self.robot
        status = {'active': robot.active, 'stop_reason': robot.stop_reason, 'delay': robot.delay,
                  'late_in_row': robot.late_in_row, 'ipoc': robot.ipoc, 'cycles': robot.cycles,
                  'sim_time_s': round(robot.sim_time_s, 6), 'out_of_reach': robot.out_of_reach,
                  'mode': robot.mode, 'fast_mode': self._fast}
        key = (status['active'], status['stop_reason'], status['delay'], status['out_of_reach'])
        while self.pace_gate.dropped:
            self.get_logger().warning(
                f'{self.pace_gate.dropped.pop(0)!r} held sim time for more than '
                f'{self.pace_gate.timeout_s:g} s without a new horizon: it paces no more '
                'until it publishes one')
        while self.loop.events:
            message = self.loop.events.pop(0)
            self.get_logger().warning(message)
        self._last_status = key
        self._status_pub.publish(String(data=json.dumps(status)))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.robot.stop_reason
        self.loop.restart()
        response.success = True
        response.message = f'RSI restarted at the current pose (was: {was or "running"})'
        self.get_logger().info(response.message)
        return response

    def destroy_node(self) -> None:
        """Stop the controller thread, then destroy the node."""
        self.loop.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run sim_robot."""
    run_node(SimRobotNode, args)


if __name__ == '__main__':
    main()
