"""Node ``touch_sensing``: the paper's Algorithm 1 as the action ``/touch_sensing/touch_sense``.

The goal's start pose is the initial torch pose above the marker origin. The
joint frame's orientation is recovered from it and the torch angles relative
to {W} (parameters ``torch_a_deg``/``torch_b_deg``/``torch_c_deg``, the same as
:class:`weld_localization.torch_pose.TorchPoseParameters`), so every step moves
along X and Z of {W} with the torch orientation unchanged.

The robot moves only through the RSI bridge's action ``/rsi/move_linear``.
``search_mode: guarded`` (the default): each probe is one guarded move
(``stop_on_touch``) that the bridge's RSI loop stops in the cycle the wire
touches, with the welder's touch-sensing voltage switched on for it over the
robot's I/O; the touch is the TCP of that cycle. ``search_mode: steps`` (the
paper's Algorithm 1 as written): the probe steps down by ``step_down_mm`` and
the touch input is ``/welder/state`` (``touching``), read after each move from
a state message that arrived after the move ended, with the welder's touch
sensing switched on for the search and off after it through
``touch_sensing_service`` (std_srvs/SetBool). The search waits on the bridge
and the welder in blocking code, on a thread of its own
(``weld_core.async_wait.run_in_thread``), so the node's single-threaded
executor takes the answers meanwhile.
"""

from __future__ import annotations

import threading
import time
from dataclasses import fields

import numpy as np
from geometry_msgs.msg import Point
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import SetBool
from weld_interfaces.action import MoveLinear, TouchSense
from weld_interfaces.msg import WelderState

from weld_core.conversions import ConversionError, msg_to_pose, pose_to_stamped
from weld_core.errors import ConfigError, WeldError
from weld_core.frames import Pose, kuka_abc_to_matrix, matrix_to_kuka_abc
from weld_core.action_client import ThreadSafeActionClient
from weld_core.async_wait import run_in_thread
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import STATE_QOS
from weld_core.units import MM_PER_M
from weld_localization.errors import TouchSensingError
from weld_localization.touch_sensing import MoveKind, TouchSearch, TouchSensingParameters

_DESCRIPTIONS = {
    'step_down_mm': 'Descent per probe step along -Z of the joint frame, mm',
    'lateral_step_mm': 'Lateral move along -X of the joint frame after each touch, mm',
    'retract_mm': 'Lift after a touch before the lateral move, mm',
    'threshold_mm': 'Touch height difference meaning "in the groove", mm',
    'threshold_tilted_mm': 'The same for a plate with |B| above tilt_limit_deg, mm',
    'tilt_limit_deg': '|B| of the plate above which the tilted threshold applies, deg',
    'max_descent_mm': 'Maximum descent of one probe, mm',
    'max_lateral_mm': 'Maximum total lateral travel, mm',
    'max_touches': 'Maximum number of touches',
    'final_retract_mm': 'Lift after the groove is found, mm',
}


class TouchSensingNode(Node):
    """Finds the groove with the welding wire."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, overrides)."""
        super().__init__('touch_sensing', **kwargs)
        # the search parameters: counts 2..1000, lengths and angles 0..500
        search = [Param(f.name, f.default, _DESCRIPTIONS[f.name], 2, 1000)
                  if isinstance(f.default, int) else
                  Param(f.name, float(f.default), _DESCRIPTIONS[f.name], 0.0, 500.0)
                  for f in fields(TouchSensingParameters)]
        torch = [Param(f'torch_{axis}_deg', default,
                       f'KUKA {axis.upper()} of the torch relative to the joint frame, deg',
                       -180.0, 180.0)
                 for axis, default in (('a', 90.0), ('b', 80.0), ('c', 0.0))]
        declare(self, search + torch + [
            Param('search_mode', 'guarded', "'guarded': each probe stops in the RSI cycle the "
                  "wire touches; 'steps': step down and read the touch input after each step",
                  choices=('guarded', 'steps')),
            Param('speed_mm_s', 10.0, 'Cruise speed of the probing moves, mm/s', 0.1, 250.0),
            Param('acceleration_mm_s2', 200.0, 'Acceleration of the probing moves, mm/s^2',
                  1.0, 5000.0),
            Param('move_timeout_s', 60.0, 'Longest wait for one move of the bridge, s',
                  0.1, 600.0),
            Param('touch_timeout_s', 2.0, 'Longest wait for a welder state after a move, s',
                  0.01, 60.0),
            Param('touch_settle_s', 0.05, 'After a move, use only welder states stamped this '
                  'much later, s (the welder must have seen the final pose)', 0.0, 5.0),
            Param('touch_sensing_service', '/welder/touch_sensing', 'The welder\'s touch-sensing '
                  'switch (std_srvs/SetBool), on for the search and off after it',
                  read_only=True),
        ])
        self.add_on_set_parameters_callback(self._check_parameters)
        self._search_parameters()  # fail at start on an inconsistent set

        self._group = ReentrantCallbackGroup()
        self._state_lock = threading.Condition()
        self._touching: bool | None = None
        self._state_count = 0
        self._state_stamp_ns = 0
        self.create_subscription(WelderState, '/welder/state', self._on_welder, STATE_QOS,
                                 callback_group=self._group)
        self._move = ThreadSafeActionClient(self, MoveLinear, '/rsi/move_linear',
                                            callback_group=self._group)
        self._sensing = self.create_client(SetBool,
                                           self.get_parameter('touch_sensing_service').value,
                                           callback_group=self._group)
        self._busy = threading.Lock()
        self._server = ActionServer(self, TouchSense, '/touch_sensing/touch_sense',
                                    execute_callback=self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                              callback_group=self._group)

    # --- parameters ---------------------------------------------------------------

    def _search_parameters(self, overrides: dict | None = None) -> TouchSensingParameters:
        values = {f.name: self.get_parameter(f.name).value for f in fields(TouchSensingParameters)}
        values.update(overrides or {})
        return TouchSensingParameters.from_dict(values)

    def _check_parameters(self, parameters) -> SetParametersResult:
        names = {f.name for f in fields(TouchSensingParameters)}
        overrides = {p.name: p.value for p in parameters if p.name in names}
        if overrides:
            try:
                self._search_parameters(overrides)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # --- inputs -------------------------------------------------------------------

    def _on_welder(self, msg: WelderState) -> None:
        with self._state_lock:
            self._touching = bool(msg.touching)
            self._state_count += 1
            self._state_stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self._state_lock.notify_all()

    def _touch_after(self, count: int, not_before_ns: int = 0) -> bool:
        """The touch input from a state message newer than ``count``.

        Args:
            count: Messages already seen.
            not_before_ns: Also require a stamp at or after this node-clock time
                (ignored for unstamped states).
        """
        deadline = time.monotonic() + self.get_parameter('touch_timeout_s').value
        with self._state_lock:
            while self._state_count <= count or (
                    0 < self._state_stamp_ns < not_before_ns):
                remaining = deadline - time.monotonic()
                if remaining <= 0 and self._state_count <= count:
                    raise TouchSensingError('no /welder/state received: is the welder up?')
                if remaining <= 0:
                    raise TouchSensingError(
                        f'no /welder/state stamped after the move ended (newest '
                        f'{self._state_stamp_ns / 1e9:.3f} s, needed {not_before_ns / 1e9:.3f} s)')
                self._state_lock.wait(min(remaining, 0.05))
            return bool(self._touching)

    # --- action -------------------------------------------------------------------

    def _on_goal(self, _goal) -> GoalResponse:
        if self._busy.locked():
            self.get_logger().warn('touch sensing already running: goal rejected')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _wait(self, future, timeout_s: float, what: str):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            raise TouchSensingError(f'{what} timed out after {timeout_s:g} s')
        return future.result()

    def _switch_sensing(self, on: bool) -> None:
        """Switch the welder's touch sensing on or off (blocking, on the search's thread)."""
        name = self._sensing.srv_name
        if not self._sensing.wait_for_service(timeout_sec=5.0):
            raise TouchSensingError(f'the welder\'s touch-sensing switch {name} is not available')
        response = self._wait(self._sensing.call_async(SetBool.Request(data=on)), 10.0,
                              f'switching touch sensing {"on" if on else "off"} ({name})')
        if not response.success:
            raise TouchSensingError(f'{name}: {response.message}')

    def _move_to(self, target: Pose, guarded: bool = False) -> tuple[Pose, int, bool]:
        """One linear move through the bridge (``guarded``: it stops where the wire touches).

        Returns:
            The final TCP pose (base, mm), the bridge's stamp of it (ns; 0 if
            unstamped), and whether a guarded move stopped on the touch.
        """
        if not self._move.wait_for_server(timeout_sec=5.0):
            raise TouchSensingError('the RSI bridge action /rsi/move_linear is not available')
        goal = MoveLinear.Goal(target=pose_to_stamped(target, 'base',
                                                      self.get_clock().now().to_msg()),
                               speed=self.get_parameter('speed_mm_s').value / MM_PER_M,
                               acceleration=self.get_parameter('acceleration_mm_s2').value
                               / MM_PER_M, stop_on_touch=guarded)
        timeout = self.get_parameter('move_timeout_s').value
        handle = self._wait(self._move.send_goal_async(goal), 5.0, 'sending the move goal')
        if not handle.accepted:
            raise TouchSensingError('the RSI bridge rejected the move')
        self._goal_handle = handle
        result = self._wait(handle.get_result_async(), timeout, 'the move').result
        self._goal_handle = None
        if not result.success:
            raise TouchSensingError(f'move failed: {result.message}')
        stamp = result.final_pose.header.stamp
        end_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        try:
            return msg_to_pose(result.final_pose.pose), end_ns, bool(result.touched)
        except ConversionError:
            return target, end_ns, bool(result.touched)

    async def _execute(self, goal_handle) -> TouchSense.Result:
        return await run_in_thread(self, self._run_goal, goal_handle)

    def _run_goal(self, goal_handle) -> TouchSense.Result:
        result = TouchSense.Result()
        with self._busy:
            try:
                self._run(goal_handle, result)
            except WeldError as exc:
                result.success = False
                result.message = str(exc)
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                result.message = result.message or 'canceled'
                result.success = False
            elif result.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
        # one call site per severity: rclpy refuses a call site whose severity changes
        if result.success:
            self.get_logger().info(f'touch sensing: {result.message}')
        else:
            self.get_logger().error(f'touch sensing failed: {result.message}')
        return result

    def _run(self, goal_handle, result: TouchSense.Result) -> None:
        if self.get_parameter('search_mode').value == 'guarded':
            # each probe senses for itself; one that touches where it began fails the search
            self._search(goal_handle, result, False, guarded=True)
            return
        with self._state_lock:
            count = self._state_count
        switched_ns = self.get_clock().now().nanoseconds
        self._switch_sensing(True)
        try:
            # the input at the start pose: a state judged with the sensing on
            self._search(goal_handle, result, self._touch_after(max(count - 1, 0), switched_ns))
        finally:
            try:
                self._switch_sensing(False)
            except TouchSensingError as exc:
                # the search's own outcome stands; the welder keeps sensing, harmlessly
                self.get_logger().warning(f'touch sensing left on: {exc}')

    def _search(self, goal_handle, result: TouchSense.Result, touching_at_start: bool,
                guarded: bool = False) -> None:
        start = msg_to_pose(goal_handle.request.start_pose)
        torch = kuka_abc_to_matrix(self.get_parameter('torch_a_deg').value,
                                   self.get_parameter('torch_b_deg').value,
                                   self.get_parameter('torch_c_deg').value)
        joint_rotation = start.rotation @ torch.T      # bRw = bRg . (wRg)^T
        plate_b_deg = matrix_to_kuka_abc(joint_rotation)[1]
        search = TouchSearch(self._search_parameters(), plate_b_deg, guarded=guarded)
        search.start(touching_at_start)
        feedback = TouchSense.Feedback()
        while (move := search.next_move()) is not None:
            if goal_handle.is_cancel_requested:
                raise TouchSensingError('canceled')
            target = Pose(start.position_mm + joint_rotation @ np.array([move.x_mm, 0.0,
                                                                         move.z_mm]),
                          start.quaternion_xyzw)
            probe = move.kind is MoveKind.PROBE
            reached, end_ns, touched = self._move_to(target, guarded=guarded and probe)
            if guarded:
                # between probes the touch-sensing voltage is off: nothing to read
                touching = touched
            else:
                settle_ns = int(self.get_parameter('touch_settle_s').value * 1e9)
                with self._state_lock:
                    count = self._state_count
                # from the move's end as the bridge stamped it: on sim time the node clock
                # lags the controller by up to one /clock step (100 ms in the sim graph)
                not_before_ns = max(end_ns, self.get_clock().now().nanoseconds) + settle_ns
                touching = self._touch_after(count, not_before_ns)
            offset = joint_rotation.T @ (reached.position_mm - start.position_mm)
            search.report(touching, float(offset[0]), float(offset[2]))
            feedback.touches = len(search.touches_mm)
            feedback.last_z = float(reached.position_mm[2] / MM_PER_M)
            goal_handle.publish_feedback(feedback)
        result.touches = len(search.touches_mm)
        result.touched_z = [float((start.position_mm + joint_rotation @ np.array([x, 0.0, z]))[2]
                                  / MM_PER_M) for x, z in search.touches_mm]
        result.message = search.message
        result.success = search.status == 'found'
        if result.success:
            x, z = search.groove_point_mm
            point = (start.position_mm + joint_rotation @ np.array([x, 0.0, z])) / MM_PER_M
            result.groove_point = Point(x=float(point[0]), y=float(point[1]), z=float(point[2]))


def main(args: list[str] | None = None) -> None:
    """Run the touch_sensing node."""
    run_node(TouchSensingNode, args)


if __name__ == '__main__':
    main()
