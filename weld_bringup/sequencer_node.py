"""The sequencer: the welding job's state machine over the other nodes' services and actions.

Per joint, in QR sequence order: localise (once, from the capture pose), move to
the initial torch pose, touch-sense the groove, inspect the joint with the
profiler along the marker's axis and compensate its angles, scan the corrected
seam, plan, then for every pass approach, arc on, weld with weave, arc off and
retract, re-scanning and re-planning where the schedule says.

Every failure ends in a safe state: arc off, the robot stopped on a ramp (its
move cancelled) and retracted where that is still possible. A joint that fails
before welding is recorded and the job goes on with the next one (parameter
``continue_on_joint_fault``); a lost RSI link or a node that stops answering
ends the job.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import threading
import time

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Vector3
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger

from weld_bringup.job import (JobError, JobSettings, JobState, above, along_wire, job_progress,
                              seam_frame_from_line, translate_in_frame)
from weld_core.conversions import (msg_to_point, msg_to_pose, pose_to_msg, pose_to_stamped,
                                   stamp_to_seconds)
from weld_core.frames import Pose
from weld_core.action_client import ThreadSafeActionClient
from weld_core.async_wait import run_in_thread
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import RECORD_QOS, STATE_QOS
from weld_interfaces.action import MoveLinear, RunJob, ScanSeam, TouchSense
from weld_interfaces.msg import JobStatus, JointResult, RobotState, WeldSchedule
from weld_interfaces.srv import Compensate, Localize, PlanSchedule, SetArc
from weld_localization.torch_pose import TorchPoseParameters, approach_poses

MM = 1e-3  # metres per millimetre


class JobAborted(Exception):
    """The job was cancelled or stopped by the operator."""


class Sequencer(Node):
    """Runs welding jobs: action ``run_job``, status ``/job/status``, service ``stop``."""

    _FLOAT_PARAMETERS = {
        # name: (default, low, high, description)
        'move_speed_mm_s': (50.0, 1.0, 250.0, 'Speed of free moves, mm/s.'),
        'move_acceleration_mm_s2': (200.0, 10.0, 2000.0, 'Acceleration of every move, mm/s^2.'),
        'clearance_mm': (40.0, 5.0, 200.0, 'Height above the joint for free moves, mm.'),
        'retract_mm': (30.0, 5.0, 100.0, 'Retract along the wire after a pass, mm.'),
        'inspection_speed_mm_s': (10.0, 1.0, 100.0, 'Speed of the inspection scan, mm/s.'),
        'scan_speed_mm_s': (5.0, 0.5, 50.0, 'Speed of the measuring scan (paper: 5), mm/s.'),
        'profile_spacing_mm': (1.0, 0.1, 10.0, 'Profile spacing of the scans (paper: 1), mm.'),
        'overscan_mm': (15.0, 0.0, 100.0, 'Scan beyond each end of the joint, mm.'),
        'rescan_inset_mm': (10.0, 0.0, 100.0,
                            'A re-scan of the fill stays this far inside each end of the '
                            'joint, mm (off the specimen a flat plate reads as a full groove).'),
        'inspection_back_mm': (200.0, 0.0, 500.0,
                               'Inspection starts this far behind the touch point along -Y of '
                               '{W}, mm: beyond the joint start wherever the marker sits on '
                               'the joint.'),
        'max_joint_length_mm': (520.0, 50.0, 2000.0, 'Length searched for the joint end, mm.'),
        'weave_frequency_hz': (1.0, 0.1, 10.0, 'Weave frequency of weaving passes, Hz.'),
        'restart_overlap_mm': (10.0, 0.0, 50.0,
                               'A pass interrupted by a fault is restarted this far back of '
                               'where it stopped, over its own crater, mm.'),
        'run_in_mm': (5.0, 0.0, 20.0,
                      'Each pass starts and ends this far inside the measured seam ends, mm.'),
        'touch_standoff_mm': (15.0, 2.0, 60.0,
                              'Wire-tip height above the marker origin where touch sensing '
                              'starts, mm.'),
        'localize_timeout_s': (15.0, 0.5, 120.0,
                               'Wall time the localiser may wait for a fresh image, s.'),
        'service_timeout_s': (20.0, 1.0, 600.0,
                              'Wall time a service or action server may take to answer, s.'),
        'clock_stall_timeout_s': (120.0, 5.0, 3600.0,
                                  'Wall time the node clock may stand still while a move or '
                                  'scan runs before the step fails, s (on sim time a loaded '
                                  'machine slows the clock: step timeouts count node-clock '
                                  'time).'),
    }

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``context``)."""
        super().__init__('sequencer', **kwargs)
        declare(self, [Param(name, default, text, low, high)
                       for name, (default, low, high, text) in self._FLOAT_PARAMETERS.items()] + [
            Param('capture_poses', [300.0, 160.0, 20.0, 0.0, 89.0, 0.0],
                  'TCP poses from which the camera looks for joints, six values each: X, Y, Z '
                  '(mm), A, B, C (deg) in base; joints seen from several are merged.'),
            Param('merge_tolerance_mm', 10.0, 'Two sightings of one sequence number farther '
                  'apart than this are two markers with the same number: an error, mm.',
                  0.5, 100.0),
            Param('procedure_file', '', 'WPS YAML for the planner (empty: the planner default).'),
            Param('continue_on_joint_fault', True,
                  'Go on with the next joint when one fails before welding.'),
            Param('capture_attempts', 2,
                  'Localisation tries per capture pose before the view is given up.', 1, 5),
            Param('max_joints', 20, 'Most joints one job welds.', 1, 100),
        ])
        self.add_on_set_parameters_callback(self._check_parameters)

        self._group = ReentrantCallbackGroup()
        self._status_publisher = self.create_publisher(JobStatus, '/job/status', STATE_QOS)
        self._result_publisher = self.create_publisher(JointResult, '/job/joint_results',
                                                       RECORD_QOS)
        self._localize = self.create_client(Localize, '/localization/localize',
                                            callback_group=self._group)
        self._compensate = self.create_client(Compensate, '/angle_compensation/compensate',
                                              callback_group=self._group)
        self._plan = self.create_client(PlanSchedule, '/planner/plan', callback_group=self._group)
        self._set_arc = self.create_client(SetArc, '/welder/set_arc', callback_group=self._group)
        self._rsi_stop = self.create_client(Trigger, '/rsi/stop', callback_group=self._group)
        self._move = ThreadSafeActionClient(self, MoveLinear, '/rsi/move_linear',
                                            callback_group=self._group)
        self._touch = ThreadSafeActionClient(self, TouchSense, '/touch_sensing/touch_sense',
                                             callback_group=self._group)
        self._scan = ThreadSafeActionClient(self, ScanSeam, '/laser/scan_seam',
                                            callback_group=self._group)
        self.create_subscription(RobotState, '/rsi/state', self._on_robot_state, STATE_QOS,
                                 callback_group=self._group)
        self._server = ActionServer(self, RunJob, '/sequencer/run_job', self._execute,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel,
                                    callback_group=self._group)
        self.create_service(Trigger, '/sequencer/stop', self._on_stop, callback_group=self._group)

        self._busy = threading.Lock()
        self._abort = threading.Event()
        self._abort_reason = ''
        self._active_goal = None
        self._robot_connected = None
        self._status = JobStatus(state=JobState.IDLE.value)
        self._errors: list[str] = []
        # the last record of each joint, and the joint the last job stopped in: what a
        # resume goes on from
        self._records: dict[int, JointResult] = {}
        self._stopped_in: int | None = None
        self._interrupted: dict[int, _Interrupted] = {}     # by joint sequence
        self.create_timer(0.5, self._publish_status, callback_group=self._group)
        self.get_logger().info('sequencer ready: action /sequencer/run_job')

    # --- parameters ------------------------------------------------------------------

    def _check_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'capture_poses':
                values = list(parameter.value)
                if not values or len(values) % 6 or not all(math.isfinite(v) for v in values):
                    return SetParametersResult(
                        successful=False, reason='capture_poses needs groups of 6 finite '
                                                 'values: X Y Z (mm) A B C (deg)')
                if any(abs(b) >= 90.0 for b in values[4::6]):
                    return SetParametersResult(successful=False,
                                               reason='capture_poses: B must be within (-90, 90)')
            if parameter.name == 'procedure_file' and not isinstance(parameter.value, str):
                return SetParametersResult(successful=False, reason='procedure_file is a path')
        if self._busy.locked():
            return SetParametersResult(successful=False,
                                       reason='a job is running: parameters are fixed until '
                                              'it ends')
        return SetParametersResult(successful=True)

    def _settings(self) -> JobSettings:
        p = {name: self.get_parameter(name).value for name in self._FLOAT_PARAMETERS}
        return JobSettings(
            move_speed_mm_s=p['move_speed_mm_s'],
            move_acceleration_mm_s2=p['move_acceleration_mm_s2'],
            clearance_mm=p['clearance_mm'], retract_mm=p['retract_mm'],
            inspection_speed_mm_s=p['inspection_speed_mm_s'],
            scan_speed_mm_s=p['scan_speed_mm_s'], profile_spacing_mm=p['profile_spacing_mm'],
            overscan_mm=p['overscan_mm'], rescan_inset_mm=p['rescan_inset_mm'],
            max_joint_length_mm=p['max_joint_length_mm'],
            weave_frequency_hz=p['weave_frequency_hz'])

    # --- status ----------------------------------------------------------------------

    def _on_robot_state(self, msg: RobotState) -> None:
        self._robot_connected = msg.connected and msg.rsi_active

    def _set_status(self, state: JobState | None = None, message: str | None = None,
                    **fields) -> None:
        if state is not None:
            self._status.state = state.value
        if message is not None:
            self._status.message = message
        for key, value in fields.items():
            setattr(self._status, key, value)
        self._publish_status()
        if self._goal_handle is not None:
            feedback = RunJob.Feedback(status=self._status)
            self._goal_handle.publish_feedback(feedback)

    _goal_handle = None

    def _publish_status(self) -> None:
        self._status.header.stamp = self.get_clock().now().to_msg()
        self._status.errors = list(self._errors)
        self._status_publisher.publish(self._status)

    # --- action server -----------------------------------------------------------------

    def _on_goal(self, _goal) -> GoalResponse:
        if self._busy.locked():
            self.get_logger().warn('run_job rejected: a job is already running')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, _goal_handle) -> CancelResponse:
        self._request_abort('job cancelled')
        return CancelResponse.ACCEPT

    def _on_stop(self, _request, response):
        running = self._busy.locked()
        self._request_abort('stop requested')
        if not running:
            # No job: still make the cell safe (arc off, robot halted).
            threading.Thread(target=self._make_safe, args=(False,), daemon=True).start()
        response.success = True
        response.message = 'stopping the job' if running else 'no job running; cell made safe'
        return response

    def _request_abort(self, reason: str) -> None:
        self._abort_reason = reason
        self._abort.set()
        handle = self._active_goal
        if handle is not None:
            handle.cancel_goal_async()  # the bridge ramps the motion down

    async def _execute(self, goal_handle):
        # the job's steps wait on the other nodes' answers in blocking code: on a thread
        # of its own, the single-threaded executor meanwhile takes those answers
        return await run_in_thread(self, self._run_goal, goal_handle)

    def _run_goal(self, goal_handle):
        with self._busy:
            self._goal_handle = goal_handle
            self._abort.clear()
            self._errors = []
            result = RunJob.Result()
            try:
                result = self._run_job(goal_handle.request)
                self._set_status(JobState.DONE if result.success else JobState.FAULT,
                                 result.message, progress=1.0 if result.success else
                                 self._status.progress)
                goal_handle.succeed()
            except JobAborted as aborted:
                self._make_safe(retract=True)
                result.success = False
                result.message = f'aborted: {aborted}'
                self._set_status(JobState.ABORTED, result.message)
                if goal_handle.is_cancel_requested:
                    goal_handle.canceled()
                else:
                    goal_handle.abort()
            except JobError as error:
                self._make_safe(retract=not error.joint_fatal)
                result.success = False
                result.message = str(error)
                self._errors.append(str(error))
                self._set_status(JobState.FAULT, str(error))
                goal_handle.abort()
            finally:
                result.joints_completed = self._joints_completed
                result.passes_completed = self._passes_completed
                self._goal_handle = None
            self.get_logger().info(f'job ended: {result.message}')
            return result

    # --- the job -----------------------------------------------------------------------

    _joints_completed = 0
    _passes_completed = 0

    def _run_job(self, request: RunJob.Goal) -> RunJob.Result:
        settings = self._settings()
        self._joints_completed = 0
        self._passes_completed = 0
        resume = self._resume_record(request) if request.resume else None
        first_joint = resume.joint_sequence if resume is not None else request.first_joint
        if resume is not None and resume.passes_completed == 0 and \
                resume.joint_sequence not in self._interrupted:
            resume = None             # nothing welded yet: the joint from its start
        joints = self._localize_all(settings)
        joints = [j for j in joints if j.sequence_number >= first_joint]
        joints = joints[:self.get_parameter('max_joints').value]
        if not joints:
            raise JobError(JobState.LOCALIZING,
                           f'no joint in view with sequence number >= {first_joint}')
        sequence = ', '.join(str(j.sequence_number) for j in joints)
        self.get_logger().info(f'{len(joints)} joint(s) in view, welding in order {sequence}')
        self._set_status(joint_count=len(joints))
        failures = []
        for index, joint in enumerate(joints):
            record = JointResult(joint_sequence=joint.sequence_number, marker_pose=joint.pose)
            record.header.frame_id = 'base'
            earlier = resume if resume is not None and \
                resume.joint_sequence == joint.sequence_number else None
            if index == 0:
                self._stopped_in = None          # this job's own, from its first joint on
            try:
                self._weld_joint(index, len(joints), joint, request.procedure_file, settings,
                                 record, earlier)
                record.success = True
                record.message = 'welded'
                self._joints_completed += 1
            except JobError as error:
                record.success = False
                record.message = str(error)
                self._errors.append(f'joint {joint.sequence_number}: {error}')
                self.get_logger().error(f'joint {joint.sequence_number} failed: {error}')
                failures.append(joint.sequence_number)
                if self._stopped_in is None:
                    self._stopped_in = joint.sequence_number
                self._make_safe(retract=not error.joint_fatal)
                if error.joint_fatal or not self.get_parameter('continue_on_joint_fault').value:
                    self._publish_record(record)
                    raise
            except JobAborted as aborted:
                record.success = False
                record.message = f'stopped: {aborted}'
                self._stopped_in = self._stopped_in or joint.sequence_number
                self._publish_record(record)
                raise
            self._publish_record(record)
        result = RunJob.Result()
        result.success = not failures
        result.message = (f'{self._joints_completed} joint(s) welded, '
                          f'{self._passes_completed} pass(es)')
        if failures:
            result.message += f'; failed: joint(s) {", ".join(map(str, failures))}'
        return result

    def _localize_all(self, settings: JobSettings) -> list:
        """Localise from every capture pose and merge the sightings by sequence number."""
        values = list(self.get_parameter('capture_poses').value)
        captures = [Pose.from_kuka(*values[i:i + 6]) for i in range(0, len(values), 6)]
        tolerance = self.get_parameter('merge_tolerance_mm').value
        found: dict[int, object] = {}
        messages = []
        for number, capture in enumerate(captures, start=1):
            self._set_status(JobState.LOCALIZING,
                             f'capture {number}/{len(captures)}: moving to the capture pose',
                             joint_sequence=0, pass_index=0, pass_count=0, progress=0.0)
            self._move_to(capture, settings, state=JobState.LOCALIZING)
            wait_s = self.get_parameter('localize_timeout_s').value
            # a frame lost or late (a loaded camera host) is worth another try; a view
            # that shows no marker says so again and costs one more frame
            for attempt in range(1, self.get_parameter('capture_attempts').value + 1):
                response = self._call(self._localize, Localize.Request(timeout=wait_s),
                                      'localize', JobState.LOCALIZING,
                                      timeout_s=wait_s +
                                      self.get_parameter('service_timeout_s').value)
                if response.success:
                    break
                messages.append(f'capture {number} (attempt {attempt}): {response.message}')
            if not response.success:
                continue
            for joint in response.joints:
                known = found.get(joint.sequence_number)
                if known is None:
                    found[joint.sequence_number] = joint
                    continue
                gap = msg_to_pose(known.pose).translation_error_mm(msg_to_pose(joint.pose))
                if gap > tolerance:
                    raise JobError(JobState.LOCALIZING,
                                   f'two markers carry sequence number {joint.sequence_number} '
                                   f'({gap:.0f} mm apart)')
                if joint.reprojection_error_px < known.reprojection_error_px:
                    found[joint.sequence_number] = joint
        if not found:
            detail = '; '.join(messages) or 'no marker found'
            raise JobError(JobState.LOCALIZING, f'no joint in view ({detail})')
        sequence = sorted(found)
        skipped = sorted(set(range(1, sequence[-1] + 1)) - set(sequence))
        if skipped or messages:
            # the job welds what it found; a missing number is the operator's to check
            warning = (f'localisation found joints {sequence}'
                       + (f', none numbered {skipped}' if skipped else '')
                       + (f' ({"; ".join(messages)})' if messages else ''))
            self.get_logger().warn(warning)
            self._errors.append(warning)
        return [found[key] for key in sequence]

    def _publish_record(self, record: JointResult) -> None:
        record.header.stamp = self.get_clock().now().to_msg()
        self._records[record.joint_sequence] = copy.deepcopy(record)
        self._result_publisher.publish(record)

    def _resume_record(self, request: RunJob.Goal) -> JointResult:
        """The record of the joint a resume goes on with.

        Raises:
            JobError: Nothing to resume (the reason names the joint); fatal to the job,
                so that nothing moves.
        """
        sequence = request.first_joint or self._stopped_in
        if not sequence:
            raise JobError(JobState.IDLE, 'nothing to resume: no job of this sequencer '
                                          'stopped in a joint (give first_joint)', True)
        record = self._records.get(sequence)
        if record is None or record.groove.length <= 0.0:
            raise JobError(JobState.IDLE, f'cannot resume joint {sequence}: this sequencer '
                                          'never measured it (run the job from it instead)', True)
        if record.success:
            raise JobError(JobState.IDLE, f'cannot resume joint {sequence}: it is welded', True)
        return record

    def _weld_joint(self, index: int, count: int, joint, procedure_file: str,
                    settings: JobSettings, record: JointResult,
                    earlier: JointResult | None = None) -> None:
        sequence = joint.sequence_number
        marker = msg_to_pose(joint.pose)
        if earlier is not None:
            self._resume_joint(index, count, marker, procedure_file, settings, record, earlier)
            return
        self._interrupted.pop(sequence, None)        # welded from its start, this time
        self._set_status(JobState.TOUCH_SENSING, f'joint {sequence}: initial torch pose',
                         joint_sequence=sequence, pass_index=0, pass_count=0,
                         progress=job_progress(index, count, 0, 0))
        clearance_pose, start_pose = self._approach_poses(marker, settings)
        self._move_to(clearance_pose, settings)
        self._move_to(start_pose, settings)

        self._set_status(message=f'joint {sequence}: touch sensing')
        touch = self._action(self._touch, TouchSense.Goal(start_pose=pose_to_msg(start_pose)),
                             'touch_sense', JobState.TOUCH_SENSING, timeout_s=600.0)
        if not touch.success:
            raise JobError(JobState.TOUCH_SENSING, f'no groove found: {touch.message}')
        groove_point_mm = msg_to_point(touch.groove_point)
        record.touch_point_pose = pose_to_msg(Pose(groove_point_mm, start_pose.quaternion_xyzw))

        # Inspection along the marker's weld axis through the touch point (Algorithms 2, 3).
        self._set_status(JobState.COMPENSATING, f'joint {sequence}: inspecting start and end')
        inspection_origin = translate_in_frame(
            Pose(groove_point_mm, marker.quaternion_xyzw), marker,
            np.array([0.0, -self.get_parameter('inspection_back_mm').value, 0.0]))
        # the touch point is on this joint: of joints laid in line, the scan measures this one
        back_mm = self.get_parameter('inspection_back_mm').value
        inspection = self._scan_seam(sequence, inspection_origin, settings.max_joint_length_mm,
                                     settings.inspection_speed_mm_s, settings, 'inspection',
                                     anchor_mm=back_mm, ends_required=True)
        compensation = self._call(self._compensate, Compensate.Request(
            joint_pose=joint.pose, start_point=inspection.features.start_point,
            end_point=inspection.features.end_point, top_tilt=inspection.features.top_tilt),
            'compensate', JobState.COMPENSATING)
        if not compensation.success:
            raise JobError(JobState.COMPENSATING, compensation.message)
        record.error_about_x = compensation.error_about_x
        record.error_about_y = compensation.error_about_y
        record.error_about_z = compensation.error_about_z
        corrected = msg_to_pose(compensation.seam_frame)
        # The corrected axes, placed at the seam start the inspection found (root middle).
        scan_frame = Pose(msg_to_point(inspection.features.start_point), corrected.quaternion_xyzw)

        # Measuring scan along the corrected seam.
        self._set_status(JobState.SCANNING, f'joint {sequence}: measuring the groove')
        length_mm = inspection.features.length / MM
        scan = self._measure(sequence, scan_frame, length_mm, settings)
        # {S} for welding: origin at the measured seam start, Y along the measured
        # seam line, Z the corrected plate normal.
        seam_frame = seam_frame_from_line(msg_to_point(scan.features.start_point),
                                          msg_to_point(scan.features.end_point),
                                          corrected.rotation[:, 2])
        length_mm = scan.features.length / MM
        record.seam_frame = pose_to_msg(seam_frame)
        record.groove = scan.features
        record.message = 'measured; welding'
        self._publish_record(record)  # so a job stopped half-way still shows the joint

        self._set_status(JobState.PLANNING, f'joint {sequence}: planning')
        schedule = self._plan_passes(scan.features, procedure_file, 0)
        self._weld_passes(index, count, marker, seam_frame, length_mm, scan.features, schedule,
                          0, procedure_file, settings, record)

    def _approach_poses(self, marker: Pose, settings: JobSettings) -> tuple[Pose, Pose]:
        """The clearance pose over a joint's marker and the initial torch pose (base, mm)."""
        return approach_poses(marker, TorchPoseParameters(
            standoff_mm=self.get_parameter('touch_standoff_mm').value,
            clearance_mm=settings.clearance_mm))

    def _resume_joint(self, index: int, count: int, marker: Pose, procedure_file: str,
                      settings: JobSettings, record: JointResult, earlier: JointResult) -> None:
        """Go on with a half-welded joint: its seam and groove as measured, its fill re-scanned."""
        sequence = earlier.joint_sequence
        moved_mm = marker.translation_error_mm(msg_to_pose(earlier.marker_pose))
        if moved_mm > self.get_parameter('merge_tolerance_mm').value:
            raise JobError(JobState.LOCALIZING, f'cannot resume joint {sequence}: its marker is '
                           f'{moved_mm:.1f} mm from where it was when the joint was measured '
                           '(the part moved or was changed)')
        for name in ('touch_point_pose', 'seam_frame', 'error_about_x', 'error_about_y',
                     'error_about_z', 'groove', 'arc_time'):
            setattr(record, name, copy.deepcopy(getattr(earlier, name)))
        done = earlier.passes_completed
        record.passes_completed = done
        seam_frame = msg_to_pose(earlier.seam_frame)
        length_mm = earlier.groove.length / MM
        self.get_logger().info(f'joint {sequence}: resuming after {done} pass(es)')
        self._set_status(JobState.TOUCH_SENSING, f'joint {sequence}: resuming after {done} '
                         'pass(es)', joint_sequence=sequence, pass_index=done, pass_count=0,
                         progress=job_progress(index, count, 0, 0))
        # from wherever the last job left the torch, over the joint as a joint's start is
        self._move_to(self._approach_poses(marker, settings)[0], settings)
        interrupted = self._interrupted.get(sequence)
        if interrupted is not None:
            # the interrupted pass first, from a little back of where it stopped
            from_mm = max(0.0, interrupted.done_mm -
                          self.get_parameter('restart_overlap_mm').value)
            self._set_status(JobState.WELDING, f'joint {sequence}: pass {done + 1} from '
                             f'{from_mm:.0f} mm (stopped at {interrupted.done_mm:.0f} mm)',
                             pass_index=done + 1, pass_count=done + 1 + len(interrupted.rest))
            self._weld_and_count(record, seam_frame, marker, settings, interrupted, from_mm)
            self._interrupted.pop(sequence, None)
            done = record.passes_completed
            if interrupted.in_cap:
                # a cap once begun is welded as planned: no groove left to measure
                schedule = WeldSchedule(passes=list(interrupted.rest))
                self._weld_passes(index, count, marker, seam_frame, length_mm, earlier.groove,
                                  schedule, done, procedure_file, settings, record)
                return
        # no current plan to fall back on: a failed re-scan or re-plan ends the joint
        schedule = self._replan(index, count, sequence, seam_frame, length_mm, earlier.groove,
                                done, done, procedure_file, settings)
        self._weld_passes(index, count, marker, seam_frame, length_mm, earlier.groove, schedule,
                          done, procedure_file, settings, record)

    def _replan(self, index: int, count: int, sequence: int, seam_frame: Pose,
                length_mm: float, empty_groove, done: int, total: int, procedure_file: str,
                settings: JobSettings):
        """Re-scan the fill after ``done`` passes and plan what remains.

        Raises:
            JobError: The re-scan measured no fill, or the planner refused.
        """
        self._set_status(JobState.SCANNING, f'joint {sequence}: re-scanning after pass {done}',
                         progress=job_progress(index, count, done, max(total, done)))
        rescan = self._measure(sequence, seam_frame, length_mm, settings, rescan=True)
        fill = rescan.features.root_offset
        if fill.samples == 0 or not fill.value > 0.0:
            raise JobError(JobState.SCANNING, 'the re-scan measured no fill')
        self._set_status(JobState.PLANNING, f'joint {sequence}: re-planning')
        return self._plan_passes(_with_fill(empty_groove, rescan.features), procedure_file, done)

    def _weld_passes(self, index: int, count: int, marker: Pose, seam_frame: Pose,
                     length_mm: float, empty_groove, schedule, done: int, procedure_file: str,
                     settings: JobSettings, record: JointResult) -> None:
        """Weld a schedule's passes, re-scanning and re-planning where it says so."""
        sequence = record.joint_sequence
        record.passes_planned = done + len(schedule.passes)
        passes = list(schedule.passes)
        while passes:
            weld_pass = passes.pop(0)
            total = done + 1 + len(passes)
            self._set_status(JobState.WELDING,
                             f'joint {sequence}: pass {done + 1}/{total} (layer '
                             f'{weld_pass.layer}, pass {weld_pass.pass_in_layer})',
                             pass_index=done + 1, pass_count=total,
                             progress=job_progress(index, count, done, total))
            cap_layer = max(p.layer for p in schedule.passes)
            self._weld_and_count(record, seam_frame, marker, settings, _Interrupted(
                weld_pass, 0.0, tuple(passes), weld_pass.layer == cap_layer))
            done = record.passes_completed
            if weld_pass.rescan_after and passes and (passes[0].layer < cap_layer
                                                      or passes[0].pass_in_layer == 1):
                # re-plan up to the start of the cap; a cap once begun is welded as
                # planned (its beads stand above the top, no groove left to measure)
                try:
                    schedule = self._replan(index, count, sequence, seam_frame, length_mm,
                                            empty_groove, done, total, procedure_file, settings)
                except JobError as error:
                    if error.joint_fatal:
                        raise
                    # a half-welded joint is not abandoned over a re-scan or re-plan: the
                    # current plan still holds, so weld on with it and say so
                    warning = f'joint {sequence}: re-plan after pass {done} failed, ' \
                              f'welding on with the current plan ({error})'
                    self.get_logger().warn(warning)
                    self._errors.append(warning)
                    continue
                passes = list(schedule.passes)
                record.passes_planned = done + len(passes)
        self._set_status(progress=job_progress(index + 1, count, 0, 0))

    def _measure(self, sequence: int, seam_frame: Pose, length_mm: float,
                 settings: JobSettings, rescan: bool = False):
        if rescan:
            # a re-scan measures only the fill, one way, inside the joint: its beads
            # may hide the ends, and every profile off the specimen (a flat plate,
            # which a filled-groove reference reads as flush) would bias the fill
            inset = min(settings.rescan_inset_mm, 0.25 * length_mm)
            origin = translate_in_frame(seam_frame, seam_frame, np.array([0.0, inset, 0.0]))
            span = length_mm - 2.0 * inset
            return self._scan_seam(sequence, origin, span, settings.scan_speed_mm_s, settings,
                                   're-scan', single_pass=True, anchor_mm=0.5 * span)
        # the first scan measures the groove both ways (IQR per direction) and must see
        # both ends, which bound every pass
        origin = translate_in_frame(seam_frame, seam_frame,
                                    np.array([0.0, -settings.overscan_mm, 0.0]))
        return self._scan_seam(sequence, origin, length_mm + 2.0 * settings.overscan_mm,
                               settings.scan_speed_mm_s, settings, 'measuring scan',
                               anchor_mm=settings.overscan_mm, ends_required=True)

    def _scan_seam(self, sequence: int, origin: Pose, length_mm: float, speed_mm_s: float,
                   settings: JobSettings, what: str, single_pass: bool = False,
                   anchor_mm: float = 0.0, ends_required: bool = False):
        goal = ScanSeam.Goal(joint_sequence=sequence, seam_frame=pose_to_msg(origin),
                             scan_length=length_mm * MM, speed=speed_mm_s * MM,
                             profile_spacing=settings.profile_spacing_mm * MM,
                             single_pass=single_pass, anchor=anchor_mm * MM)
        expected_s = length_mm / speed_mm_s
        result = self._action(self._scan, goal, what, JobState.SCANNING,
                              timeout_s=30.0 + 4.0 * expected_s)
        if not result.success:
            raise JobError(JobState.SCANNING, f'{what}: {result.message}')
        if ends_required and not (result.start_found and result.end_found):
            missing = ' and '.join(name for name, found in (('start', result.start_found),
                                                            ('end', result.end_found))
                                   if not found)
            raise JobError(JobState.SCANNING,
                           f'{what}: the {missing} of joint {sequence} was not seen within the '
                           f'{length_mm:.0f} mm scanned ({result.message}); check '
                           f'inspection_back_mm and max_joint_length_mm')
        return result

    def _plan_passes(self, features, procedure_file: str, completed: int):
        request = PlanSchedule.Request(groove=features, completed_passes=completed,
                                       procedure_file=procedure_file or
                                       self.get_parameter('procedure_file').value)
        response = self._call(self._plan, request, 'plan', JobState.PLANNING)
        if not response.success:
            raise JobError(JobState.PLANNING, f'schedule refused: {response.message}')
        if not response.schedule.passes and completed == 0:
            raise JobError(JobState.PLANNING, 'the planner returned no passes')
        return response.schedule

    def _weld_and_count(self, record: JointResult, seam_frame: Pose, marker: Pose,
                        settings: JobSettings, pending: _Interrupted,
                        from_mm: float = 0.0) -> None:
        """Weld ``pending.weld_pass`` (from ``from_mm``) and count it in the record.

        Raises:
            JobError: The pass stopped; what a resume needs to finish it is kept.
        """
        try:
            record.arc_time += self._weld_pass(seam_frame, marker, pending.weld_pass, settings,
                                               from_mm)
        except _PassStopped as stopped:
            self._interrupted[record.joint_sequence] = dataclasses.replace(
                pending, done_mm=max(pending.done_mm, stopped.done_mm))
            raise stopped.error from None
        record.passes_completed += 1
        self._passes_completed += 1
        record.message = f'{record.passes_completed} pass(es) welded'
        self._publish_record(record)

    def _weld_pass(self, seam_frame: Pose, marker: Pose, weld_pass, settings: JobSettings,
                   from_mm: float = 0.0) -> float:
        """Weld one pass (from ``from_mm`` along it: the rest of an interrupted one).

        Returns:
            The arc time, s.

        Raises:
            _PassStopped: The move that welds failed (its JobError and how far it got).
        """
        # strike and stop the arc a little inside the joint: the measured ends are
        # good to a millimetre or so, and there are no run-on or run-off tabs
        run_in = self.get_parameter('run_in_mm').value
        pass_start = seam_frame @ translate_in_frame(msg_to_pose(weld_pass.start_pose), Pose(),
                                                     np.array([0.0, run_in, 0.0]))
        end = seam_frame @ translate_in_frame(msg_to_pose(weld_pass.end_pose), Pose(),
                                              np.array([0.0, -run_in, 0.0]))
        line = end.position_mm - pass_start.position_mm
        length_mm = float(np.linalg.norm(line))
        along = line / length_mm
        start = Pose(pass_start.position_mm + along * min(from_mm, 0.9 * length_mm),
                     pass_start.quaternion_xyzw)
        approach = along_wire(start, -settings.retract_mm)
        self._move_to(above(approach, seam_frame, settings.clearance_mm), settings)
        self._move_to(approach, settings)
        self._move_to(start, settings)
        # the bridge strikes the arc in the pass's first RSI cycle, starts the path
        # once the welder reports it established and stops it in the last cycle
        try:
            result = self._move_to(end, settings, speed_mm_s=weld_pass.travel_speed / MM,
                                   weave_width_mm=weld_pass.weave_width / MM,
                                   weave_frequency_hz=weld_pass.weave_frequency or
                                   settings.weave_frequency_hz,
                                   weave_axis=seam_frame.rotation[:, 0], state=JobState.WELDING,
                                   arc=weld_pass)
        except (JobError, JobAborted) as error:
            stop = self._last_final_pose        # where the move stopped
            done_mm = float(np.dot(stop.position_mm - pass_start.position_mm, along))
            raise _PassStopped(error, min(max(done_mm, 0.0), length_mm)) from None
        arc_time_s = stamp_to_seconds(result.finished) - stamp_to_seconds(result.started)
        self._set_status(JobState.RETRACTING)
        retract = along_wire(end, -settings.retract_mm)
        self._move_to(retract, settings)
        self._move_to(above(retract, seam_frame, settings.clearance_mm), settings)
        return arc_time_s

    # --- safe state ------------------------------------------------------------------

    def _arc_off(self) -> None:
        # a move that welds takes its arc off itself; this is for a welder left on otherwise
        if not self._set_arc.service_is_ready():
            return
        future = self._set_arc.call_async(SetArc.Request(arc_on=False))
        if self._wait_future(future, 5.0) is None:
            self.get_logger().error('welder did not confirm arc off within 5 s')

    def _make_safe(self, retract: bool = True) -> None:
        """Arc off, motion halted on a ramp, torch retracted when the link allows."""
        self._arc_off()
        handle = self._active_goal
        if handle is not None:
            self._wait_future(handle.cancel_goal_async(), 5.0)
            self._active_goal = None
        if retract and self._robot_connected and self._move.server_is_ready():
            self._abort.clear()
            try:
                state = self._latest_tcp()
                if state is not None:
                    self._move_to(along_wire(state, -self._settings().retract_mm),
                                  self._settings(), state=JobState.RETRACTING)
            except (JobError, JobAborted) as error:
                self.get_logger().error(f'retract failed: {error}')

    _last_final_pose: Pose | None = None

    def _latest_tcp(self) -> Pose | None:
        return self._last_final_pose

    # --- calls -----------------------------------------------------------------------

    def _check_abort(self) -> None:
        if self._abort.is_set():
            raise JobAborted(self._abort_reason or 'stopped')

    def _wait_future(self, future, timeout_s: float, node_clock: bool = False):
        """The future's result, or None after ``timeout_s`` or on shutdown.

        Args:
            future: Completed by another executor thread.
            timeout_s: Wall seconds, or with ``node_clock`` seconds of the node's
                clock (sim time in fast mode, which waits for the graph on a loaded
                machine); the clock standing still for ``clock_stall_timeout_s``
                of wall time also ends the wait.
            node_clock: Count ``timeout_s`` on the node clock (robot motion).
        """
        event = threading.Event()
        future.add_done_callback(lambda _f: event.set())
        deadline = time.monotonic() + timeout_s
        clock = self.get_clock()
        stall_s = self.get_parameter('clock_stall_timeout_s').value
        start_ns = last_ns = clock.now().nanoseconds
        last_change = time.monotonic()
        while not event.wait(0.05):
            # on shutdown (Ctrl-C, the supervisor gone) stop waiting, so the node can exit
            if not self.context.ok():
                return None
            if not node_clock:
                if time.monotonic() > deadline:
                    return None
                continue
            now_ns = clock.now().nanoseconds
            if now_ns != last_ns:
                last_ns, last_change = now_ns, time.monotonic()
            if (now_ns - start_ns) * 1e-9 > timeout_s or time.monotonic() - last_change > stall_s:
                return None
        return future.result()

    def _call(self, client, request, what: str, state: JobState,
              timeout_s: float | None = None):
        self._check_abort()
        timeout = timeout_s or self.get_parameter('service_timeout_s').value
        if not client.wait_for_service(timeout_sec=timeout):
            raise JobError(state, f'service {client.srv_name} ({what}) is not available after '
                                  f'{timeout:.0f} s', joint_fatal=True)
        response = self._wait_future(client.call_async(request), timeout)
        if response is None:
            raise JobError(state, f'{what} did not answer within {timeout:.0f} s',
                           joint_fatal=True)
        return response

    def _action(self, client: ThreadSafeActionClient, goal, what: str, state: JobState,
                timeout_s: float, feedback_callback=None):
        self._check_abort()
        server_timeout = self.get_parameter('service_timeout_s').value
        if not client.wait_for_server(timeout_sec=server_timeout):
            raise JobError(state, f'action server {what} is not available after '
                                  f'{server_timeout:.0f} s', joint_fatal=True)
        handle = self._wait_future(client.send_goal_async(goal, feedback_callback),
                                   server_timeout)
        if handle is None:
            raise JobError(state, f'{what} did not accept the goal within '
                                  f'{server_timeout:.0f} s', joint_fatal=True)
        if not handle.accepted:
            raise JobError(state, f'{what} rejected the goal')
        self._active_goal = handle
        try:
            if self._abort.is_set():
                handle.cancel_goal_async()
            clock_s = self.get_clock().now().nanoseconds * 1e-9
            wrapped = self._wait_future(handle.get_result_async(), timeout_s, node_clock=True)
        finally:
            self._active_goal = None
        if wrapped is None:
            elapsed_s = self.get_clock().now().nanoseconds * 1e-9 - clock_s
            self._wait_future(handle.cancel_goal_async(), 5.0)
            if not self.context.ok():
                why = 'was interrupted: the node is shutting down'
            elif elapsed_s > timeout_s:
                why = f'did not finish within {timeout_s:.0f} s'
            else:
                why = (f'stalled: the clock stood still for '
                       f'{self.get_parameter("clock_stall_timeout_s").value:.0f} s')
            raise JobError(state, f'{what} {why}', joint_fatal=True)
        final = getattr(wrapped.result, 'final_pose', None)
        if final is not None and final.header.frame_id:
            # where the robot is now, after a failed or cancelled move too (the safe
            # state retracts from there, a resume finishes a pass from there)
            self._last_final_pose = msg_to_pose(final.pose)
        self._check_abort()
        if wrapped.status == GoalStatus.STATUS_CANCELED:
            raise JobAborted(f'{what} was cancelled')
        return wrapped.result

    def _move_to(self, target: Pose, settings: JobSettings, speed_mm_s: float | None = None,
                 weave_width_mm: float = 0.0, weave_frequency_hz: float = 0.0,
                 weave_axis: np.ndarray | None = None,
                 state: JobState | None = None, arc=None):
        """One linear move through the bridge; ``arc`` (a WeldPass) makes it weld.

        Returns:
            The MoveLinear result.

        Raises:
            JobError: The move failed (the bridge's reason in the message).
        """
        speed = speed_mm_s or settings.move_speed_mm_s
        goal = MoveLinear.Goal(
            target=pose_to_stamped(target, 'base', self.get_clock().now().to_msg()),
            speed=speed * MM, acceleration=settings.move_acceleration_mm_s2 * MM,
            weave_width=weave_width_mm * MM,
            weave_frequency=weave_frequency_hz if weave_width_mm > 0 else 0.0,
            weave_pattern='sine' if weave_width_mm > 0 else '')
        if arc is not None:
            goal.arc_on = True
            goal.wire_feed_speed = arc.wire_feed_speed
            goal.current = arc.current
            goal.voltage = arc.voltage
        if weave_axis is not None:
            goal.weave_axis = Vector3(x=float(weave_axis[0]), y=float(weave_axis[1]),
                                      z=float(weave_axis[2]))
        step = state or JobState(self._status.state)
        result = self._action(self._move, goal, 'move_linear', step, timeout_s=600.0)
        if not result.success:
            raise JobError(step, f'move failed: {result.message}',
                           joint_fatal=not self._robot_connected)
        return result


@dataclasses.dataclass(frozen=True)
class _Interrupted:
    """A pass being welded, or one a fault stopped: how far it got, what the plan has after it."""

    weld_pass: object           # weld_interfaces/WeldPass
    done_mm: float              # welded along the pass before it stopped, mm
    rest: tuple                 # the plan's passes after it
    in_cap: bool                # it was a pass of the cap layer


class _PassStopped(Exception):
    """The move that welds a pass failed or was stopped: its error and how far it got."""

    def __init__(self, error: JobError | JobAborted, done_mm: float) -> None:
        super().__init__(str(error))
        self.error = error
        self.done_mm = done_mm


def _with_fill(empty_groove, rescan):
    """The groove geometry of the empty joint with the fill measured by a re-scan.

    Bevels and gap are measured best before welding (a fill hides them), so a
    re-plan keeps those and takes only the root offset and remaining area
    from the re-scan.
    """
    features = copy.deepcopy(empty_groove)
    features.root_offset = rescan.root_offset
    features.remaining_area = rescan.remaining_area
    features.header = rescan.header
    return features


def main(args: list[str] | None = None) -> None:
    """Run the sequencer node."""
    run_node(Sequencer, args)
