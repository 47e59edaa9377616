"""rsi_bridge: the node that moves the robot through KUKA RSI.

The RSI exchange runs in a process of its own
(:mod:`weld_rsi_bridge.loop_process`: the UDP server and the controller, no
ROS); this node only sends commands to it and reads the state it reports, so
neither a stalled executor nor this process's GIL ever delays a reply, and if
this process dies the loop sends the RSI stop signal and exits.

Interfaces:
    action ``/rsi/move_linear`` (weld_interfaces/MoveLinear; a goal with ``arc_on`` welds,
        one with ``stop_on_touch`` stops where the wire touches: the welder's I/O in the
        RSI fields ``welder_io_file`` names)
    topic ``/rsi/tcp_pose`` (geometry_msgs/PoseStamped, base, measured RIst, from the RSI thread)
    topic ``/rsi/state`` (weld_interfaces/RobotState)
    subscription ``/rsi/correction`` (weld_interfaces/PoseCorrection): each applied once
    services ``/rsi/stop``, ``/rsi/reset``, ``/rsi/clear_correction`` (std_srvs/Trigger)
    with ``welder_io_file``: topic ``/rsi/welder_io`` (weld_interfaces/WelderIO: the
        welder's outputs and inputs, with each state and in each cycle they change) and
        service ``/rsi/set_welder_io`` (weld_interfaces/SetWelderIO: the outputs, for
        ``welder_io``; during a move only all off, which stops a move that welds or touches)
"""

from __future__ import annotations

import math
from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from geometry_msgs.msg import PoseStamped
from std_srvs.srv import Trigger

from weld_core.async_wait import run_in_thread
from weld_core.conversions import ConversionError, msg_to_pose, msg_to_vector, seconds_to_stamp
from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import COMMAND_QOS, STATE_QOS
from weld_core.units import MM_PER_M
from weld_interfaces.action import MoveLinear
from weld_interfaces.msg import PoseCorrection, RobotState, WelderIO
from weld_interfaces.srv import SetWelderIO
from weld_rsi_bridge.controller import MODES
from weld_rsi_bridge.conversions import (arc_from_goal, correction_from_msg, frame_to_stamped,
                                         state_to_msg, weave_from_goal, welder_io_to_msg,
                                         welder_outputs_from_request)
from weld_rsi_bridge.errors import LimitError, MoveRejected
from weld_rsi_bridge.loop_process import RsiLoopProcess
from weld_rsi_bridge.protocol import load_rsi_config
from weld_rsi_bridge.safety import SafetyLimits
from weld_rsi_bridge.welder_channels import load_welder_channels

DEFAULT_CONFIG = str(Path(__file__).resolve().parents[1] / 'config' / 'rsi' / 'sim' /
                     'RSI_EthernetConfig_relative.xml')

# the safety limits: changeable at run time while no move executes
_LIMIT_PARAMETERS = (
    Param('max_step_translation_mm', 1.0, 'largest commanded translation in one RSI cycle, mm',
          0.001, 10.0),
    Param('max_step_rotation_deg', 0.5, 'largest commanded rotation in one RSI cycle, deg',
          0.0001, 5.0),
    Param('max_speed_mm_s', 250.0, 'highest move speed accepted, mm/s', 0.1, 2000.0),
    Param('max_acceleration_mm_s2', 2000.0, 'highest move acceleration accepted, mm/s^2',
          1.0, 20000.0),
    Param('max_weave_width_mm', 20.0, 'widest weave accepted (peak to peak), mm', 0.0, 100.0),
    Param('max_weave_frequency_hz', 10.0, 'fastest weave accepted, Hz', 0.0, 50.0),
    Param('correction_rate_mm_s', 20.0, 'rate at which sensor corrections are applied, mm/s',
          0.01, 500.0),
    Param('correction_rate_deg_s', 10.0,
          'rate at which rotational sensor corrections are applied, deg/s', 0.01, 200.0),
    Param('max_total_correction_mm', 50.0, 'largest cumulative sensor correction, mm',
          0.0, 1000.0),
    Param('max_total_correction_deg', 15.0, 'largest cumulative rotational sensor correction, deg',
          0.0, 180.0),
)
_LIMIT_NAMES = tuple(p.name for p in _LIMIT_PARAMETERS)


def _parameters() -> list[Param]:
    """The node's parameters (see the module docstring)."""
    return [
        Param('rsi_config', DEFAULT_CONFIG, 'path of the RSI_EthernetConfig.xml the controller '
              'uses', read_only=True),
        Param('correction_mode', 'relative', 'RSI_ON mode of the KRL program: relative or '
              'absolute', read_only=True),
        Param('robot_ip', '', "the controller's IP; empty: lock onto the first sender",
              read_only=True),
        Param('bind_ip', '0.0.0.0', 'local address to listen on', read_only=True),
        Param('port', -1, 'local UDP port; -1: PORT of rsi_config, 0: any free port',
              -1, 65535, read_only=True),
        Param('cycle_ms', 4, 'RSI cycle: 4 (#IPO_FAST) or 12 (#IPO), ms', 4, 12, read_only=True),
        Param('stop_signal', 'Stop', 'RECEIVE field that carries the RSI stop signal',
              read_only=True),
        Param('watchdog_ms', 100, 'silence after which the robot counts as disconnected, ms',
              8, 10000),
        Param('ros_timeout_s', 3.0, 'heartbeat silence of this node after which the RSI thread '
              'sends the stop signal, s (0: off)', 0.0, 60.0),
        Param('pose_publish_every_n', 1, 'publish /rsi/tcp_pose every N RSI cycles',
              1, 1000, read_only=True),
        Param('rt_priority', 50, 'SCHED_FIFO priority of the RSI loop process, 1..99 (0: normal '
              'scheduling); needs CAP_SYS_NICE or an rtprio limit, else it runs normally and '
              'logs so', 0, 99, read_only=True),
        Param('stamp_from_ipoc', False, 'stamp messages with IPOC / 1000 s instead of the node '
              "clock: in fast mode the simulated controller's IPOC is its sim time in ms, so the bridge needs "
              'no /clock subscription (run it with use_sim_time false)', read_only=True),
        Param('state_rate_hz', 20.0, 'rate of /rsi/state, Hz (wall clock)', 0.1, 250.0,
              read_only=True),
        Param('rotation_speed_deg_s', 60.0, 'highest orientation speed of moves, deg/s',
              0.1, 720.0, read_only=True),
        Param('welder_io_file', '', "which RSI fields carry the welder's signals "
              '(weld_rsi_bridge.welder_channels); empty: no welder, moves with the arc are '
              'refused', read_only=True),
        Param('arc_start_timeout_s', 1.0, 'a move that welds fails, before it moves, when the '
              'arc is not established this long after arc on, s', 0.01, 10.0, read_only=True),
        Param('arc_loss_s', 0.02, 'an arc reported out this long during a pass is lost: the '
              'move stops on a ramp, arc off, s', 0.004, 1.0, read_only=True),
        Param('workspace_min_mm', [-600.0, -600.0, -100.0],
              'lower corner of the allowed TCP box in base, mm'),
        Param('workspace_max_mm', [600.0, 600.0, 700.0],
              'upper corner of the allowed TCP box in base, mm'),
        *_LIMIT_PARAMETERS,
    ]


class RsiBridgeNode(Node):
    """The PC side of KUKA RSI as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides)."""
        super().__init__('rsi_bridge', **kwargs)
        declare(self, _parameters())
        config_path = self.get_parameter('rsi_config').value
        welder_file = self.get_parameter('welder_io_file').value
        try:
            config = load_rsi_config(config_path)
            welder = load_welder_channels(welder_file) if welder_file else None
            if welder is not None:
                welder.check(config)      # here, not in the loop process: one clear line
        except WeldError as exc:
            self.get_logger().fatal(f'cannot start: {exc}')
            raise SystemExit(2) from None
        cycle_ms = self.get_parameter('cycle_ms').value
        self._mode = self.get_parameter('correction_mode').value
        if self._mode not in MODES:
            raise MoveRejected(f'parameter correction_mode {self._mode!r} is not one of {MODES}')
        if self._mode == 'absolute' and not all(
                e.holdon for e in config.receive if e.tag.startswith('RKorr.')):
            self.get_logger().warning('absolute mode without HOLDON=1 on RKorr: a late cycle '
                                      'would send the robot back to the RSI start pose')
        self._pose_pub = self.create_publisher(PoseStamped, '/rsi/tcp_pose', STATE_QOS)
        self._state_pub = self.create_publisher(RobotState, '/rsi/state', STATE_QOS)
        self._welder_pub = (self.create_publisher(WelderIO, '/rsi/welder_io', STATE_QOS)
                            if welder is not None else None)
        port = self.get_parameter('port').value
        self._stamp_from_ipoc = self.get_parameter('stamp_from_ipoc').value
        # The RSI loop runs in a process of its own (no GIL shared with this executor);
        # this handle stands in for both its controller and its UDP server.
        self.server = RsiLoopProcess(
            config, self._mode, cycle_ms / 1000.0, self._limits_from_parameters(),
            stop_key=self.get_parameter('stop_signal').value,
            rotation_speed_deg_s=self.get_parameter('rotation_speed_deg_s').value,
            bind_ip=self.get_parameter('bind_ip').value, port=None if port < 0 else port,
            robot_ip=self.get_parameter('robot_ip').value,
            watchdog_s=self.get_parameter('watchdog_ms').value / 1000.0,
            ros_timeout_s=self.get_parameter('ros_timeout_s').value,
            state_every=self.get_parameter('pose_publish_every_n').value,
            on_state=self._publish_pose, rt_priority=self.get_parameter('rt_priority').value,
            welder=welder, arc_start_timeout_s=self.get_parameter('arc_start_timeout_s').value,
            arc_loss_s=self.get_parameter('arc_loss_s').value)
        self.controller = self.server
        if not self.controller.has_stop_signal:
            self.get_logger().warning(f'RECEIVE of {config_path} has no '
                                      f'{self.get_parameter("stop_signal").value!r} field: '
                                      '/rsi/stop only holds the robot')
        group = ReentrantCallbackGroup()
        self.create_subscription(PoseCorrection, '/rsi/correction', self._on_correction,
                                 COMMAND_QOS, callback_group=group)
        self.create_service(Trigger, '/rsi/stop', self._on_stop, callback_group=group)
        self.create_service(Trigger, '/rsi/reset', self._on_reset, callback_group=group)
        self.create_service(Trigger, '/rsi/clear_correction', self._on_clear, callback_group=group)
        if welder is not None:
            self.create_service(SetWelderIO, '/rsi/set_welder_io', self._on_set_welder_io,
                                callback_group=group)
        self._action = ActionServer(self, MoveLinear, '/rsi/move_linear', self._execute,
                                    callback_group=group, goal_callback=self._on_goal,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT)
        # Wall-clock timers: the heartbeat must tick even when /clock does not.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._on_heartbeat, callback_group=group, clock=steady)
        self.create_timer(1.0 / self.get_parameter('state_rate_hz').value, self._publish_state,
                          callback_group=group, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f'RSI bridge on UDP port {self.server.port} (loop process {self.server.pid}; '
            f'{config_path}, {self._mode}, '
            f'{cycle_ms} ms cycle, SENTYPE {config.sentype!r}); robot: '
            f'{self.get_parameter("robot_ip").value or "the first sender"}')

    # --- parameters ---------------------------------------------------------------

    def _limits_from_parameters(self, override: dict | None = None) -> SafetyLimits:
        values = {name: self.get_parameter(name).value for name in _LIMIT_NAMES}
        values['workspace_min_mm'] = tuple(self.get_parameter('workspace_min_mm').value)
        values['workspace_max_mm'] = tuple(self.get_parameter('workspace_max_mm').value)
        values.update(override or {})
        return SafetyLimits(**values)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        override = {}
        for p in parameters:
            if p.name in _LIMIT_NAMES:
                override[p.name] = float(p.value)
            elif p.name in ('workspace_min_mm', 'workspace_max_mm'):
                value = tuple(float(v) for v in p.value)
                if len(value) != 3 or not all(math.isfinite(v) for v in value):
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} needs 3 finite values (x, y, z mm)')
                override[p.name] = value
            elif p.name == 'watchdog_ms':
                self.server.set_timeouts(watchdog_s=p.value / 1000.0)
            elif p.name == 'ros_timeout_s':
                self.server.set_timeouts(ros_timeout_s=float(p.value))
        if override:
            if self.controller.snapshot.moving:
                return SetParametersResult(successful=False,
                                           reason='limits cannot change while a move executes')
            try:
                self.server.set_limits(self._limits_from_parameters(override))
            except WeldError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # --- loop link callback (its reader thread) ----------------------------------------

    def _stamp(self, ipoc: int | None = None, wall_s: float | None = None):
        """Stamp of a message: IPOC / 1000 s (stamp_from_ipoc), else ``wall_s`` or the node clock."""
        if self._stamp_from_ipoc:
            return seconds_to_stamp((self.server.snapshot.ipoc if ipoc is None else ipoc) / 1000.0)
        if wall_s is not None:
            return seconds_to_stamp(wall_s)
        return self.get_clock().now().to_msg()

    def _publish_pose(self, server: RsiLoopProcess) -> None:
        # On the link's reader thread; it can run before __init__ has named the server.
        snapshot = server.snapshot
        stamp = self._stamp(snapshot.ipoc)
        if snapshot.measured_frame is not None and server.windowed:
            self._pose_pub.publish(frame_to_stamped(snapshot.measured_frame, stamp))
        welder_pub = getattr(self, '_welder_pub', None)
        if welder_pub is not None:
            welder_pub.publish(welder_io_to_msg(snapshot.welder_outputs, snapshot.welder_inputs,
                                                stamp))

    # --- ROS side ---------------------------------------------------------------------

    def _on_heartbeat(self) -> None:
        self.server.heartbeat()
        while self.server.events:
            message = self.server.events.popleft()
            if any(word in message for word in ('stopped', 'unresponsive', 'failed', 'ended')):
                self.get_logger().warning(message)
            else:
                self.get_logger().info(message)

    def _publish_state(self) -> None:
        snap = self.controller.snapshot
        server = self.server
        fault = snap.fault
        if not server.alive:
            fault = 'the RSI loop process ended: the robot gets no replies'
        elif not server.connected and server.robot_address is not None:
            fault = fault or 'no robot datagrams (watchdog)'
        self._state_pub.publish(state_to_msg(
            snap, self._stamp(), connected=server.connected, mode=self._mode,
            late_replies=max(0, snap.robot_delay), malformed=server.malformed,
            foreign=server.foreign, fault=fault))

    def _on_correction(self, msg: PoseCorrection) -> None:
        if msg.header.frame_id not in ('', 'base'):
            self.get_logger().error(f'correction in frame {msg.header.frame_id!r} ignored: '
                                    'corrections are in base')
            return
        translation_mm, rotvec_deg = correction_from_msg(msg)
        self.controller.submit(('correct', translation_mm, rotvec_deg))

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.controller.submit(('stop', 'requested on /rsi/stop'))
        self.get_logger().warning('RSI stop requested: motion halted, stop signal sent')
        response.success = True
        response.message = ('RSI stop signal sent' if self.controller.has_stop_signal
                            else 'motion halted (the RSI config has no stop field)')
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.controller.submit(('reset',))
        response.success = True
        response.message = 'stop and fault cleared'
        return response

    def _on_clear(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.controller.snapshot.moving:
            response.success = False
            response.message = 'cannot clear the correction during a move'
            return response
        self.controller.submit(('clear_correction',))
        response.success = True
        response.message = 'cumulative correction folded into the nominal pose'
        return response

    def _on_set_welder_io(self, request: SetWelderIO.Request,
                          response: SetWelderIO.Response) -> SetWelderIO.Response:
        try:
            outputs = welder_outputs_from_request(request)
        except LimitError as exc:
            response.success, response.message = False, f'refused: {exc}'
            return response
        on = outputs.arc_on or outputs.gas or outputs.wire_inch or outputs.touch_sense
        if on and (self.controller.snapshot.stopped or not self.server.connected):
            response.success = False
            response.message = ('refused: RSI is stopped or the robot not connected (outputs '
                                'would apply at the next start)')
            return response
        if on and self.controller.snapshot.moving:
            response.success = False
            response.message = ('refused: a move executes; its outputs are its own (all off is '
                                'accepted and stops a move that welds or touches)')
            return response
        self.controller.submit(('welder', outputs))
        response.success = True
        response.message = 'outputs sent with the next reply'
        return response

    def _on_goal(self, goal: MoveLinear.Goal) -> GoalResponse:
        # Accepted here so that a refusal can carry its reason in the result.
        return GoalResponse.ACCEPT

    async def _execute(self, goal_handle) -> MoveLinear.Result:
        # the move's feedback loop blocks: on a thread of its own, the single-threaded
        # executor meanwhile serves stops, corrections and other goals
        return await run_in_thread(self, self._run_move, goal_handle)

    def _run_move(self, goal_handle) -> MoveLinear.Result:
        goal: MoveLinear.Goal = goal_handle.request
        result = MoveLinear.Result()
        try:
            if goal.target.header.frame_id not in ('', 'base'):
                raise MoveRejected(f'target frame {goal.target.header.frame_id!r}: targets are in base')
            target = msg_to_pose(goal.target.pose)
            weave = weave_from_goal(goal.weave_width, goal.weave_frequency, goal.weave_pattern,
                                    msg_to_vector(goal.weave_axis))
            handle = self.controller.plan_move(target.rotation, target.position_mm,
                                               goal.speed * MM_PER_M, goal.acceleration * MM_PER_M,
                                               weave)
            if goal.arc_on and goal.stop_on_touch:
                raise MoveRejected('a move cannot both weld (arc_on) and touch (stop_on_touch)')
            if goal.arc_on:
                handle.arc = arc_from_goal(goal.wire_feed_speed, goal.current, goal.voltage)
            handle.stop_on_touch = bool(goal.stop_on_touch)
        except (MoveRejected, ConversionError, WeldError) as exc:
            self.get_logger().error(f'move refused: {exc}')
            result.success = False
            result.message = f'refused: {exc}'
            goal_handle.abort()
            return result
        self.controller.submit(('move', handle))
        cancel_sent = False
        while not handle.done.wait(0.05):
            if goal_handle.is_cancel_requested and not cancel_sent:
                self.controller.submit(('cancel', handle))
                cancel_sent = True
            feedback = MoveLinear.Feedback(progress=float(handle.progress),
                                           remaining_distance=handle.remaining_mm / MM_PER_M)
            if handle.current_frame is not None:
                feedback.current_pose = frame_to_stamped(handle.current_frame, self._stamp())
            goal_handle.publish_feedback(feedback)
        result.success = handle.success
        result.message = handle.message
        if handle.final_frame is not None:
            result.final_pose = frame_to_stamped(handle.final_frame, self._stamp())
        result.position_error = handle.position_error_mm / MM_PER_M
        result.touched = bool(handle.touched)
        if handle.started_ipoc is not None:
            result.started = self._stamp(handle.started_ipoc, handle.started_wall_s)
        if handle.finished_ipoc is not None:
            result.finished = self._stamp(handle.finished_ipoc, handle.finished_wall_s)
        result.orientation_error = math.radians(handle.orientation_error_deg)
        if handle.success:
            goal_handle.succeed()
        elif handle.message == 'cancelled' and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            self.get_logger().error(f'move failed: {handle.message}')
            goal_handle.abort()
        return result

    def destroy_node(self) -> None:
        """Send the RSI stop signal, close the socket, then destroy the node."""
        self.server.shutdown(send_stop=True)
        self._action.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run rsi_bridge."""
    run_node(RsiBridgeNode, args)


if __name__ == '__main__':
    main()
