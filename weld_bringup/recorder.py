"""The rclpy side of bags: record serialized messages from the graph, play them back.

:class:`BagRecorder` lives inside any node's process (the job, ``weld bag
record``): it discovers topics, subscribes with raw (CDR) bytes and a QoS
matching the publishers, and hands the bytes to :class:`weld_bringup.bag.BagWriter`
without deserialising them. :class:`BagPlayer` publishes a bag's bytes back,
with the durability and depth offered when recorded (and reliably), at the
bag's timing (scaled) or as fast
as possible, optionally driving ``/clock`` from the bag's stamps.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

from weld_bringup.bag import (BagError, BagInfo, BagMessage, BagWriter, MessageDefinitions,
                              bag_info, playback_qos, read_bag)
from weld_bringup.introspection import IntrospectionError, import_message_type, matching_qos

_NS = 1_000_000_000
_INFINITE_NS = 9223372036854775807


def _qos_time(duration) -> QosTime:
    ns = int(getattr(duration, 'nanoseconds', 0) or 0)
    if ns <= 0 or ns >= _INFINITE_NS:
        ns = _INFINITE_NS
    return QosTime(sec=ns // _NS, nsec=ns % _NS)


def qos_to_record(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as the bag stores it (rosbags ``Qos``)."""
    def enum(cls, value, default):
        try:
            return cls(int(value))
        except (ValueError, TypeError):
            return default
    return Qos(history=enum(QosHistory, profile.history, QosHistory.UNKNOWN),
               depth=int(profile.depth),
               reliability=enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
               durability=enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def qos_from_record(record: Qos) -> QoSProfile:
    """The rclpy QoS to publish with, from a recorded profile (history, depth, reliability,
    durability; deadlines and liveliness are left at their defaults, as rosbag2's player does)."""
    history = (HistoryPolicy.KEEP_ALL if record.history == QosHistory.KEEP_ALL
               else HistoryPolicy.KEEP_LAST)
    return QoSProfile(
        history=history, depth=max(1, int(record.depth)),
        reliability=(ReliabilityPolicy.BEST_EFFORT
                     if record.reliability == QosReliability.BEST_EFFORT
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL
                    if record.durability == QosDurability.TRANSIENT_LOCAL
                    else DurabilityPolicy.VOLATILE),
        liveliness=LivelinessPolicy.AUTOMATIC)


def is_hidden(topic: str) -> bool:
    """Hidden topics (a name part starting with ``_``: action feedback/status, services)."""
    return any(part.startswith('_') for part in topic.split('/') if part)


class BagRecorder:
    """Records topics of the graph into a bag, from inside a node's process.

    Example::

        recorder = BagRecorder(node, 'runs/x/bag')   # all topics
        recorder.start()
        ...                                          # spin the node as usual
        info = recorder.stop()

    The recorder adds a timer and subscriptions to ``node`` (in a callback
    group of their own); the node must be spinning for it to record.
    Stamps are the node clock's time of arrival (sim time with
    ``use_sim_time``), as ``ros2 bag record`` does.
    """

    def __init__(self, node: Node, output_dir: Path | str, topics: Sequence[str] | None = None,
                 exclude: str | None = None, include_hidden: bool = False,
                 discovery_period_s: float = 0.5, depth: int = 100,
                 writer_options: dict | None = None) -> None:
        """Prepare a recording.

        Args:
            node: The node whose process records (it must be spinning).
            output_dir: The bag folder to create (must not exist).
            topics: Topic names to record; None records every topic, picking
                up new ones while recording.
            exclude: Regular expression of topic names not to record.
            include_hidden: Record hidden topics (``_action``, ``_service``) too.
            discovery_period_s: How often the graph is checked for new topics, s.
            depth: Subscription queue depth.
            writer_options: Keyword options of :class:`BagWriter` (split_s, flush_s, ...).

        Raises:
            BagError: Bad exclude pattern or output folder exists.
        """
        self._node = node
        self._output = Path(output_dir)
        self._topics = [t if t.startswith('/') else '/' + t for t in topics] if topics else None
        try:
            self._exclude = re.compile(exclude) if exclude else None
        except re.error as error:
            raise BagError(f'bad --exclude pattern {exclude!r}: {error}') from None
        self._include_hidden = include_hidden
        self._period = discovery_period_s
        self._depth = depth
        self._writer = BagWriter(self._output, definitions=MessageDefinitions(),
                                 **(writer_options or {}))
        self._group = MutuallyExclusiveCallbackGroup()
        self._subscriptions: dict[str, object] = {}
        self._failed: set[str] = set()
        self._timer = None
        self._lock = threading.Lock()
        self._last: dict[str, bytes] = {}
        self._running = False

    @property
    def path(self) -> Path:
        """The bag folder."""
        return self._output

    @property
    def recorded_topics(self) -> dict[str, str]:
        """Topics subscribed so far: name -> type."""
        return self._writer.topics

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._writer.message_count

    def start(self) -> None:
        """Open the bag and start discovering and subscribing.

        Raises:
            BagError: The bag cannot be created.
        """
        self._writer.open()
        self._running = True
        self._discover()
        self._timer = self._node.create_timer(self._period, self._on_timer,
                                              callback_group=self._group)

    def stop(self) -> BagInfo:
        """Stop recording and close the bag; returns its description."""
        with self._lock:
            self._running = False
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
            self._timer = None
        for subscription in self._subscriptions.values():
            self._node.destroy_subscription(subscription)
        self._subscriptions.clear()
        self._writer.close()
        return bag_info(self._output)

    def _wanted(self, topic: str) -> bool:
        if self._topics is not None:
            return topic in self._topics
        if not self._include_hidden and is_hidden(topic):
            return False
        return not (self._exclude and self._exclude.search(topic))

    def _on_timer(self) -> None:
        self._discover()
        self._writer.poll()

    def _discover(self) -> None:
        if not self._running:
            return
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subscriptions or topic in self._failed or not self._wanted(topic):
                continue
            publishers = self._node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: nothing to record yet
            msgtype = types[0]
            if len(types) > 1:
                self._node.get_logger().warning(
                    f'{topic} has several types {types}; recording {msgtype}')
            try:
                message_class = import_message_type(msgtype)
            except IntrospectionError as error:
                self._failed.add(topic)
                self._node.get_logger().error(f'not recording {topic}: {error}')
                continue
            offered = [qos_to_record(p.qos_profile) for p in publishers]
            self._writer.add_topic(topic, msgtype, offered)
            qos = matching_qos(self._node, topic, depth=self._depth)
            self._subscriptions[topic] = self._node.create_subscription(
                message_class, topic, self._make_callback(topic), qos, raw=True,
                callback_group=self._group)
            self._node.get_logger().info(f'recording {topic} [{msgtype}]')

    def _make_callback(self, topic: str):
        def on_message(data: bytes) -> None:
            with self._lock:
                if not self._running:
                    return
                self._writer.write(topic, self._node.get_clock().now().nanoseconds, data)
                self._last[topic] = data
        return on_message

    def last_message(self, topic: str) -> bytes | None:
        """The CDR bytes of the last message recorded on a topic, or None."""
        with self._lock:
            return self._last.get(topic)


class BagPlayer:
    """Publishes a bag's messages into the graph from a thread of its own.

    The node only provides publishers; the thread sleeps to the bag's timing
    (divided by ``rate``) or not at all (``fast``). With ``publish_clock``
    each message is preceded by ``/clock`` at its stamp (and ``/clock``
    advances at ``clock_hz`` while waiting), so ``use_sim_time`` nodes run on
    the bag's time.
    """

    def __init__(self, node: Node, bag_path: Path | str, rate: float = 1.0, fast: bool = False,
                 publish_clock: bool = False, topics: Sequence[str] | None = None,
                 loop: bool = False, clock_hz: float = 100.0) -> None:
        """Prepare playback: reads the bag's topics and creates the publishers.

        Raises:
            BagError: No bag there, no playable topic, or a rate <= 0.
        """
        if rate <= 0:
            raise BagError(f'--rate must be > 0, not {rate}')
        self._node = node
        self._path = Path(bag_path)
        self._info = bag_info(self._path)
        self._rate = rate
        self._fast = fast
        self._loop = loop
        self._clock_period_ns = int(_NS / clock_hz) if clock_hz > 0 else 0
        wanted = [t if t.startswith('/') else '/' + t for t in topics] if topics else None
        self._publishers = {}
        self.skipped: dict[str, str] = {}
        for topic in self._info.topics:
            if wanted is not None and topic.name not in wanted:
                continue
            try:
                message_class = import_message_type(topic.msgtype)
            except IntrospectionError as error:
                self.skipped[topic.name] = str(error)
                continue
            qos = qos_from_record(playback_qos(topic.qos_profiles))
            # reliable whatever the recording offered: a reliable publisher reaches
            # reliable and best-effort subscribers alike (a bag recorded before a node
            # took a topic reliably still plays to it)
            qos.reliability = ReliabilityPolicy.RELIABLE
            self._publishers[topic.name] = node.create_publisher(message_class, topic.name, qos)
        if wanted is not None:
            for name in set(wanted) - {t.name for t in self._info.topics}:
                self.skipped[name] = 'not in the bag'
        if not self._publishers:
            raise BagError(f'nothing to play from {self._path}: '
                           + ('; '.join(f'{k}: {v}' for k, v in self.skipped.items())
                              or 'the bag has no topics'))
        self._clock = None
        if publish_clock:
            from rosgraph_msgs.msg import Clock
            from weld_core.qos import STATE_QOS
            self._clock_class = Clock
            self._clock = node.create_publisher(Clock, '/clock', STATE_QOS)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.published = 0
        self.error: Exception | None = None

    @property
    def info(self) -> BagInfo:
        """The bag being played."""
        return self._info

    @property
    def topics(self) -> list[str]:
        """Topics played."""
        return sorted(self._publishers)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until every played topic has a subscriber (or the timeout); True if all do."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(p.get_subscription_count() > 0 for p in self._publishers.values()):
                return True
            time.sleep(0.05)
        return all(p.get_subscription_count() > 0 for p in self._publishers.values())

    def wait_for_delivery(self, timeout_s: float) -> bool:
        """Wait until the reliable subscribers have acknowledged every message played.

        A process that exits right after playing would otherwise take the
        unacknowledged messages with it (DDS drops a deleted writer's history).

        Args:
            timeout_s: Longest wait over all topics, s.

        Returns:
            True if everything was acknowledged (best-effort topics always are).
        """
        deadline = time.monotonic() + timeout_s
        publishers = list(self._publishers.values())
        if self._clock is not None:
            publishers.append(self._clock)
        for publisher in publishers:
            remaining_ns = max(int((deadline - time.monotonic()) * _NS), 0)
            if not publisher.wait_for_all_acked(Duration(nanoseconds=remaining_ns)):
                return False
        return True

    def start(self, delay_s: float = 0.0) -> None:
        """Start playing in a background thread after ``delay_s`` seconds."""
        self._thread = threading.Thread(target=self._run, args=(delay_s,), daemon=True,
                                        name='weld-bag-player')
        self._thread.start()

    def stop(self) -> None:
        """Stop playing (returns once the thread has ended)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for playback to end; True if it has."""
        if self._thread is None:
            return True
        self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()

    @property
    def done(self) -> bool:
        """Playback has ended (all messages, stopped, or failed)."""
        return self._thread is not None and not self._thread.is_alive()

    def _publish_clock(self, stamp_ns: int) -> None:
        if self._clock is not None:
            message = self._clock_class()
            message.clock.sec, message.clock.nanosec = divmod(max(0, stamp_ns), _NS)
            self._clock.publish(message)

    def _sleep_until(self, wall_target: float, bag_from_ns: int, bag_to_ns: int,
                     wall_start: float) -> None:
        while not self._stop.is_set():
            remaining = wall_target - time.monotonic()
            if remaining <= 0:
                return
            step = remaining
            if self._clock is not None and self._clock_period_ns:
                step = min(remaining, self._clock_period_ns / _NS / self._rate)
            self._stop.wait(step)
            if self._clock is not None and time.monotonic() < wall_target:
                elapsed_ns = int((time.monotonic() - wall_start) * self._rate * _NS)
                self._publish_clock(min(bag_to_ns, bag_from_ns + elapsed_ns))

    def _run(self, delay_s: float) -> None:
        try:
            if delay_s > 0 and self._stop.wait(delay_s):
                return
            while not self._stop.is_set():
                self._play_once()
                if not self._loop:
                    return
        except BagError as error:
            self.error = error

    def _play_once(self) -> None:
        first_ns = None
        wall_start = time.monotonic()
        for message in read_bag(self._path, topics=self._publishers):
            if self._stop.is_set():
                return
            if first_ns is None:
                first_ns = message.stamp_ns
                wall_start = time.monotonic()
            if not self._fast:
                target = wall_start + (message.stamp_ns - first_ns) / _NS / self._rate
                self._sleep_until(target, first_ns, message.stamp_ns, wall_start)
                if self._stop.is_set():
                    return
            self._publish_clock(message.stamp_ns)
            self._publish(message)

    def _publish(self, message: BagMessage) -> None:
        self._publishers[message.topic].publish(message.data)
        self.published += 1
