"""Graph introspection for the ``weld`` CLI: what ``ros2 node/topic`` give on a full install.

ros2cli and rosidl_runtime_py are not on the pip registries, so the few pieces
the CLI needs are here: importing a message class from its type name, turning
a message into YAML-like text, rate statistics, and a QoS that matches the
publishers of a topic.
"""

from __future__ import annotations

import importlib
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from weld_core.errors import WeldError

# Sequences longer than this are shortened when printed, as ros2 topic echo does.
MAX_PRINTED_SEQUENCE = 16


class IntrospectionError(WeldError):
    """A node, topic or type asked for on the command line does not exist."""


def import_message_type(type_name: str) -> type:
    """Import a message class from a name like ``geometry_msgs/msg/PoseStamped``.

    Raises:
        IntrospectionError: The name is malformed or the type is not installed.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise IntrospectionError(f'malformed type name {type_name!r}: expected pkg/msg/Type')
    package, kind, name = parts
    try:
        module = importlib.import_module(f'{package}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError) as error:
        raise IntrospectionError(f'unknown type {type_name!r}: {error}') from None


def message_to_yaml(message: object, indent: int = 0) -> str:
    """Render a message as YAML-like text, shortening long sequences.

    Args:
        message: A ROS message instance (or any value inside one).
        indent: Current indentation, in spaces.
    """
    pad = ' ' * indent
    if hasattr(message, 'get_fields_and_field_types'):
        lines = []
        for field in message.get_fields_and_field_types():
            value = getattr(message, field)
            if hasattr(value, 'get_fields_and_field_types'):
                lines.append(f'{pad}{field}:')
                lines.append(message_to_yaml(value, indent + 2))
            else:
                lines.append(f'{pad}{field}: {_value_to_text(value, indent + 2)}')
        return '\n'.join(lines)
    return pad + _value_to_text(message, indent)


def _value_to_text(value: object, indent: int) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)) or (hasattr(value, '__len__') and hasattr(value, 'typecode')):
        items = list(value)
        shown = items[:MAX_PRINTED_SEQUENCE]
        if shown and hasattr(shown[0], 'get_fields_and_field_types'):
            pad = ' ' * indent
            text = ''.join(f'\n{pad}-\n{message_to_yaml(item, indent + 2)}' for item in shown)
        else:
            text = '[' + ', '.join(_value_to_text(item, indent) for item in shown)
            text += ', ...]' if len(items) > len(shown) else ']'
        if len(items) > len(shown):
            text += f'  # {len(items)} items'
        return text
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ('.inf' if value > 0 else
                                                         '-.inf' if value < 0 else '.nan')
    if isinstance(value, str):
        return repr(value)
    return str(value)


def wait_for_graph(node: Node, seconds: float) -> None:
    """Let discovery run for a while (DDS discovery takes up to ~3 s here)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.05)


def topic_type(node: Node, topic: str, timeout_s: float) -> str:
    """Wait for a topic to have a publisher and return its type name.

    Waiting for the publisher too (not just the name) lets :func:`matching_qos`
    see the publishers' QoS.

    Raises:
        IntrospectionError: No publisher of the topic appeared within the timeout.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        types = dict(node.get_topic_names_and_types())
        if topic in types and node.get_publishers_info_by_topic(topic):
            return types[topic][0]
        if time.monotonic() >= deadline:
            known = ', '.join(sorted(types)) or 'none'
            raise IntrospectionError(f'topic {topic!r} not found after {timeout_s:.0f} s '
                                     f'(topics seen: {known})')
        time.sleep(0.1)


def matching_qos(node: Node, topic: str, depth: int = 100) -> QoSProfile:
    """A subscription QoS compatible with every publisher of a topic.

    Best effort if any publisher is best effort; transient local only if all
    publishers are (so latched state is still received).
    """
    publishers = node.get_publishers_info_by_topic(topic)
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class RateStatistics:
    """Rate of a topic over a window of arrivals.

    Attributes:
        rate_hz: Average rate, messages per second.
        min_period_s: Shortest period between messages, s.
        max_period_s: Longest period, s.
        std_period_s: Standard deviation of the period, s.
        window: Number of periods in the window.
    """

    rate_hz: float
    min_period_s: float
    max_period_s: float
    std_period_s: float
    window: int


class RateMeter:
    """Arrival-time window for ``weld topic hz`` (pure: feed it times)."""

    def __init__(self, window: int = 10000) -> None:
        """Create a meter keeping the last ``window`` arrival times."""
        self._times: deque[float] = deque(maxlen=window + 1)

    def add(self, arrival_s: float) -> None:
        """Record one arrival time, s."""
        self._times.append(arrival_s)

    def statistics(self) -> RateStatistics | None:
        """Statistics over the window, or None before two arrivals."""
        if len(self._times) < 2:
            return None
        periods = np.diff(np.asarray(self._times))
        mean = float(periods.mean())
        return RateStatistics(rate_hz=1.0 / mean if mean > 0 else math.inf,
                              min_period_s=float(periods.min()),
                              max_period_s=float(periods.max()),
                              std_period_s=float(periods.std()), window=periods.size)
