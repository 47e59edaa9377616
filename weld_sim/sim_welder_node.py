"""sim_welder: the welding power source, its wire-touch input and bead deposition.

Subscribes ``/sim/tcp_pose_true`` (PoseStamped, base, m) while it uses the
poses: with the arc on, or with touch sensing switched on. Publishes
``/welder/state`` (WelderState: touching (live only with touch sensing on and
the arc off, as a power source's sensing voltage on the wire), arc, wire feed
m/s, current A, voltage V) at
``state_rate_hz`` of the node clock and at once when the touch input switches,
stamped with the last true pose processed (the sim time its touch input holds
at); ``/sim/deposits`` (the deposit grids, latched, when they change: at most
``deposit_rate_hz`` per wall-clock second while welding, and once at arc off),
which the profiler renders; and ``/sim/ground_truth`` (JSON, latched: scene
truth and fill, for tests and benchmarks). Serves ``/welder/set_arc``
(SetArc): arc on only with the wire at the work and sane parameters, else
success=false with the reason; and ``/welder/touch_sensing`` (std_srvs/SetBool),
the power source's touch-sensing input, which answers once a true pose was
judged with it on (its state is then published). Both act at a true pose as
new as the welder's clock: on sim time the poses queued behind it are taken
first, so an arc-on is judged where the torch is and an arc-off ends the bead
where the torch was at the request.

While the arc is on, each true-pose update deposits the metal melted since the
previous one (time from the pose stamps, i.e. sim time), so the bead follows
the real motion, weaving included. The arc breaks (and is reported) when the
wire tip moves more than ``arc_break_distance_mm`` from the work. In fast
mode it paces the simulation (:mod:`weld_sim.pacing`) while it takes the poses:
it takes every one and publishes on ``/sim/pace`` the last one processed plus
``pace_lead_s``, so that neither the deposit nor a touch is lost to a loaded
machine. Without the arc and touch sensing it takes no pose (in fast mode each
is a callback per wall second at the speed-up, ~0.6 ms of CPU here) and does
not pace.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import SetBool

from weld_core.async_wait import wait_until
from weld_core.conversions import stamp_to_seconds
from weld_core.node_runner import run_node
from weld_core.qos import LATCHED_QOS, LOCKSTEP_QOS, STATE_QOS
from weld_core.switched_subscription import SwitchedSubscription
from weld_core.units import MM_PER_M
from weld_interfaces.msg import WelderState
from weld_interfaces.srv import SetArc
from weld_sim.conversions import deposits_to_msg, ground_truth_to_msg
from weld_sim.errors import ArcRefusedError
from weld_sim.node_common import PacePublisher, pose_from_msg, start_sim_node
from weld_sim.params import Param
from weld_sim.welder_model import PAPER_DEPOSITION_COEFFICIENT, WelderModel, WelderSpec

_MAX_STEP_S = 1.0   # poses dropped under load: the metal of the gap is spread over its path;
                    # only a gap longer than this (a stall) is cut short
_CATCH_UP_S = 2.0   # longest wall-time wait for a pose as new as the clock (a new
                    # subscription's match, then the poses queued before the request)
_NO_POSE = f'no true TCP pose within {_CATCH_UP_S:g} s (is the controller running?)'


class SimWelderNode(Node):
    """The simulated welder and wire-touch input."""

    def __init__(self, **kwargs) -> None:
        """Create the node; kwargs go to rclpy's Node (context, parameter_overrides)."""
        super().__init__('sim_welder', **kwargs)
        values, self.scene, truth, _ = start_sim_node(self, [
            Param('state_rate_hz', 100.0, 'Rate of /welder/state in node-clock time, Hz',
                  1.0, 1000.0),
            # wall clock: each update costs ~10 ms (JSON, zlib) here and in every reader,
            # which a sim-time rate multiplies by the fast mode's speed-up
            Param('deposit_rate_hz', 2.0, 'Highest rate of /sim/deposits and /sim/ground_truth '
                  'updates while welding, per wall-clock second, Hz (arc off publishes the '
                  'final deposit at once)', 0.1, 100.0),
            Param('deposition_coefficient', PAPER_DEPOSITION_COEFFICIENT,
                  'Deposited / melted wire volume (the paper a_H)', 0.5, 1.5, read_only=True),
            Param('bead_width_mm', 6.0, 'Natural bead width without weaving, mm', 1.0, 30.0,
                  read_only=True),
            Param('pace_lead_s', 0.1, 'Sim time the controller may run ahead of the last '
                  'true pose processed, s (the horizon on /sim/pace; 0: no pacing)', 0.0, 10.0,
                  read_only=True),
            Param('arc_break_distance_mm', 15.0, 'The arc breaks when the wire tip is farther '
                  'than this from the work, mm', 1.0, 100.0),
        ])
        spec = WelderSpec(wire_diameter_mm=truth.wire_diameter_mm, stickout_mm=truth.stickout_mm,
                          deposition_coefficient=values['deposition_coefficient'],
                          bead_width_mm=values['bead_width_mm'])
        self._model = WelderModel(self.scene, spec, truth.wire_tip_offset_mm)
        self._break_mm = values['arc_break_distance_mm']
        self._arc = SetArc.Request()
        self._touch_sensing = False
        self._touching = False
        self._pose = None
        self._pose_stamp = None     # of the last true pose processed: the state's time
        self._last_t = None
        self._published_revision = -1
        self._state_pub = self.create_publisher(WelderState, '/welder/state', STATE_QOS)
        self._deposit_pub = self.create_publisher(String, '/sim/deposits', LATCHED_QOS)
        self._truth_pub = self.create_publisher(String, '/sim/ground_truth', LATCHED_QOS)
        # every true pose, in lockstep, while the arc or touch sensing is on: the deposit
        # follows the weave, the touch is seen
        self._pose_stream = SwitchedSubscription(self, PoseStamped, '/sim/tcp_pose_true',
                                                 self._on_pose, LOCKSTEP_QOS,
                                                 on_start=self._forget_pose)
        self._pace = PacePublisher(self, values['pace_lead_s'])
        # their own group: while a request waits (a coroutine holds its group), the pose
        # callbacks it waits for run in the default one
        requests = MutuallyExclusiveCallbackGroup()
        self.create_service(SetArc, '/welder/set_arc', self._on_set_arc,
                            callback_group=requests)
        self.create_service(SetBool, '/welder/touch_sensing', self._on_touch_sensing,
                            callback_group=requests)
        self._state_timer = self.create_timer(1.0 / values['state_rate_hz'], self._publish_state)
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._deposit_timer = self.create_timer(1.0 / values['deposit_rate_hz'],
                                                self._publish_deposits, clock=self._wall_clock)
        self.add_post_set_parameters_callback(self._on_params)
        self._publish_deposits(force=True)
        self.get_logger().info(f'scene {self.scene.name!r}: wire {spec.wire_diameter_mm} mm, '
                               f'stick-out {spec.stickout_mm} mm, a_H {spec.deposition_coefficient}')

    def _on_params(self, params) -> None:
        for p in params:
            if p.name == 'state_rate_hz':
                self.destroy_timer(self._state_timer)
                self._state_timer = self.create_timer(1.0 / p.value, self._publish_state)
            elif p.name == 'deposit_rate_hz':
                self.destroy_timer(self._deposit_timer)
                self._deposit_timer = self.create_timer(1.0 / p.value, self._publish_deposits,
                                                        clock=self._wall_clock)
            elif p.name == 'arc_break_distance_mm':
                self._break_mm = p.value

    def _forget_pose(self) -> None:
        """A new pose stream: no pose from before it is the torch's pose now.

        The state keeps the last pose's stamp until a new one is processed: a state
        stamped "now" before that would claim a touch input not yet judged.
        """
        self._pose = self._last_t = None

    def _switch_pose_stream(self) -> None:
        """Take the true poses while the arc or touch sensing needs them, else none."""
        on = bool(self._arc.arc_on) or self._touch_sensing
        self._pose_stream.switch(on)
        if not on:
            self._pace.release()      # sim time no longer waits for the welder
            if self._touching:
                self._touching = False
                self._publish_state()

    async def _catch_up(self) -> bool:
        """Take the true poses up to the node's clock now (at most ``_CATCH_UP_S`` of wall time).

        The target is the clock at the call: the controller runs on meanwhile (up
        to the pacing lead ahead of the poses taken), so a moving "now" may never
        be reached.

        Returns:
            Whether a pose that new (on wall time: any pose) was processed.
        """
        clock = self.get_clock()
        target_s = clock.now().nanoseconds * 1e-9 if clock.ros_time_is_active else -math.inf
        return await wait_until(self, lambda: self._processed_since(target_s), _CATCH_UP_S)

    def _processed_since(self, target_s: float) -> bool:
        """Whether a pose of this stream, stamped at or after ``target_s`` (sim s), was processed."""
        return self._pose is not None and stamp_to_seconds(self._pose_stamp) >= target_s

    def _on_pose(self, msg: PoseStamped) -> None:
        pose = pose_from_msg(self, msg)
        if pose is None:
            return
        t = stamp_to_seconds(msg.header.stamp)
        self._pose = pose
        self._pose_stamp = msg.header.stamp
        # the touch input is live only with touch sensing on and the arc off (its sensing
        # voltage is on the wire then), as on a real power source
        touching = self._touch_sensing and not self._arc.arc_on and self._model.touching(pose)
        if touching != self._touching:
            # at once, as the wire-touch input switches: the timer's state follows
            # sim time only in /clock steps (every 100 ms in the sim graph)
            self._touching = touching
            self._publish_state()
        broke = False
        if self._arc.arc_on:
            distance, _ = self._model.tip_distance_to_work_mm(pose)
            if distance > self._break_mm:
                self.get_logger().warning(f'arc broke: wire tip {distance:.1f} mm from the work')
                self._arc = SetArc.Request()
                broke = True
                self._publish_state()
                self._publish_deposits()
            elif self._last_t is not None and t > self._last_t:
                dt = min(t - self._last_t, _MAX_STEP_S)
                self._model.deposit_step(pose, self._arc.wire_feed_speed * MM_PER_M, dt)
        self._last_t = t
        self._pace.processed(t)
        if broke:
            self._switch_pose_stream()     # after the horizon: its release is the last word

    async def _on_set_arc(self, request: SetArc.Request, response: SetArc.Response):
        # At the torch's pose now: the welder may run up to its pacing lead behind the
        # controller (right after the approach move the last pose it processed was still
        # above the start: an arc-on refused at 9.1 mm of 8 with a 1 s lead), and an
        # arc-off must not drop the bead of the poses still queued.
        if request.arc_on or self._arc.arc_on:
            self._pose_stream.switch(True)
            await self._catch_up()
        if not request.arc_on:
            self._arc = SetArc.Request()
            self._switch_pose_stream()
            self._publish_state()
            self._publish_deposits()      # the pass's whole bead, before the next scan
            response.success, response.message = True, 'arc off'
            return response
        if self._pose is None:
            return self._refuse(response, f'arc refused: {_NO_POSE}')
        try:
            sequence = self._model.check_arc_on(self._pose, request.wire_feed_speed * MM_PER_M,
                                                request.current, request.voltage)
        except ArcRefusedError as exc:
            return self._refuse(response, f'arc refused: {exc}')
        self._model.reset_path()
        self._arc = request
        self._publish_state()
        response.success = True
        response.message = (f'arc on over joint {sequence}: {request.wire_feed_speed * 1000:.1f}'
                            f' mm/s, {request.current:.0f} A, {request.voltage:.1f} V')
        self.get_logger().info(response.message)
        return response

    async def _on_touch_sensing(self, request: SetBool.Request, response: SetBool.Response):
        self._touch_sensing = bool(request.data)
        if not self._touch_sensing:
            self._switch_pose_stream()
            response.success, response.message = True, 'touch sensing off'
            return response
        self._pose_stream.switch(True)
        # answered once a pose as new as the clock was judged with the sensing on, so
        # the state published before the answer is the input at the torch's pose now
        if not await self._catch_up():
            self._touch_sensing = False
            return self._refuse(response, f'touch sensing not switched on: {_NO_POSE}')
        self._publish_state()
        response.success = True
        response.message = 'touch sensing on: ' + ('touching' if self._touching
                                                   else 'not touching')
        return response

    def _refuse(self, response, message: str):
        """Answer a request with success=false and the reason (logged); poses only as needed."""
        self._switch_pose_stream()
        response.success, response.message = False, message
        self.get_logger().warning(message)
        return response

    def _publish_state(self) -> None:
        msg = WelderState(touching=bool(self._touching), arc_on=bool(self._arc.arc_on),
                          wire_feed_speed=float(self._arc.wire_feed_speed),
                          current=float(self._arc.current), voltage=float(self._arc.voltage))
        # stamped with the sim time the touch input holds at (the last pose processed),
        # not the clock: under load the poses queue behind /clock, and a state stamped
        # "now" from a pose seconds old tells touch sensing the wire still touches
        msg.header.stamp = (self._pose_stamp if self._pose_stamp is not None
                            else self.get_clock().now().to_msg())
        msg.header.frame_id = 'tcp'
        self._state_pub.publish(msg)

    def _publish_deposits(self, force: bool = False) -> None:
        revision = sum(g.revision for g in self._model.deposits.values())
        if not force and revision == self._published_revision:
            return
        self._published_revision = revision
        self._deposit_pub.publish(deposits_to_msg(self.scene.name, self._model.deposits))
        truth = self.scene.ground_truth()
        truth['fill'] = self._model.fill_summary()
        self._truth_pub.publish(ground_truth_to_msg(truth))


def main(args=None) -> None:
    """Run the sim_welder node."""
    run_node(SimWelderNode, args)


if __name__ == '__main__':
    main()
