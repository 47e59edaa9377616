"""Waits for coroutine callbacks (``async def`` action executes) on any rclpy executor.

An action's execute callback that waits for a service, another action or a
condition need not hold an executor thread: written as a coroutine, it yields
to the executor and is resumed after each batch of callbacks the executor ran
(rclpy re-runs in-progress tasks before every wait). So a node whose long
operation is such a coroutine can spin on a single-threaded executor, which
costs a fraction of the CPU per message of the multi-threaded one here (a
scanning laser_profiler 5-9x less, bench/RESULTS.md). A wall-clock (steady)
timer bounds every wait and wakes the executor at its deadline, so a wait
also ends when nothing else happens.

A long operation written as blocking code (waits on events set by the
executor's callbacks) runs in :func:`run_in_thread` instead: on a thread of
its own, while the coroutine that started it waits for it.

Node-layer helper (imports rclpy), beside ``node_runner``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

_STEADY = Clock(clock_type=ClockType.STEADY_TIME)


class _NextWakeUp:
    """Awaitable that hands control back to the executor once."""

    def __await__(self):
        yield


async def wait_until(node: Node, predicate: Callable[[], bool], timeout_s: float,
                     poll_s: float | None = None) -> bool:
    """Wait until ``predicate()`` holds, for at most ``timeout_s`` of wall time.

    The predicate is checked now and after every batch of callbacks the
    node's executor runs (the events that can change it). One that no
    callback changes (the ROS graph: ``service_is_ready``) needs ``poll_s``.

    Args:
        node: The node whose executor runs the calling coroutine.
        predicate: Condition; it must not block.
        timeout_s: Longest wait, s of wall time (steady clock, not sim time).
        poll_s: Also check every ``poll_s`` s of wall time (None: only after callbacks).

    Returns:
        True when the predicate held, False at the timeout or when the
        node's context shut down.
    """
    if predicate():
        return True
    deadline_s = time.monotonic() + timeout_s
    period_s = min(poll_s, timeout_s) if poll_s else timeout_s
    # its ticks wake the executor, which then resumes this coroutine; in a group of its
    # own, as the caller's (maybe the node's default, mutually exclusive) is held by it
    timer = node.create_timer(max(period_s, 1e-3), lambda: None,
                              callback_group=ReentrantCallbackGroup(), clock=_STEADY)
    try:
        while not predicate():
            if time.monotonic() >= deadline_s or not node.context.ok():
                return False
            await _NextWakeUp()
        return True
    finally:
        node.destroy_timer(timer)


async def await_future(node: Node, future: Future, timeout_s: float):
    """The result of an rclpy future, waiting at most ``timeout_s`` of wall time.

    Args:
        node: The node whose executor runs the calling coroutine.
        future: E.g. from ``call_async`` or ``send_goal_async``.
        timeout_s: Longest wait, s of wall time.

    Returns:
        The future's result, or None when it did not complete in time (the
        future is left as it is) or the context shut down.
    """
    if not await wait_until(node, future.done, timeout_s):
        return None
    return future.result()


async def run_in_thread(node: Node, function: Callable[..., Any], *args: Any) -> Any:
    """Run blocking ``function(*args)`` on a thread of its own and wait for it.

    The function may wait on futures and events that the node's executor
    completes: the executor stays free meanwhile. Its end wakes the executor
    at once (a guard condition), so no polling delays the result.

    Args:
        node: The node whose executor runs the calling coroutine.
        function: What to run; it must end (a daemon thread is left behind
            only when the context shuts down first).
        *args: Its arguments.

    Returns:
        What the function returned.

    Raises:
        Exception: What the function raised, re-raised here.
    """
    outcome: dict[str, Any] = {}
    wake = node.create_guard_condition(lambda: None, callback_group=ReentrantCallbackGroup())

    def target() -> None:
        try:
            outcome['result'] = function(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the awaiting coroutine
            outcome['error'] = exc
        finally:
            try:
                wake.trigger()
            except Exception:  # noqa: BLE001 - destroyed: the waiter left at shutdown
                pass

    thread = threading.Thread(target=target, name=getattr(function, '__name__', 'worker'),
                              daemon=True)
    thread.start()
    try:
        while not outcome and node.context.ok():
            await _NextWakeUp()
    finally:
        node.destroy_guard_condition(wake)
    if 'error' in outcome:
        raise outcome['error']
    return outcome.get('result')
