"""weld_core.node_runner: the Jazzy spin idiom and its guards for loaded machines."""

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from weld_core import node_runner


class _Quiet(Node):
    def __init__(self):
        super().__init__('quiet_node')


def test_a_shutdown_racing_the_wait_set_is_a_clean_stop(monkeypatch):
    """SIGINT shuts the context down while the executor builds its wait set: rclpy then
    raises RCLError (a RuntimeError) instead of ExternalShutdownException; the node
    must end as cleanly as on Ctrl-C (exit 0), not with a traceback (exit 1)."""
    def spin_into_the_race(self):
        rclpy.shutdown()
        raise RuntimeError('failed to initialize wait set: the given context is not valid, '
                           'either rcl_init() was not called or rcl_shutdown() was called.')

    monkeypatch.setattr(SingleThreadedExecutor, 'spin', spin_into_the_race)
    node_runner.run_node(_Quiet, [])        # returns: no exception
    assert not rclpy.ok()


def test_other_runtime_errors_still_end_the_node(monkeypatch):
    def spin_and_fail(self):
        raise RuntimeError('a real bug')

    monkeypatch.setattr(SingleThreadedExecutor, 'spin', spin_and_fail)
    with pytest.raises(RuntimeError, match='a real bug'):
        node_runner.run_node(_Quiet, [])
    assert not rclpy.ok()                   # try_shutdown ran in the finally
