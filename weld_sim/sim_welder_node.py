"""sim_welder: the welding power source, its wire-touch input and bead deposition.

Subscribes ``/sim/tcp_pose_true`` (PoseStamped, base, m). Publishes
``/welder/state`` (WelderState: touching (live with the arc off only, as a
power source's touch sensing), arc, wire feed m/s, current A, voltage V) at
``state_rate_hz`` of the node clock and at once when the touch input switches,
stamped with the last true pose processed (the sim time its touch input holds
at); ``/sim/deposits`` (the deposit grids, latched, when they change: at most
``deposit_rate_hz`` per wall-clock second while welding, and once at arc off),
which the profiler renders; and ``/sim/ground_truth`` (JSON, latched: scene
truth and fill, for tests and benchmarks). Serves ``/welder/set_arc``
(SetArc): arc on only with the wire at the work and sane parameters, else
success=false with the reason; on sim time the wire is judged at a true pose
as new as the welder's clock (the poses queued behind it are taken first).

While the arc is on, each true-pose update deposits the metal melted since the
previous one (time from the pose stamps, i.e. sim time), so the bead follows
the real motion, weaving included. The arc breaks (and is reported) when the
wire tip moves more than ``arc_break_distance_mm`` from the work. In fast
mode it paces the simulation (:mod:`weld_sim.pacing`): it takes every true
pose and publishes on ``/sim/pace`` the last one processed plus
``pace_lead_s``, so that neither the deposit nor a touch is lost to a loaded
machine.
"""

from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from weld_core.async_wait import wait_until
from weld_core.conversions import stamp_to_seconds
from weld_core.node_runner import run_node
from weld_core.qos import LATCHED_QOS, LOCKSTEP_QOS, STATE_QOS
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
_ARC_ON_CATCH_UP_S = 1.0   # longest wall-time wait for the poses queued before an arc-on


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
        self._touching = False
        self._pose = None
        self._pose_stamp = None     # of the last true pose processed: the state's time
        self._last_t = None
        self._published_revision = -1
        self._state_pub = self.create_publisher(WelderState, '/welder/state', STATE_QOS)
        self._deposit_pub = self.create_publisher(String, '/sim/deposits', LATCHED_QOS)
        self._truth_pub = self.create_publisher(String, '/sim/ground_truth', LATCHED_QOS)
        self.create_subscription(PoseStamped, '/sim/tcp_pose_true', self._on_pose,
                                 LOCKSTEP_QOS)
        # every true pose, in lockstep: the deposit follows the weave, the touch is seen
        self._pace = PacePublisher(self, values['pace_lead_s'])
        # its own group: while an arc-on waits (a coroutine holds its group), the pose
        # callbacks it waits for run in the default one
        self.create_service(SetArc, '/welder/set_arc', self._on_set_arc,
                            callback_group=MutuallyExclusiveCallbackGroup())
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

    def _on_pose(self, msg: PoseStamped) -> None:
        pose = pose_from_msg(self, msg)
        if pose is None:
            return
        t = stamp_to_seconds(msg.header.stamp)
        self._pose = pose
        self._pose_stamp = msg.header.stamp
        # the touch input is live with the arc off only (its sensing voltage is on the
        # wire then), as on a real power source; it saves the check on every welding pose
        touching = not self._arc.arc_on and self._model.touching(pose)
        if touching != self._touching:
            # at once, as the wire-touch input switches: the timer's state follows
            # sim time only in /clock steps (every 100 ms in the sim graph)
            self._touching = touching
            self._publish_state()
        if self._arc.arc_on:
            distance, _ = self._model.tip_distance_to_work_mm(pose)
            if distance > self._break_mm:
                self.get_logger().warning(f'arc broke: wire tip {distance:.1f} mm from the work')
                self._arc = SetArc.Request()
                self._publish_state()
                self._publish_deposits()
            elif self._last_t is not None and t > self._last_t:
                dt = min(t - self._last_t, _MAX_STEP_S)
                self._model.deposit_step(pose, self._arc.wire_feed_speed * MM_PER_M, dt)
        self._last_t = t
        self._pace.processed(t)

    def _caught_up_with_clock(self) -> bool:
        """Whether the last true pose processed is as new as the node's sim-time clock."""
        return self._pose_stamp is not None and (
            stamp_to_seconds(self._pose_stamp) >= self.get_clock().now().nanoseconds * 1e-9)

    async def _on_set_arc(self, request: SetArc.Request, response: SetArc.Response):
        if request.arc_on and self.get_clock().ros_time_is_active:
            # judged at the torch's pose now: the welder may run up to its pacing lead
            # behind the controller, and right after the approach move the last pose
            # it processed was still above the start (an arc-on refused at 9.1 mm of
            # 8 with a 1 s lead); the poses queued up to its clock are taken first
            await wait_until(self, self._caught_up_with_clock, _ARC_ON_CATCH_UP_S)
        if not request.arc_on:
            self._arc = SetArc.Request()
            self._publish_state()
            self._publish_deposits()      # the pass's whole bead, before the next scan
            response.success, response.message = True, 'arc off'
            return response
        if self._pose is None:
            response.success, response.message = False, 'no TCP pose received yet'
            return response
        try:
            sequence = self._model.check_arc_on(self._pose, request.wire_feed_speed * MM_PER_M,
                                                request.current, request.voltage)
        except ArcRefusedError as exc:
            response.success, response.message = False, f'arc refused: {exc}'
            self.get_logger().warning(response.message)
            return response
        self._model.reset_path()
        self._arc = request
        self._publish_state()
        response.success = True
        response.message = (f'arc on over joint {sequence}: {request.wire_feed_speed * 1000:.1f}'
                            f' mm/s, {request.current:.0f} A, {request.voltage:.1f} V')
        self.get_logger().info(response.message)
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
