"""The Jazzy entry-point idiom shared by every node's ``main``.

Each ``*_node.py`` ends with::

    def main(args=None):
        run_node(MyNode, args)

which initialises rclpy, spins the node on a SingleThreadedExecutor, and shuts
down cleanly on Ctrl-C or an external shutdown, as ros2/demos does on the
jazzy branch. Every node here spins single-threaded: a callback that waits is
a coroutine or hands its blocking part to a thread (``weld_core.async_wait``);
rclpy's MultiThreadedExecutor cost a node several times the CPU per message
(bench/RESULTS.md), and a subscription destroyed by one of its threads while
another iterates the node's subscriptions raises InvalidHandle in ``spin``.

Two guards for loaded machines: a message that rclpy fails to take under
load (``RuntimeError: Unable to convert call argument``,
ros/joint_state_publisher#117: the take returns nothing) costs that message,
not the process, and a shutdown that races the executor's wait set (an
``RCLError`` on the invalid context) ends the node as cleanly as Ctrl-C.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

#: What rclpy's pybind take raises when the take under load returned no message.
_FAILED_TAKE = 'Unable to convert call argument'


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Initialise rclpy, spin one node until shutdown, and clean up.

    Args:
        node_factory: Callable creating the node (usually the Node subclass).
        args: Command-line arguments (``--ros-args`` ...), as given to ``main``.
    """
    rclpy.init(args=args)
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = node_factory()
        executor.add_node(node)
        while True:
            try:
                executor.spin()
                break
            except RuntimeError as exc:
                if not rclpy.ok():
                    # SIGINT shut the context down while the executor built its wait set
                    # (rclpy raises RCLError "the given context is not valid" then, not
                    # ExternalShutdownException; seen in a CI run under load): a clean stop
                    break
                if _FAILED_TAKE not in str(exc):
                    raise
                node.get_logger().warning(f'a message was lost in rclpy\'s take under load '
                                          f'({exc}); spinning on', throttle_duration_sec=5.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


@contextmanager
def client_node(name: str, **kwargs) -> Iterator[Node]:
    """A node in an rclpy context of its own, spun on a thread, for a command-line client.

    At the end the executor stops, its thread is joined and the node destroyed
    before the context shuts down: in that order, so that no ROS thread is left
    running when the interpreter exits (it aborts then).

    Args:
        name: The node's name.
        kwargs: Passed to :func:`rclpy.create_node` (e.g. ``parameter_overrides``).
    """
    context = rclpy.context.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node(name, context=context, **kwargs)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, name=f'{name}_spin', daemon=True)
    spinner.start()
    try:
        yield node
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
