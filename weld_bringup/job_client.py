"""A RunJob goal sent to the sequencer of a running graph: its progress lines, result and cancel.

Used by ``weld demo`` (which brings its own graph up) and ``weld job run``
(which talks to a graph already up, e.g. to resume a joint).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.node import Node

from weld_core.action_client import ThreadSafeActionClient
from weld_interfaces.action import RunJob

ACTION = '/sequencer/run_job'


def status_line(status) -> str:
    """One progress line of a JobStatus (weld_interfaces/JobStatus)."""
    return (f'[{100 * status.progress:5.1f} %] {status.state:13s} '
            f'joint {status.joint_sequence}/{status.joint_count} '
            f'pass {status.pass_index}/{status.pass_count}  {status.message}')


class JobRun:
    """One job in flight: ``done`` is set once it ended (``result``) or was refused (``error``).

    Args:
        client: The node's RunJob client on :data:`ACTION`.
        goal: The job.
        say: Where each new progress line goes (a print-like callable).
    """

    def __init__(self, client: ThreadSafeActionClient, goal: RunJob.Goal,
                 say: Callable[[str], None]) -> None:
        self.done = threading.Event()
        self.result: RunJob.Result | None = None
        self.error: str | None = None
        self.handle = None
        self._cancel_requested = False
        self._say = say
        self._last_line = ''
        client.send_goal_async(goal, feedback_callback=self._on_feedback) \
            .add_done_callback(self._on_goal)

    def _on_feedback(self, feedback) -> None:
        line = status_line(feedback.feedback.status)
        if line != self._last_line:
            self._last_line = line
            self._say(line)

    def _on_goal(self, future) -> None:
        handle = future.result()
        if not handle.accepted:
            self.error = 'the sequencer rejected the job'
            self.done.set()
            return
        self.handle = handle
        handle.get_result_async().add_done_callback(self._on_result)
        if self._cancel_requested:          # cancelled while the goal was on its way
            handle.cancel_goal_async()

    def _on_result(self, future) -> None:
        self.result = future.result().result
        self.done.set()

    def cancel(self, say: Callable[[str], None], timeout_s: float = 120.0) -> None:
        """Cancel the job and wait for its end, so that the sequencer takes the arc off,
        stops on a ramp and retracts (and a record holds that end)."""
        self._cancel_requested = True
        if self.handle is None:
            if self.done.is_set():
                return
            say('cancelling the job once the sequencer has it')
        else:
            say('cancelling the job (arc off, stop, retract)')
            self.handle.cancel_goal_async()
        if not self.done.wait(timeout_s):
            say(f'the job did not end within {timeout_s:.0f} s of the cancel')


def start_job(node: Node, goal: RunJob.Goal, say: Callable[[str], None],
              server_timeout_s: float = 30.0) -> JobRun | None:
    """Send a job to the sequencer; None when no sequencer serves :data:`ACTION` in time."""
    client = ThreadSafeActionClient(node, RunJob, ACTION)
    if not client.wait_for_server(timeout_sec=server_timeout_s):
        return None
    return JobRun(client, goal, say)
