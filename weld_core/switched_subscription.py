"""A subscription a node holds only while it uses the stream (node layer).

In fast mode every message a node takes is a callback per *wall* second at
the speed-up (rclpy's executors cost ~0.5-1 ms of CPU each here), so a node
that needs a high-rate stream only during some of its work (the TCP poses
during a scan or a localisation) subscribes for that time only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile

#: No QoS-event handlers: each is a waitable that a multi-threaded executor may be
#: adding to its wait set when another thread destroys the subscription, and rclpy
#: does not catch that race for waitables (InvalidHandle "destruction was requested"
#: ended qr_localizer in a job). The price: an incompatible QoS offered on these
#: topics is not logged by rclpy's default handler.
NO_EVENT_HANDLERS = SubscriptionEventCallbacks(use_default_callbacks=False)


class SwitchedSubscription:
    """A subscription created when switched on and destroyed when switched off.

    Switch it on the thread that spins the node (a callback or coroutine of
    its single-threaded executor, as every node here has): destroyed from
    another thread, the subscription can be met by the executor between its
    wait and its look at the node's subscriptions, and rclpy's ``spin`` then
    raises InvalidHandle (seen in a test on a multi-threaded executor). It has
    no QoS-event handlers either (:data:`NO_EVENT_HANDLERS`).

    Args:
        node: The node that subscribes.
        msg_type: The message type.
        topic: The topic name.
        callback: The message callback.
        qos: The subscription's QoS profile.
        callback_group: The callback group (None: the node's default).
        on_start: Called before each new subscription (e.g. to clear a buffer,
            so nothing is interpolated across the time without messages).
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, callback: Callable[[Any], None],
                 qos: QoSProfile, callback_group: CallbackGroup | None = None,
                 on_start: Callable[[], None] | None = None) -> None:
        self._node = node
        self._args = (msg_type, topic, callback, qos)
        self._group = callback_group
        self._on_start = on_start
        self._subscription = None

    @property
    def active(self) -> bool:
        """Whether the subscription exists now."""
        return self._subscription is not None

    def switch(self, on: bool) -> bool:
        """Subscribe (``on``) or unsubscribe; a no-op when already so.

        Returns:
            Whether a subscription was created by this call.
        """
        if on and self._subscription is None:
            if self._on_start is not None:
                self._on_start()
            self._subscription = self._node.create_subscription(
                *self._args, callback_group=self._group, event_callbacks=NO_EVENT_HANDLERS)
            return True
        if not on and self._subscription is not None:
            self._node.destroy_subscription(self._subscription)
            self._subscription = None
        return False
