"""Bag replay into the real nodes: a replayed cell, and one replay per kind of regression bag.

:class:`ReplayCell` stands in for the devices of a recording. It publishes a
bag's messages (the recorded bytes, headers unchanged) with the bag's own
``/clock``, so ``use_sim_time`` nodes run on the recording's time. With
``gate_on_motion`` it also serves ``/rsi/move_linear`` as a *replayed robot*:
the recorded TCP stream is split into moves
(:func:`weld_bringup.regress.motion_segments`); the player holds before each
recorded move until a MoveLinear goal asks for it, checks that the goal's
target is where the recorded move ended (within ``target_tolerance_mm`` /
``_deg``), plays the move (poses, profiles, clock, at ``rate`` times the
recorded pace) and answers the goal when the recorded TCP has come to rest.
So ``laser_profiler``'s own scan action -- goal, moves, profile tagging,
extraction, start/end, aggregation -- is what runs, not a test path.

Profiles can be flow-controlled (``flow_topic``): the next cloud waits until
the node has answered all but ``max_in_flight`` of the earlier ones, so a
loaded machine slows the replay down instead of dropping profiles.

The replays (:func:`run_replay`) start the node under test in this process on
a MultiThreadedExecutor of its own context (over DDS, like any node), feed
it, call its action or service and return its outputs as plain dicts in
welding units, in the layout of the expected files (:mod:`weld_bringup.regress`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message

from weld_bringup.bag import BagError, BagMessage, bag_info, playback_qos, read_bag
from weld_bringup.introspection import IntrospectionError, import_message_type
from weld_bringup.recorder import qos_from_record
from weld_bringup.regress import MotionSegment, RegressError, motion_segments, pose_distance

_NS = 1_000_000_000
POSE_TOPIC = '/rsi/tcp_pose'
PROFILE_TOPIC = '/scancontrol_pointcloud'


class ReplayCell:
    """Publishes a bag into the graph; optionally a replayed robot serving ``/rsi/move_linear``.

    Example::

        cell = ReplayCell(node, 'bags/seam_scan', gate_on_motion=True,
                          flow_topic='/laser/profile_features')
        cell.start()         # plays up to the first recorded move, then waits for a goal
        ...                  # the node under test sends its MoveLinear goals
        cell.wait(30.0)
    """

    def __init__(self, node: Node, bag: Path | str, topics: Sequence[str] | None = None,
                 rate: float = 4.0, gate_on_motion: bool = False,
                 flow_topic: str = '', flow_source: str = PROFILE_TOPIC, max_in_flight: int = 2,
                 flow_timeout_s: float = 2.0, target_tolerance_mm: float = 5.0,
                 target_tolerance_deg: float = 2.0) -> None:
        """Load the bag and create the publishers (and the action server when gated).

        Args:
            node: The node that publishes (it must be spinning).
            bag: The bag folder.
            topics: Topics to play (default: all; ``/clock`` is played when recorded).
            rate: Speed factor over the recorded timing (> 0).
            gate_on_motion: Serve ``/rsi/move_linear``: each goal releases the next
                recorded move of ``/rsi/tcp_pose``.
            flow_topic: Topic whose messages answer ``flow_source`` messages
                one to one (e.g. ``/laser/profile_features``); empty: no flow control.
            flow_source: The topic that is flow-controlled.
            max_in_flight: Unanswered ``flow_source`` messages allowed.
            flow_timeout_s: Longest wall wait for an answer before going on
                (counted in :attr:`unanswered`), s.
            target_tolerance_mm: Largest distance between a goal's target and
                the end of the recorded move it releases, mm.
            target_tolerance_deg: ... and the angle between them, deg.

        Raises:
            BagError: No bag there or a damaged bag.
            RegressError: Nothing to play, or a gated bag without TCP poses.
        """
        if rate <= 0:
            raise RegressError(f'replay rate must be > 0, not {rate}')
        self._node = node
        self._path = Path(bag)
        self.info = bag_info(self._path)
        wanted = set(topics) if topics else {t.name for t in self.info.topics}
        self._messages: list[BagMessage] = list(read_bag(self._path, topics=wanted))
        if not self._messages:
            raise RegressError(f'{self._path}: no messages on {", ".join(sorted(wanted))}')
        self._rate = rate
        self._publishers = {}
        for topic in self.info.topics:
            if topic.name not in wanted:
                continue
            try:
                message_class = import_message_type(topic.msgtype)
            except IntrospectionError as error:
                raise RegressError(f'{self._path}: cannot play {topic.name}: {error}') from None
            qos = qos_from_record(playback_qos(topic.qos_profiles))
            # reliable whatever the recording offered: a reliable publisher reaches
            # reliable and best-effort subscribers alike, so the nodes under test get the
            # messages with the QoS they take now
            qos.reliability = ReliabilityPolicy.RELIABLE
            self._publishers[topic.name] = node.create_publisher(message_class, topic.name, qos)
        self._lock = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.published = 0
        self.error: str | None = None
        self.unanswered = 0
        self.goals: list[str] = []       # one line per MoveLinear goal: what happened
        self._flow_source = flow_source
        self._max_in_flight = max(0, int(max_in_flight))
        self._flow_timeout_s = flow_timeout_s
        self._in_flight: deque[int] = deque()
        self.segments: list[MotionSegment] = []
        self._holds: list[int] = []     # message index where each recorded move starts
        self._rest_index: list[int] = []  # message index of the first pose at rest after it
        self._released = 0
        self._position = 0
        self._tolerance = (target_tolerance_mm, target_tolerance_deg)
        # header stamps (ns) of the flow-controlled messages, in play order
        self._flow_stamps: dict[int, int] = {}
        self._answered_ns = -1
        # a profile is answered once a TCP pose at or after its stamp has arrived: only
        # those count as in flight (the pose may have been recorded after the profile)
        self._pose_stamps: dict[int, int] = {}
        self._latest_pose_ns = 2**63 - 1
        if flow_topic:
            from weld_core.qos import SENSOR_QOS
            self._flow_stamps = self._header_stamps(flow_source)
            if POSE_TOPIC in {t.name for t in self.info.topics}:
                self._pose_stamps = self._header_stamps(POSE_TOPIC)
            node.create_subscription(import_message_type(self._type_of(flow_topic)), flow_topic,
                                     self._on_flow, SENSOR_QOS)
        self._server = None
        if gate_on_motion:
            self._plan_moves()
            from weld_interfaces.action import MoveLinear
            self._group = ReentrantCallbackGroup()
            self._server = ActionServer(
                node, MoveLinear, '/rsi/move_linear', self._execute_move,
                goal_callback=lambda _goal: GoalResponse.ACCEPT,
                cancel_callback=lambda _goal: CancelResponse.ACCEPT,
                callback_group=self._group)

    # -- set-up
    @staticmethod
    def _type_of(topic: str) -> str:
        known = {'/laser/profile_features': 'weld_interfaces/msg/GrooveProfile'}
        if topic in known:
            return known[topic]
        raise RegressError(f'flow control on {topic}: unknown answer type')

    def _plan_moves(self) -> None:
        from geometry_msgs.msg import PoseStamped

        stamps, positions, quats, indices = [], [], [], []
        for index, message in enumerate(self._messages):
            if message.topic != POSE_TOPIC:
                continue
            msg = deserialize_message(message.data, PoseStamped)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if stamps and stamp <= stamps[-1]:
                continue   # a repeated stamp carries no motion
            p, q = msg.pose.position, msg.pose.orientation
            stamps.append(stamp)
            positions.append((p.x * 1e3, p.y * 1e3, p.z * 1e3))
            quats.append((q.x, q.y, q.z, q.w))
            indices.append(index)
        if len(stamps) < 2:
            raise RegressError(f'{self._path}: no recorded TCP poses on {POSE_TOPIC} to replay '
                               'moves from')
        self.segments = motion_segments(stamps, np.array(positions), np.array(quats))
        if not self.segments:
            raise RegressError(f'{self._path}: the recorded TCP never moves')
        stamps_arr = np.array(stamps)
        for segment in self.segments:
            first_moving = int(np.searchsorted(stamps_arr, segment.start_s, side='right'))
            at_rest = int(np.searchsorted(stamps_arr, segment.end_s, side='left'))
            self._holds.append(indices[min(first_moving, len(indices) - 1)])
            self._rest_index.append(indices[min(at_rest, len(indices) - 1)])

    def _header_stamps(self, topic: str) -> dict[int, int]:
        message_class = import_message_type(self.info_type(topic))
        stamps = {}
        for index, message in enumerate(self._messages):
            if message.topic == topic:
                stamp = deserialize_message(message.data, message_class).header.stamp
                stamps[index] = stamp.sec * _NS + stamp.nanosec
        return stamps

    def info_type(self, topic: str) -> str:
        """The recorded type of a topic of the bag."""
        for summary in self.info.topics:
            if summary.name == topic:
                return summary.msgtype
        raise RegressError(f'{self._path}: no topic {topic}')

    def _on_flow(self, msg) -> None:
        # an answer carries the profile's stamp: it answers every profile up to it
        # (a best-effort answer lost on the way then costs nothing)
        stamp = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
        with self._lock:
            self._answered_ns = max(self._answered_ns, stamp)
            self._lock.notify_all()

    # -- playing
    def start(self) -> None:
        """Start playing in a background thread (up to the first recorded move when gated)."""
        self._thread = threading.Thread(target=self._run, daemon=True, name='weld-replay-cell')
        self._thread.start()

    def stop(self) -> None:
        """Stop playing."""
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until every message was played; True if so."""
        if self._thread is None:
            return False
        self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()

    @property
    def done(self) -> bool:
        """Every message was played (or playing stopped)."""
        return self._thread is not None and not self._thread.is_alive()

    @property
    def moves_left(self) -> int:
        """Recorded moves not asked for yet."""
        return len(self.segments) - self._released

    def _run(self) -> None:
        wall = time.monotonic()
        previous_ns = self._messages[0].stamp_ns
        hold = 0
        for index, message in enumerate(self._messages):
            if self._stop.is_set():
                return
            if hold < len(self._holds) and index == self._holds[hold]:
                with self._lock:   # the robot rests here until a goal asks for the move
                    while self._released <= hold and not self._stop.is_set():
                        self._lock.wait(0.1)
                if self._stop.is_set():
                    return
                hold += 1
                wall = time.monotonic()
                previous_ns = message.stamp_ns
            wall += max(0, message.stamp_ns - previous_ns) / _NS / self._rate
            previous_ns = message.stamp_ns
            delay = wall - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if index in self._flow_stamps and not self._wait_for_flow():
                wall = time.monotonic()
            try:
                self._publishers[message.topic].publish(message.data)
            except Exception as error:  # noqa: BLE001 - rclpy raises several kinds at shutdown
                self.error = f'publishing {message.topic} failed: {error}'
                return
            with self._lock:
                self.published += 1
                self._position = index + 1
                if index in self._flow_stamps:
                    self._in_flight.append(self._flow_stamps[index])
                if index in self._pose_stamps:
                    self._latest_pose_ns = max(self._pose_stamps[index],
                                               -1 if self._latest_pose_ns == 2**63 - 1
                                               else self._latest_pose_ns)
                self._lock.notify_all()

    def _wait_for_flow(self) -> bool:
        """Wait until at most ``max_in_flight`` sent messages are unanswered; False on timeout."""
        deadline = time.monotonic() + self._flow_timeout_s
        with self._lock:
            while True:
                while self._in_flight and self._in_flight[0] <= self._answered_ns:
                    self._in_flight.popleft()
                answerable = sum(1 for stamp in self._in_flight if stamp <= self._latest_pose_ns)
                if answerable <= self._max_in_flight:
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    self.unanswered += 1
                    self._in_flight.popleft()   # go on without its answer
                    return False
                self._lock.wait(min(remaining, 0.05))

    # -- the replayed robot
    def _execute_move(self, goal_handle):
        from weld_core.conversions import msg_to_pose, seconds_to_stamp
        from weld_interfaces.action import MoveLinear

        result = MoveLinear.Result()
        with self._lock:
            index = self._released
        if index >= len(self.segments):
            result.success = False
            result.message = (f'replayed robot: goal {index + 1} asks for a move the recording '
                              f'does not have (it holds {len(self.segments)} moves)')
            self.goals.append(result.message)
            goal_handle.abort()
            return result
        segment = self.segments[index]
        target = msg_to_pose(goal_handle.request.target.pose)
        off_mm, off_deg = pose_distance(target.position_mm, target.quaternion_xyzw,
                                        segment.end_position_mm, segment.end_quat_xyzw)
        line = (f'move {index + 1}/{len(self.segments)}: target {off_mm:.2f} mm, '
                f'{off_deg:.2f} deg from the recorded end')
        if off_mm > self._tolerance[0] or off_deg > self._tolerance[1]:
            result.success = False
            result.message = (f'replayed robot: {line}, beyond {self._tolerance[0]} mm / '
                              f'{self._tolerance[1]} deg: the node asks for another motion than '
                              'the recorded one')
            self.goals.append(result.message)
            goal_handle.abort()
            return result
        self.goals.append(line)
        rest = self._rest_index[index]
        with self._lock:
            self._released = index + 1
            self._lock.notify_all()
            started = self._position
            while self._position <= rest and not self._stop.is_set() and self.error is None:
                if goal_handle.is_cancel_requested:
                    break
                self._lock.wait(0.1)
                span = max(1, rest + 1 - started)
                progress = min(1.0, (self._position - started) / span)
                goal_handle.publish_feedback(MoveLinear.Feedback(progress=progress))
        if goal_handle.is_cancel_requested:
            goal_handle.canceled()
            result.message = 'cancelled'
            return result
        result.success = self.error is None and not self._stop.is_set()
        result.message = self.error or line
        # the move's cycles as the recording has them: from its last pose at rest
        # before it to its first at rest after it
        result.started = seconds_to_stamp(segment.start_s)
        result.finished = seconds_to_stamp(segment.end_s)
        (goal_handle.succeed if result.success else goal_handle.abort)()
        return result


# --- the replays ------------------------------------------------------------------------------

def _mm(point) -> list[float]:
    return [point.x * 1e3, point.y * 1e3, point.z * 1e3]


def _statistic(stat, scale: float) -> dict[str, Any]:
    return {'value': stat.value * scale if stat.samples else None,
            'spread': stat.spread * scale if stat.samples else None,
            'samples': int(stat.samples)}


def groove_features_dict(msg) -> dict[str, Any]:
    """weld_interfaces/GrooveFeatures in welding units (mm, deg, mm^2) for an expected file."""
    deg = math.degrees(1.0)
    return {
        'thickness_mm': _statistic(msg.thickness, 1e3),
        'groove_angle_deg': _statistic(msg.groove_angle, deg),
        'root_gap_mm': _statistic(msg.root_gap, 1e3),
        'root_face_mm': _statistic(msg.root_face, 1e3),
        'length_mm': msg.length * 1e3,
        'start_point_mm': _mm(msg.start_point),
        'end_point_mm': _mm(msg.end_point),
        'top_tilt_deg': msg.top_tilt * deg,
        'confidence': msg.confidence,
    }


def schedule_dict(msg) -> dict[str, Any]:
    """weld_interfaces/WeldSchedule as the passes in welding units (mm, mm/s, deg, g, s)."""
    deg = math.degrees(1.0)
    passes = [{
        'index': int(p.index), 'layer': int(p.layer), 'pass_in_layer': int(p.pass_in_layer),
        'wire_feed_speed_mm_s': p.wire_feed_speed * 1e3, 'travel_speed_mm_s': p.travel_speed * 1e3,
        'current_a': p.current, 'voltage_v': p.voltage,
        'lateral_offset_mm': p.lateral_offset * 1e3, 'height_mm': p.height * 1e3,
        'work_angle_deg': p.work_angle * deg, 'weave_width_mm': p.weave_width * 1e3,
        'bead_area_mm2': p.bead_area * 1e6, 'consumable_mass_g': p.consumable_mass * 1e3,
        'arc_time_s': p.arc_time, 'rescan_after': bool(p.rescan_after)} for p in msg.passes]
    return {'procedure': msg.procedure_name, 'passes': passes,
            'total_consumable_mass_g': msg.total_consumable_mass * 1e3,
            'total_arc_time_s': msg.total_arc_time}


def joint_location_dict(msg) -> dict[str, Any]:
    """weld_interfaces/JointLocation: sequence, {W} in base (mm, KUKA ABC deg), reprojection."""
    from weld_core.conversions import msg_to_pose

    pose = msg_to_pose(msg.pose)
    x, y, z, a, b, c = pose.to_kuka()
    return {'sequence': int(msg.sequence_number), 'name': msg.name,
            'marker_type': msg.marker_type, 'position_mm': [x, y, z],
            'kuka_abc_deg': [a, b, c], 'reprojection_error_px': msg.reprojection_error_px}


class _Graph:
    """A context, an executor thread and the nodes of one replay; shut down on exit."""

    def __init__(self, domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor

        self.context = Context()
        kwargs = {'domain_id': domain_id} if domain_id is not None else {}
        rclpy.init(context=self.context, **kwargs)
        self.executor = MultiThreadedExecutor(num_threads=6, context=self.context)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True,
                                        name='weld-replay-executor')
        self.nodes: list[Node] = []
        self.cell: ReplayCell | None = None

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def client_node(self, name: str = 'weld_replay') -> Node:
        from rclpy.parameter import Parameter
        return self.add(Node(name, context=self.context,
                             parameter_overrides=[Parameter('use_sim_time', value=True)]))

    def __enter__(self) -> _Graph:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        import rclpy
        if self.cell is not None:
            self.cell.stop()
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)   # no callback may run on a destroyed node
        for node in self.nodes:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        rclpy.try_shutdown(context=self.context)


def _overrides(parameters: Mapping[str, Any]) -> list:
    from rclpy.parameter import Parameter
    values = {'use_sim_time': True}
    values.update(parameters or {})
    return [Parameter(name, value=value) for name, value in values.items()]


def wait_future(future, timeout_s: float, what: str):
    """Wait for a future another thread's executor completes; its result.

    Raises:
        RegressError: No answer within ``timeout_s`` (wall time).
    """
    event = threading.Event()
    future.add_done_callback(lambda _f: event.set())
    if not event.wait(timeout_s):
        raise RegressError(f'{what} did not answer within {timeout_s:.0f} s')
    return future.result()


def replay_seam_scan(bag: Path | str, inputs: Mapping[str, Any],
                     parameters: Mapping[str, Any] | None = None,
                     timeout_s: float = 120.0, rate: float = 4.0) -> dict[str, Any]:
    """Replay a seam-scan bag through ``laser_profiler``'s own ScanSeam action.

    Args:
        bag: The bag (``/clock``, ``/rsi/tcp_pose``, ``/scancontrol_pointcloud``).
        inputs: ``goal`` (seam_frame_kuka: X Y Z mm A B C deg, scan_length_mm,
            speed_mm_s, profile_spacing_mm, single_pass, joint_sequence) and
            ``parameters`` (of laser_profiler).
        parameters: Extra laser_profiler parameters (they win; e.g. a perturbation).
        timeout_s: Wall time allowed for the scan, s.
        rate: Replay speed over the recorded pace.

    Returns:
        ``{'success', 'message', 'features': {...}, 'profiles': n}`` in mm / deg.

    Raises:
        RegressError: The replay could not run (bad inputs, no action server, timeout).
        BagError: The bag cannot be read.
    """
    from weld_core.action_client import ThreadSafeActionClient
    from weld_core.conversions import pose_to_msg
    from weld_core.frames import Pose
    from weld_interfaces.action import ScanSeam
    from weld_laser.laser_profiler_node import LaserProfilerNode

    goal_in = dict(inputs.get('goal') or {})
    try:
        goal = ScanSeam.Goal(
            joint_sequence=int(goal_in.get('joint_sequence', 1)),
            seam_frame=pose_to_msg(Pose.from_kuka(*[float(v) for v in
                                                    goal_in['seam_frame_kuka']])),
            scan_length=float(goal_in['scan_length_mm']) * 1e-3,
            speed=float(goal_in['speed_mm_s']) * 1e-3,
            profile_spacing=float(goal_in.get('profile_spacing_mm', 0.0)) * 1e-3,
            single_pass=bool(goal_in.get('single_pass', False)))
        if 'anchor_mm' in goal_in:   # a point on the joint (the touch point), m in the goal
            goal.anchor = float(goal_in['anchor_mm']) * 1e-3
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise RegressError(f'seam scan goal {goal_in}: {error}') from None
    params = dict(inputs.get('parameters') or {})
    params.update(parameters or {})
    with _Graph() as graph:
        profiler = graph.add(LaserProfilerNode(context=graph.context,
                                               parameter_overrides=_overrides(params)))
        client_node = graph.client_node()
        graph.cell = ReplayCell(client_node, bag, rate=rate, gate_on_motion=True,
                                flow_topic='/laser/profile_features')
        client = ThreadSafeActionClient(client_node, ScanSeam, '/laser/scan_seam')
        if not client.wait_for_server(timeout_sec=20.0):
            raise RegressError('laser_profiler does not serve /laser/scan_seam')
        _wait_for_subscribers(graph.cell, 10.0)
        graph.cell.start()
        handle = wait_future(client.send_goal_async(goal), 60.0, 'laser_profiler (goal)')
        if not handle.accepted:
            raise RegressError('laser_profiler rejected the recorded scan goal')
        result = wait_future(handle.get_result_async(), timeout_s, 'the seam scan').result
        del profiler
        out = {'success': bool(result.success), 'message': result.message,
               'profiles': len(result.profiles), 'moves': len(graph.cell.goals),
               'stalls': graph.cell.unanswered}
        if result.success:
            out['features'] = groove_features_dict(result.features)
        return out


def _wait_for_subscribers(cell: ReplayCell, timeout_s: float) -> None:
    """Give discovery its time: every played topic matched (or the timeout)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() > 0 for name, p in cell._publishers.items()
               if name != '/clock'):
            time.sleep(0.3)
            return
        time.sleep(0.05)


def replay_localization(bag: Path | str, inputs: Mapping[str, Any],
                        parameters: Mapping[str, Any] | None = None,
                        timeout_s: float = 60.0, rate: float = 4.0) -> dict[str, Any]:
    """Replay a localisation bag into ``qr_localizer`` and call its Localize service.

    The bag (``/clock``, ``/rsi/tcp_pose``, ``/camera/camera_info``,
    ``/camera/image_raw``) is played whole; then ``/localization/localize``
    finds the joints in the last image with the TCP pose at its stamp.

    Returns:
        ``{'success', 'message', 'joints': [...]}`` (mm, deg, px).

    Raises:
        RegressError: The replay could not run. BagError: The bag cannot be read.
    """
    from weld_interfaces.srv import Localize
    from weld_localization.qr_localizer_node import QrLocalizerNode

    params = dict(inputs.get('parameters') or {})
    params.update(parameters or {})
    with _Graph() as graph:
        graph.add(QrLocalizerNode(context=graph.context, parameter_overrides=_overrides(params)))
        client_node = graph.client_node()
        graph.cell = ReplayCell(client_node, bag, rate=rate)
        client = client_node.create_client(Localize, '/localization/localize')
        if not client.wait_for_service(timeout_sec=20.0):
            raise RegressError('qr_localizer does not serve /localization/localize')
        _wait_for_subscribers(graph.cell, 10.0)
        graph.cell.start()
        if not graph.cell.wait(timeout_s):
            raise RegressError(f'the localisation bag did not play within {timeout_s:.0f} s')
        time.sleep(0.5)   # the last image and poses reach the node
        response = wait_future(client.call_async(Localize.Request(
            timeout=float(inputs.get('localize_timeout_s', 0.5)))), timeout_s, 'qr_localizer')
        return {'success': bool(response.success), 'message': response.message,
                'joints': [joint_location_dict(j) for j in response.joints]}


def recorded_plan_request(bag: Path | str, joint_sequence: int):
    """The groove a job measured for one joint: the GrooveFeatures of its last JointResult.

    Raises:
        RegressError: The bag has no result for that joint.
    """
    from weld_interfaces.msg import JointResult

    groove = None
    for message in read_bag(bag, topics=['/job/joint_results']):
        msg = deserialize_message(message.data, JointResult)
        if msg.joint_sequence == joint_sequence and msg.groove.thickness.samples > 0:
            groove = msg.groove
    if groove is None:
        raise RegressError(f'{bag}: no measured groove for joint {joint_sequence} in '
                           '/job/joint_results')
    return groove


def replay_job(bag: Path | str, inputs: Mapping[str, Any],
               parameters: Mapping[str, Any] | None = None,
               timeout_s: float = 60.0, rate: float = 50.0) -> dict[str, Any]:
    """Replay a job bag's planning: the job's measured groove into ``multipass_planner``.

    The bag's ``/clock`` is played (the planner runs on the job's time); for
    each joint in ``inputs['joints']`` the groove the job measured (its
    recorded JointResult) goes to ``/planner/plan`` with the job's procedure.

    Returns:
        ``{'joints': [{'sequence', 'success', 'message', 'features', 'schedule'}]}``.

    Raises:
        RegressError: The replay could not run. BagError: The bag cannot be read.
    """
    from weld_interfaces.srv import PlanSchedule
    from weld_scheduler.multipass_planner_node import MultipassPlannerNode

    params = dict(inputs.get('parameters') or {})
    params.update(parameters or {})
    procedure = _repo_path(inputs.get('procedure_file', ''))
    joints = [int(j) for j in inputs.get('joints', [1])]
    requests = {j: recorded_plan_request(bag, j) for j in joints}
    with _Graph() as graph:
        graph.add(MultipassPlannerNode(context=graph.context,
                                       parameter_overrides=_overrides(params)))
        client_node = graph.client_node()
        graph.cell = ReplayCell(client_node, bag, topics=['/clock'], rate=rate)
        client = client_node.create_client(PlanSchedule, '/planner/plan')
        if not client.wait_for_service(timeout_sec=20.0):
            raise RegressError('multipass_planner does not serve /planner/plan')
        graph.cell.start()
        out = []
        for sequence, groove in requests.items():
            response = wait_future(client.call_async(PlanSchedule.Request(
                groove=groove, procedure_file=str(procedure))), timeout_s, 'multipass_planner')
            entry = {'sequence': sequence, 'success': bool(response.success),
                     'message': response.message, 'features': groove_features_dict(groove)}
            if response.success:
                entry['schedule'] = schedule_dict(response.schedule)
            out.append(entry)
        return {'joints': out}


def _repo_path(text: str) -> Path | str:
    from weld_bringup.regress import REPO_ROOT
    if not text:
        return ''
    path = Path(text)
    return path if path.is_absolute() else REPO_ROOT / path


#: Topics each kind of replay needs, with their types.
REQUIRED_TOPICS = {
    'seam_scan': {'/clock': 'rosgraph_msgs/msg/Clock',
                  POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
                  PROFILE_TOPIC: 'sensor_msgs/msg/PointCloud2'},
    'localization': {'/clock': 'rosgraph_msgs/msg/Clock',
                     POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
                     '/camera/image_raw': 'sensor_msgs/msg/Image',
                     '/camera/camera_info': 'sensor_msgs/msg/CameraInfo'},
    'job': {'/clock': 'rosgraph_msgs/msg/Clock',
            '/job/joint_results': 'weld_interfaces/msg/JointResult'},
}


def check_replayable(kind: str, bag: Path | str) -> None:
    """Refuse a bag a replay cannot trust, before any node starts.

    A regression replay needs the whole recording: a bag without
    metadata.yaml, with a file cut short, with a damaged chunk (CRC-checked
    read of everything) or with a needed topic missing or of another type
    is an error naming the problem.

    Raises:
        RegressError: Missing metadata, truncated file, missing/wrong topic.
        BagError: No bag there. BagCorruptError: A damaged chunk.
    """
    from weld_bringup.bag import verify_bag

    info = bag_info(bag)
    if not info.metadata_version:
        raise RegressError(f'{bag}: no metadata.yaml: not a complete rosbag2 bag '
                           '(weld bag reindex writes one)')
    if info.recovered_files:
        raise RegressError(f'{bag}: {", ".join(info.recovered_files)} is truncated or was never '
                           'closed; a regression replay needs the whole recording')
    types = {t.name: t.msgtype for t in info.topics}
    required = REQUIRED_TOPICS.get(kind, {})
    for topic, msgtype in required.items():
        if topic in types and types[topic] != msgtype:
            raise RegressError(f'{bag}: {topic} is {types[topic]}, not {msgtype}')
    missing = [topic for topic in required if topic not in types]
    if missing:
        raise RegressError(f'{bag}: no {", ".join(missing)} (a {kind} replay needs '
                           f'{", ".join(required)})')
    verify_bag(bag)


#: kind of an expected file -> its replay.
REPLAYS: dict[str, Callable[..., dict[str, Any]]] = {
    'seam_scan': replay_seam_scan,
    'localization': replay_localization,
    'job': replay_job,
}


def run_replay(kind: str, bag: Path | str, inputs: Mapping[str, Any],
               parameters: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run the replay of ``kind`` on ``bag``; the node's outputs as a dict.

    Raises:
        RegressError: Unknown kind or the replay failed to run.
        BagError: The bag is missing, truncated or corrupt.
    """
    if kind not in REPLAYS:
        raise RegressError(f'no replay of kind {kind!r}')
    check_replayable(kind, bag)
    try:
        return REPLAYS[kind](bag, inputs, parameters)
    except BagError:
        raise
    except (KeyError, TypeError, ValueError) as error:
        raise RegressError(f'replay {kind} of {bag}: bad inputs ({error})') from None
