"""sim_profiler: a scanCONTROL 2910-100 on the torch, publishing profiles as the driver does.

Subscribes ``/sim/tcp_pose_true`` (PoseStamped, base, m; the true TCP from
sim_robot; only while the profile transfer is on) and ``/sim/deposits`` (the
welder's deposit state); publishes ``/scancontrol_pointcloud`` (PointCloud2,
frame ``scancontrol``, the public driver's layout) every ``1 / rate_hz`` of
the true poses' time (sim time in fast mode), as a sensor triggered by its own
clock: each profile is rendered at the true pose interpolated to its instant,
through the TRUE hand-laser transform, and stamped with that instant. Profiles
follow the controller's cycles, so none is rendered while RSI is stopped.

In fast mode it paces the simulation (:mod:`weld_sim.pacing`): while its
transfer is on it publishes on ``/sim/pace`` the sim time it can follow up
to (the last pose rendered from, plus ``pace_lead_s``), so that sim time never
outruns the rendering on a loaded machine; a zero horizon when the transfer
stops. Where the profiles' consumer answers each profile on
``pace_answers_topic`` (laser_profiler's ``/laser/profile_features``), the
horizon also waits for its answers (in a clean-clone CI run at load 10,
without this, laser_profiler answered none of a re-scan's profiles for 140 s
of sim time and then only the last 100, its queue's depth).

Profile transfer can be switched as the scanCONTROL SDK's start/stop profile
transfer does: service ``/scancontrol/profile_transfer`` (std_srvs/SetBool),
and ``transfer_on_start`` (default true, like the driver). The fast-mode job
streams only during scans, which keeps its bag small and the cell fast.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool

from weld_core.conversions import profile_to_pointcloud2, seconds_to_stamp, stamp_to_seconds
from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.pose_buffer import PoseBuffer
from weld_core.qos import LATCHED_QOS, LOCKSTEP_QOS, SENSOR_QOS
from weld_core.switched_subscription import SwitchedSubscription
from weld_interfaces.msg import GrooveProfile
from weld_sim.conversions import msg_to_deposits
from weld_sim.node_common import PacePublisher, node_rng, pose_from_msg, start_sim_node
from weld_sim.params import Param
from weld_sim.profiler_model import ProfilerModel, ProfilerSpec


class SimProfilerNode(Node):
    """The simulated laser line profiler."""

    def __init__(self, **kwargs) -> None:
        """Create the node; kwargs go to rclpy's Node (context, parameter_overrides)."""
        super().__init__('sim_profiler', **kwargs)
        values, self.scene, truth, seed = start_sim_node(self, [
            Param('rate_hz', 100.0, 'Profile rate in the true poses\' (sim) time, Hz', 1.0,
                  2000.0),
            Param('pace_lead_s', 0.1, 'Sim time the controller may run ahead of the last '
                  'pose rendered from, s (the horizon on /sim/pace; 0: no pacing)', 0.0, 10.0,
                  read_only=True),
            Param('pace_answers_topic', '/laser/profile_features', 'Topic on which the '
                  'profiles\' consumer answers each one (GrooveProfile, header stamp = the '
                  'profile\'s): while answers come, sim time also waits for them (empty: no)',
                  read_only=True),
            Param('frame_id', 'scancontrol', 'Frame of the published profiles', read_only=True),
            Param('depth_noise_mm', 0.02, 'Depth noise standard deviation, mm', 0.0, 2.0,
                  read_only=True),
            Param('dropout_probability', 0.002, 'Chance of losing a valid point', 0.0, 0.5,
                  read_only=True),
            Param('outlier_probability', 0.001, 'Chance of a specular outlier per point',
                  0.0, 0.5, read_only=True),
            Param('transfer_on_start', True, 'Stream profiles from the start (else only after '
                  '/scancontrol/profile_transfer true)', read_only=True),
        ])
        spec = ProfilerSpec(depth_noise_mm=values['depth_noise_mm'],
                            dropout_probability=values['dropout_probability'],
                            outlier_probability=values['outlier_probability'])
        self._model = ProfilerModel(self.scene, spec)
        self._hand_laser = truth.hand_laser
        self._rng = node_rng(seed, 2910)
        self._frame = values['frame_id']
        self._period_s = 1.0 / values['rate_hz']
        # the true poses since the last profile: each profile is rendered at its instant
        self._poses = PoseBuffer(max_extrapolation_s=0.0, capacity=10000)
        self._next_profile_s = math.nan
        self._last_pose_s = -math.inf
        self._last_rendered_s = -math.inf
        self._answered_s: float | None = None   # the consumer's newest answer this transfer
        self._deposits = None
        self._pub = self.create_publisher(PointCloud2, '/scancontrol_pointcloud', SENSOR_QOS)
        self._pace = PacePublisher(self, values['pace_lead_s'])
        self._pose_stream = SwitchedSubscription(self, PoseStamped, '/sim/tcp_pose_true',
                                                 self._on_pose, LOCKSTEP_QOS,
                                                 on_start=self._poses.clear)
        self.create_subscription(String, '/sim/deposits', self._on_deposits, LATCHED_QOS)
        self._transfer = False
        self._switch_transfer(bool(values['transfer_on_start']))
        self.create_service(SetBool, '/scancontrol/profile_transfer', self._on_transfer)
        if values['pace_answers_topic']:
            # the profiles' consumer (laser_profiler) answers each profile it measured:
            # the cell must not outrun it either, or its queue overflows under load
            self.create_subscription(GrooveProfile, values['pace_answers_topic'],
                                     self._on_answer, SENSOR_QOS)
        self.add_post_set_parameters_callback(self._on_params)
        self.get_logger().info(f'scene {self.scene.name!r} ({len(self.scene.joints)} joints), '
                               f'{values["rate_hz"]:g} Hz, frame {self._frame!r}')

    def _switch_transfer(self, on: bool) -> None:
        """Start or stop the profile transfer, and with it the true-pose stream.

        The poses come at 25-50 Hz of sim time (500-1 000 callbacks a wall
        second at 20x fast mode) and are only needed for profiles; the first
        after the subscription starts the transfer's profiles.
        """
        self._transfer = on
        self._next_profile_s = math.nan
        self._last_rendered_s = -math.inf
        self._answered_s = None
        self._pose_stream.switch(on)
        if not on:
            self._pace.release()     # sim time no longer waits for the rendering

    def _on_params(self, params) -> None:
        for p in params:
            if p.name == 'rate_hz':
                self._period_s = 1.0 / p.value

    def _on_pose(self, msg: PoseStamped) -> None:
        pose = pose_from_msg(self, msg)
        if pose is None:
            return
        stamp_s = stamp_to_seconds(msg.header.stamp)
        self._poses.add(stamp_s, pose)
        self._last_pose_s = stamp_s
        if not self._transfer:
            self._poses.discard_before(stamp_s)
            return
        if not math.isfinite(self._next_profile_s) or \
                self._next_profile_s < self._poses.earliest_stamp_s:
            # the first pose since the transfer started: profiles from here on
            self._next_profile_s = math.ceil(stamp_s / self._period_s) * self._period_s
        while self._next_profile_s <= stamp_s:
            self._render(self._next_profile_s)
            self._next_profile_s += self._period_s
        self._poses.discard_before(self._next_profile_s)
        self._pace.processed(self._caught_up_s())

    def _on_answer(self, msg: GrooveProfile) -> None:
        if not self._transfer or not math.isfinite(self._last_rendered_s):
            return
        stamp_s = stamp_to_seconds(msg.header.stamp)
        self._answered_s = stamp_s if self._answered_s is None else max(self._answered_s,
                                                                        stamp_s)
        self._pace.processed(self._caught_up_s())

    def _caught_up_s(self) -> float:
        """Sim time up to which the rendering, and the consumer where it answers, have kept up.

        A consumer behind the last profile holds it to its newest answer plus two
        profile periods (one lost profile must not stall the cell).
        """
        if self._answered_s is None or self._answered_s >= self._last_rendered_s - 1e-6:
            return self._last_pose_s
        return min(self._last_pose_s, self._answered_s + 2.0 * self._period_s)

    def _render(self, stamp_s: float) -> None:
        sensor = self._poses.at(stamp_s) @ self._hand_laser
        profile = self._model.render(sensor, self._deposits, self._rng)
        self._pub.publish(profile_to_pointcloud2(profile.x_mm, profile.z_mm,
                                                 seconds_to_stamp(stamp_s), self._frame,
                                                 profile.intensity))
        self._last_rendered_s = stamp_s

    def _on_deposits(self, msg: String) -> None:
        try:
            self._deposits = msg_to_deposits(msg, self.scene.name)
        except WeldError as exc:
            self.get_logger().error(f'ignoring /sim/deposits: {exc}')

    def _on_transfer(self, request, response):
        self._switch_transfer(bool(request.data))
        response.success = True
        response.message = 'profile transfer ' + ('started' if self._transfer else 'stopped')
        return response


def main(args=None) -> None:
    """Run the sim_profiler node."""
    run_node(SimProfilerNode, args)


if __name__ == '__main__':
    main()
