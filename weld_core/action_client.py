"""An rclpy ActionClient that may send goals from any thread.

rclpy 7.1's ActionClient sends a goal, cancel or result request and only then
files the request's sequence number in its table of pending requests. A
MultiThreadedExecutor can take the server's answer in between; the client then
logs "Ignoring unexpected goal response" and the caller's future never
completes (seen here: the sequencer waited 20 s for a move the bridge had
accepted). This subclass makes sending and filing one step, and lets the
executor handle an answer only once its request is filed.
"""

from __future__ import annotations

import threading

from rclpy.action import ActionClient


class ThreadSafeActionClient(ActionClient):
    """ActionClient whose requests may be sent from threads other than the executor's."""

    def __init__(self, *args, **kwargs) -> None:
        """Same arguments as :class:`rclpy.action.ActionClient`."""
        super().__init__(*args, **kwargs)
        self._send_lock = threading.RLock()

    def send_goal_async(self, *args, **kwargs):
        """Send a goal; see :meth:`rclpy.action.ActionClient.send_goal_async`."""
        with self._send_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle):
        with self._send_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._send_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data):
        """Handle the executor's data once no request is half-sent."""
        with self._send_lock:
            pass
        await super().execute(taken_data)
