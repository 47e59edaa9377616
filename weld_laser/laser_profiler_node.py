"""Node ``laser_profiler``: per-profile groove features and the seam scan action.

Subscribes:
    ``/scancontrol_pointcloud`` (sensor_msgs/PointCloud2, SENSOR_QOS): profiles.
    ``/rsi/tcp_pose`` (geometry_msgs/PoseStamped, base, STATE_QOS): TCP poses; with
        ``transfer_service`` set, only during scans (the profiles come only then).
Publishes:
    ``/laser/profile_features`` (weld_interfaces/GrooveProfile, SENSOR_QOS): every profile.
    ``/laser/seam_path`` (nav_msgs/Path, base, LATCHED_QOS): the last scan's seam.
Action server:
    ``/laser/scan_seam`` (weld_interfaces/action/ScanSeam): drives the TCP along
    +Y of the goal's seam frame (and back) through ``/rsi/move_linear``, tags
    each profile with the TCP pose at its stamp, and returns the aggregated
    groove features, start/end points, length and seam path.

The TCP pose during a scan is ``seam_frame @ Y(s) @ tcp_in_seam`` with
``tcp_in_seam`` a parameter (KUKA X, Y, Z mm, A, B, C deg; default the paper's
A 90, B 80, C 0 at 30 mm above the seam line). The hand-laser transform
(tcp -> scancontrol) comes from ``hand_laser_file`` (config/cell/hand_laser.yaml
format) or, when that is empty, from ``hand_laser_xyz_mm`` and
``hand_laser_quat_xyzw``.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path as FilePath

import numpy as np
import rclpy.logging
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import PointCloud2
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from std_srvs.srv import SetBool

from weld_core.conversions import (ConversionError, msg_to_pose, pointcloud2_to_profile,
                                   pose_to_stamped, stamp_to_seconds)
from weld_core.errors import WeldError
from weld_core.frames import Pose
from weld_core.groove import VGroove
from weld_core.action_client import ThreadSafeActionClient
from weld_core.async_wait import await_future, wait_until
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import LATCHED_QOS, SENSOR_QOS, STATE_QOS
from weld_core.switched_subscription import SwitchedSubscription
from weld_core.yaml_io import read_yaml_mapping
from weld_interfaces.action import MoveLinear, ScanSeam
from weld_interfaces.msg import GrooveProfile
from weld_laser.conversions import profile_to_msg, scan_to_features_msg, seam_path_to_msg
from weld_laser.profile_features import ExtractionParams, extract_profile_features, warm_up
from weld_laser.seam_scan import (PoseBuffer, PoseInterpolationError, SeamScanError,
                                  TaggedProfile, cross_section_profile, evaluate_scan,
                                  measured_groove, profiles_in_legs, tag_profile,
                                  thin_profiles)

MM = 1e-3
#: The TCP relative to the seam line during a scan (KUKA X, Y, Z mm, A, B, C deg):
#: the ``tcp_in_seam`` default, the paper's torch 30 mm above the seam.
DEFAULT_TCP_IN_SEAM = (0.0, 0.0, 30.0, 90.0, 80.0, 0.0)


class LaserProfilerNode(Node):
    """Groove features per profile and the seam scan action."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``context``)."""
        super().__init__('laser_profiler', **kwargs)
        # the compiled extraction: loaded (or compiled once per machine) now, not
        # on the first profile of a scan
        warm_up()
        self._declare_parameters()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._hand_laser = self._load_hand_laser()
        self._group = ReentrantCallbackGroup()
        self._lock = threading.Lock()
        # two minutes of TCP poses at the RSI rate: a profile is tagged within seconds
        self._poses = PoseBuffer(max_extrapolation_s=0.05, capacity=30000)
        # profiles waiting for a TCP pose: (stamp_s, (x, z), stamp msg)
        self._pending: list[tuple] = []
        # during a scan: its profiles, and (first stamp s, direction) of each leg so far;
        # a profile belongs to the leg its stamp falls in, however late it arrives
        self._recording: list[TaggedProfile] | None = None
        self._legs: list[tuple[float, int]] = []
        self._unposed = 0           # profiles of this scan without a TCP pose at their stamp
        self._reference: Pose | None = None
        # the empty groove last measured per joint sequence: the reference of a
        # later single-pass re-scan, whose fill hides the backing (root offset from
        # its thickness, or from its area where the walls are too short to fit)
        self._grooves: dict[int, VGroove] = {}
        self._scan_groove: VGroove | None = None
        self.last_scan: list[TaggedProfile] = []
        self._last_profile_stamp_s = -math.inf
        self._profile_count = 0
        self._params = self._extraction_params()
        self._feature_pub = self.create_publisher(GrooveProfile, '/laser/profile_features',
                                                  SENSOR_QOS)
        self._path_pub = self.create_publisher(Path, '/laser/seam_path', LATCHED_QOS)
        self.create_subscription(PointCloud2, '/scancontrol_pointcloud', self._on_cloud,
                                 SENSOR_QOS, callback_group=self._group,
                                 qos_overriding_options=QoSOverridingOptions
                                 .with_default_policies())
        # where this node switches the profile transfer, profiles come only during its
        # scans, and so are the poses taken (25-50 Hz of sim time: 500-1 000 callbacks
        # a wall second at 20x)
        self._pose_stream = SwitchedSubscription(self, PoseStamped, '/rsi/tcp_pose',
                                                 self._on_tcp_pose, STATE_QOS,
                                                 callback_group=self._group,
                                                 on_start=self._clear_poses)
        self._move = ThreadSafeActionClient(self, MoveLinear, '/rsi/move_linear',
                                            callback_group=self._group)
        transfer = self.get_parameter('transfer_service').value
        self._transfer = (self.create_client(SetBool, transfer, callback_group=self._group)
                          if transfer else None)
        if self._transfer is None:
            self._pose_stream.switch(True)     # the profiler streams all the time
        self._server = ActionServer(self, ScanSeam, '/laser/scan_seam', self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                              callback_group=self._group)

    # --- parameters --------------------------------------------------------------
    def _declare_parameters(self) -> None:
        default_file = _config_dir() / 'cell' / 'hand_laser.yaml'
        declare(self, [
            Param('hand_laser_file', str(default_file) if default_file.is_file() else '',
                  'YAML with the tcp -> scancontrol transform (translation_mm, rotation_xyzw '
                  'or kuka_abc_deg), default config/cell/hand_laser.yaml; empty: use '
                  'hand_laser_xyz_mm and hand_laser_quat_xyzw.', read_only=True),
            Param('hand_laser_xyz_mm', [-250.0, 0.0, 30.0],
                  'scancontrol origin in the tcp frame, mm (when no file).', read_only=True),
            Param('hand_laser_quat_xyzw', [-0.5, 0.5, -0.5, 0.5],
                  'scancontrol orientation in the tcp frame, quaternion x y z w.',
                  read_only=True),
            Param('tcp_in_seam', list(DEFAULT_TCP_IN_SEAM),
                  'TCP pose relative to the seam line during a scan: KUKA X Y Z (mm) '
                  'A B C (deg).'),
            Param('approach_speed_mm_s', 20.0, 'Speed of the move to the scan start, mm/s.',
                  1.0, 250.0),
            Param('acceleration_mm_s2', 100.0, 'Acceleration of the scan moves, mm/s^2.',
                  1.0, 2000.0),
            Param('max_scan_speed_mm_s', 50.0, 'Fastest accepted scan speed, mm/s (the sensor '
                  'must sample the seam).', 0.5, 250.0),
            Param('both_directions', True, 'Scan forward and back and reject outliers per '
                  'direction (paper).'),
            Param('step_mm', 5.0, 'Bevel-height step that marks the start and end of the '
                  'specimen, mm.', 0.5, 20.0),
            Param('min_thickness_mm', 8.0, 'Thinnest plate of the ROI, mm.', 1.0, 50.0),
            Param('max_thickness_mm', 20.0, 'Thickest plate of the ROI, mm.', 2.0, 60.0),
            Param('noise_mm', 0.02, 'Expected profile noise (1 sigma), mm.', 0.001, 1.0),
            Param('median_taps', 5, 'Median filter taps for segmentation (odd).', 1, 15, step=2),
            Param('move_timeout_s', 600.0, 'Longest wait for one move_linear goal, s.',
                  1.0, 3600.0),
            Param('transfer_service', '', "std_srvs/SetBool service switching the profiler's "
                  'profile transfer, on for each scan and off after it (empty: the profiler '
                  'streams).', read_only=True),
        ])

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        if 'tcp_in_seam' in values:
            v = values['tcp_in_seam']
            if len(v) != 6 or not all(math.isfinite(float(x)) for x in v):
                return SetParametersResult(successful=False,
                                           reason='tcp_in_seam needs 6 finite numbers')
        lo = values.get('min_thickness_mm', self.get_parameter('min_thickness_mm').value)
        hi = values.get('max_thickness_mm', self.get_parameter('max_thickness_mm').value)
        if lo >= hi:
            return SetParametersResult(successful=False,
                                       reason='min_thickness_mm must be below max_thickness_mm')
        if 'median_taps' in values and values['median_taps'] % 2 == 0:
            return SetParametersResult(successful=False, reason='median_taps must be odd')
        # the extraction settings are rebuilt on the next profile
        self._params = None
        return SetParametersResult(successful=True)

    def _extraction_params(self) -> ExtractionParams:
        g = self.get_parameter
        return ExtractionParams(min_thickness_mm=g('min_thickness_mm').value,
                                max_thickness_mm=g('max_thickness_mm').value,
                                noise_mm=g('noise_mm').value,
                                median_taps=g('median_taps').value)

    def _load_hand_laser(self) -> Pose:
        path = self.get_parameter('hand_laser_file').value
        if path:
            data = read_yaml_mapping(path, WeldError, f'hand_laser_file {path!r}')
            try:
                t = [float(v) for v in data['translation_mm']]
                if 'rotation_xyzw' in data:
                    return Pose(np.array(t), np.array([float(v) for v in data['rotation_xyzw']]))
                return Pose.from_kuka(*t, *[float(v) for v in data['kuka_abc_deg']])
            except (KeyError, TypeError, ValueError, WeldError) as exc:
                raise WeldError(f'hand_laser_file {path!r}: {exc}') from exc
        return Pose(np.array(self.get_parameter('hand_laser_xyz_mm').value, dtype=float),
                    np.array(self.get_parameter('hand_laser_quat_xyzw').value, dtype=float))

    # --- topics ------------------------------------------------------------------
    def _on_tcp_pose(self, msg: PoseStamped) -> None:
        try:
            pose = msg_to_pose(msg.pose)
        except ConversionError as exc:
            self.get_logger().warning(f'ignoring TCP pose: {exc}', throttle_duration_sec=5.0)
            return
        with self._lock:
            self._poses.add(stamp_to_seconds(msg.header.stamp), pose)
        self._process_ready()

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            x, z = pointcloud2_to_profile(msg)
        except ConversionError as exc:
            self.get_logger().warning(f'ignoring profile: {exc}', throttle_duration_sec=5.0)
            return
        stamp = stamp_to_seconds(msg.header.stamp)
        with self._lock:
            # extraction waits for the TCP pose: during a scan the profile is first
            # projected onto the seam's cross-section
            self._pending.append((stamp, (x, z), msg.header.stamp))
        self._process_ready()

    def _process_ready(self) -> None:
        """Extract and tag the profiles whose stamp the TCP poses now cover.

        Only the hand-over happens under the lock, so that profiles keep
        arriving while others are measured.
        """
        # with the pose stream off (after a scan) nothing waits: no later pose comes,
        # and in fast mode sim time waits for every profile's answer
        waiting = self._pose_stream.active
        with self._lock:
            if waiting and not len(self._poses):
                return
            latest = self._poses.latest_stamp_s if len(self._poses) else math.inf
            ready, keep = [], []
            for item in self._pending:
                # a profile newer than the newest pose waits for a later pose, however
                # late the poses are (measured against a pose, never extrapolated)
                (keep if waiting and latest < item[0] else ready).append(item)
            if len(keep) > 2000:     # no pose for seconds: the pose stream is gone
                self._unposed += len(keep) - 2000 if self._recording is not None else 0
                keep = keep[-2000:]
            self._pending = keep
            if self._params is None:
                self._params = self._extraction_params()
            params, reference, groove = self._params, self._reference, self._scan_groove
            poses, legs = [], []
            for item in ready:
                legs.append(self._leg_direction(item[0]))
                try:
                    poses.append(self._poses.at(item[0]))
                except PoseInterpolationError:
                    poses.append(None)
                    self._unposed += legs[-1] is not None
        for (stamp, (x, z), msg_stamp), pose, direction in zip(ready, poses, legs):
            recording = direction is not None
            tagged = None
            if pose is not None and reference is not None and recording:
                s_in_ref = reference.inverse() @ pose @ self._hand_laser
                features = extract_profile_features(*cross_section_profile(x, z, s_in_ref),
                                                    params, reference=groove)
                nominal = features.seam_z_mm if features.valid else _nominal_z(z)
                tagged = tag_profile(stamp, features, pose, self._hand_laser, nominal, direction,
                                     reference)
            else:
                features = extract_profile_features(x, z, params)
                if pose is not None:
                    nominal = features.seam_z_mm if features.valid else _nominal_z(z)
                    tagged = tag_profile(stamp, features, pose, self._hand_laser, nominal)
            with self._lock:
                self._last_profile_stamp_s = max(self._last_profile_stamp_s, stamp)
                if recording and tagged is not None and self._recording is not None:
                    self._recording.append(tagged)
            self._feature_pub.publish(profile_to_msg(tagged, features, msg_stamp))

    def _leg_direction(self, stamp_s: float) -> int | None:
        """The direction of the scan leg a stamp falls in; None outside a scan (under the lock)."""
        if self._recording is None:
            return None
        direction = None
        for start_s, leg_direction in self._legs:
            if stamp_s >= start_s:
                direction = leg_direction
        return direction

    # --- action ------------------------------------------------------------------
    def _on_goal(self, goal: ScanSeam.Goal) -> GoalResponse:
        max_speed = self.get_parameter('max_scan_speed_mm_s').value * MM
        if not (goal.scan_length > 0.0 and 0.0 < goal.speed <= max_speed
                and goal.profile_spacing >= 0.0 and math.isfinite(goal.anchor)):
            self.get_logger().error(
                f'scan_seam goal rejected: length {goal.scan_length} m, speed {goal.speed} m/s '
                f'(max {max_speed}), spacing {goal.profile_spacing} m, anchor {goal.anchor} m')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _execute(self, goal_handle) -> ScanSeam.Result:
        # a coroutine: it waits for the moves without holding the executor, whose
        # callbacks meanwhile take the scan's profiles and poses
        goal: ScanSeam.Goal = goal_handle.request
        result = ScanSeam.Result()
        try:
            subscribed = self._pose_stream.switch(True)
            try:
                if subscribed:
                    # the bridge streams poses all the time: the legs start from one.
                    # Without one the scan goes on: its approach move brings poses from
                    # a bridge that streams only while it moves
                    await wait_until(self, self._has_poses, 2.0)
                await self._switch_transfer(True)
                try:
                    recorded = await self._run_scan(goal_handle, goal)
                finally:
                    # off before the evaluation: in fast mode sim time would wait for
                    # answers to profiles nobody needs while it runs
                    await self._switch_transfer(False)
                scan = self._evaluate(goal, *recorded)
            finally:
                self._pose_stream.switch(self._transfer is None)
                self._process_ready()           # what still waited for a pose, answered
        except _Cancelled:
            goal_handle.canceled()
            result.message = 'scan cancelled'
            return result
        except WeldError as exc:
            self.get_logger().error(f'scan_seam failed: {exc}')
            goal_handle.abort()
            result.success = False
            result.message = str(exc)
            return result
        seam_frame, tagged, evaluation = scan
        stamp = self.get_clock().now().to_msg()
        result.success = True
        result.start_found = evaluation.start_detected
        result.end_found = evaluation.end_detected
        result.features = scan_to_features_msg(evaluation, goal.joint_sequence, stamp)
        result.seam_path = seam_path_to_msg(evaluation.seam_path_mm, seam_frame, stamp)
        result.profiles = [profile_to_msg(t, t.features, _seconds_to_time(t.stamp_s))
                           for t in tagged]
        ends = ('start ' + ('found' if evaluation.start_detected else 'not seen') + ', end '
                + ('found' if evaluation.end_detected else 'not seen'))
        result.message = (f'{evaluation.profiles_used} profiles on the specimen, length '
                          f'{evaluation.length_mm:.1f} mm ({ends})')
        self._path_pub.publish(result.seam_path)
        goal_handle.succeed()
        self.get_logger().info(f'scan_seam: {result.message}')
        return result

    def _clear_poses(self) -> None:
        with self._lock:
            self._poses.clear()     # no interpolation across the time without poses

    def _has_poses(self) -> bool:
        with self._lock:
            return len(self._poses) > 0

    async def _switch_transfer(self, on: bool) -> None:
        """Start or stop the profiler's profile transfer, where a service for it is set.

        Raises:
            SeamScanError: The service is missing or refuses (when starting).
        """
        if self._transfer is None:
            return
        if not await wait_until(self, self._transfer.service_is_ready, 5.0, poll_s=0.1):
            if on:
                raise SeamScanError(f'profile transfer service {self._transfer.srv_name} '
                                    'is not available')
            return
        response = await await_future(self, self._transfer.call_async(SetBool.Request(data=on)),
                                      5.0)
        if on and (response is None or not response.success):
            raise SeamScanError('the profiler did not start its profile transfer'
                                + (f': {response.message}' if response is not None else ''))

    async def _run_scan(self, goal_handle, goal: ScanSeam.Goal):
        seam_frame = msg_to_pose(goal.seam_frame)
        length_mm = goal.scan_length / MM
        speed_mm_s = goal.speed / MM
        tcp_in_seam = Pose.from_kuka(*[float(v) for v in
                                       self.get_parameter('tcp_in_seam').value])
        # the laser line runs ahead of (or behind) the TCP: place the TCP so that
        # the line covers [0, length] of the goal frame
        lead = laser_lead_mm(tcp_in_seam, self._hand_laser)
        start = seam_frame @ Pose(np.array([0.0, -lead, 0.0])) @ tcp_in_seam
        end = seam_frame @ Pose(np.array([0.0, length_mm - lead, 0.0])) @ tcp_in_seam
        if not await wait_until(self, self._move.server_is_ready, 5.0, poll_s=0.1):
            raise SeamScanError('the RSI bridge action /rsi/move_linear is not available')
        await self._move_to(goal_handle, start, self.get_parameter('approach_speed_mm_s').value)
        legs = [(end, 1)]
        if self.get_parameter('both_directions').value and not goal.single_pass:
            legs.append((start, -1))
        with self._lock:
            self._recording = []
            self._legs = []
            self._unposed = 0
            self._reference = seam_frame
            # only a re-scan (single pass) of a joint measured before takes its groove
            self._scan_groove = (self._grooves.get(goal.joint_sequence) if goal.single_pass
                                 else None)
        try:
            travelled = 0.0
            windows = []
            for target, direction in legs:
                # while it runs, a profile is taken for the leg begun after the newest
                # TCP pose seen before its move was sent; the move's result then gives
                # the leg's exact cycles, in the stamps' own clock (the robot's)
                with self._lock:
                    self._legs.append((self._poses.latest_stamp_s, direction))
                move = await self._move_to(goal_handle, target, speed_mm_s,
                                           base_distance_mm=travelled, leg_mm=length_mm)
                leg_end_s = stamp_to_seconds(move.finished)
                if leg_end_s <= 0.0:
                    raise SeamScanError('move_linear reported no cycles for the leg (its '
                                        'result has no started/finished stamps)')
                windows.append((stamp_to_seconds(move.started), leg_end_s, direction))
                # profiles of the leg's last millimetres may still be on their way
                if not await wait_until(self, lambda: self._profiled_until(leg_end_s), 3.0):
                    self.get_logger().warning(
                        f'no profile stamped after {leg_end_s:.3f} s within 3 s: the end of '
                        'the leg may be missing')
                travelled += length_mm
            # profiles stamped before the last pose still wait for a later pose
            await wait_until(self, self._nothing_pending, 1.0)
            with self._lock:
                tagged = profiles_in_legs(self._recording, windows)
                unposed = self._unposed
        finally:
            with self._lock:
                self._recording = None
                self._legs = []
                self._reference = None
                self._scan_groove = None
        if unposed:
            self.get_logger().warning(f'{unposed} profiles of the scan had no TCP pose at their '
                                      'stamp and were left out')
        self.last_scan = tagged     # for diagnostics and tests
        return seam_frame, tagged

    def _evaluate(self, goal: ScanSeam.Goal, seam_frame: Pose, tagged: list):
        """The scan's result from its profiles (after the transfer stopped: seconds of CPU)."""
        spacing_mm = goal.profile_spacing / MM
        # start and end from every profile; features and the result's profiles thinned
        evaluation = evaluate_scan(tagged, seam_frame, self._hand_laser,
                                   self.get_parameter('step_mm').value,
                                   feature_spacing_mm=spacing_mm,
                                   anchor_y_mm=goal.anchor / MM)
        # only a measuring scan sets the reference: a re-scan sees the fill, and a
        # few profiles of an uneven layer read as an empty groove whose "backing" is
        # the fill surface; kept, that groove made the next re-scan measure no fill
        groove = None if goal.single_pass else measured_groove(evaluation)
        if groove is not None:
            with self._lock:
                self._grooves[goal.joint_sequence] = groove
        return seam_frame, thin_profiles(tagged, spacing_mm, seam_frame), evaluation

    def _profiled_until(self, stamp_s: float) -> bool:
        """Whether a profile stamped at or after ``stamp_s`` (s) was processed."""
        with self._lock:
            return self._last_profile_stamp_s >= stamp_s

    def _nothing_pending(self) -> bool:
        with self._lock:
            return not self._pending

    async def _move_to(self, goal_handle, target: Pose, speed_mm_s: float,
                       base_distance_mm: float = 0.0, leg_mm: float = 0.0):
        """Move through the bridge; returns its MoveLinear result (raises SeamScanError)."""
        goal = MoveLinear.Goal(
            target=pose_to_stamped(target, 'base', self.get_clock().now().to_msg()),
            speed=speed_mm_s * MM,
            acceleration=self.get_parameter('acceleration_mm_s2').value * MM)

        def feedback(msg) -> None:
            with self._lock:
                count = len(self._recording) if self._recording is not None else 0
            fb = ScanSeam.Feedback(profiles=count,
                                   distance=(base_distance_mm
                                             + float(msg.feedback.progress) * leg_mm) * MM)
            goal_handle.publish_feedback(fb)

        timeout = self.get_parameter('move_timeout_s').value
        handle = await await_future(
            self, self._move.send_goal_async(goal, feedback_callback=feedback), timeout)
        if handle is None or not handle.accepted:
            raise SeamScanError('move_linear rejected or did not answer the goal')
        result_future = handle.get_result_async()
        if not await wait_until(self, lambda: (result_future.done()
                                               or goal_handle.is_cancel_requested), timeout):
            await await_future(self, handle.cancel_goal_async(), 5.0)
            raise SeamScanError(f'move_linear did not finish within {timeout:.0f} s'
                                if self.context.ok() else 'shutting down')
        if not result_future.done():
            await await_future(self, handle.cancel_goal_async(), 5.0)
            raise _Cancelled()
        move = result_future.result().result
        if not move.success:
            raise SeamScanError(f'move_linear failed: {move.message}')
        return move


class _Cancelled(Exception):
    """The scan goal was cancelled."""


def _seconds_to_time(seconds: float):
    from weld_core.conversions import seconds_to_stamp
    return seconds_to_stamp(seconds)


def _config_dir() -> FilePath:
    """The project's config/ folder (source tree), else the installed share folder."""
    here = FilePath(__file__).resolve().parents[1] / 'config'
    if here.is_dir():
        return here
    import sys
    return FilePath(sys.prefix) / 'share' / 'weld_automation' / 'config'


def _nominal_z(z_mm: np.ndarray) -> float:
    """Typical distance of an invalid profile (for its laser-line point), mm."""
    finite = z_mm[np.isfinite(z_mm)]
    return float(np.median(finite)) if finite.size else 280.0


def laser_lead_mm(tcp_in_seam: Pose, hand_laser: Pose) -> float:
    """How far along +Y of the seam frame the laser line lies from the TCP, mm.

    The sensor's central ray is followed to the seam frame's Z = 0 plane.
    """
    sensor = tcp_in_seam @ hand_laser
    origin, axis = sensor.position_mm, sensor.rotation[:, 2]
    if abs(axis[2]) < 1e-6:
        return 0.0
    point = origin - axis * (origin[2] / axis[2])
    return float(point[1] - tcp_in_seam.position_mm[1])


def main(args: list[str] | None = None) -> None:
    """Entry point of the ``laser_profiler`` console script.

    A bad hand-laser file is a user error: logged, exit code 2, no traceback.
    """
    def factory() -> LaserProfilerNode:
        try:
            return LaserProfilerNode()
        except WeldError as exc:
            rclpy.logging.get_logger('laser_profiler').fatal(f'cannot start: {exc}')
            raise SystemExit(2) from None

    # single-threaded: the scan action is a coroutine (half the CPU per profile)
    run_node(factory, args)


if __name__ == '__main__':
    main()
