"""The Jazzy entry-point idiom shared by every node's ``main``.

Each ``*_node.py`` ends with::

    def main(args=None):
        run_node(MyNode, args)

which initialises rclpy, spins the node, and shuts down cleanly on Ctrl-C or an
external shutdown, as ros2/demos does on the jazzy branch.
"""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None,
             multi_threaded: bool = False) -> None:
    """Initialise rclpy, spin one node until shutdown, and clean up.

    Args:
        node_factory: Callable creating the node (usually the Node subclass).
        args: Command-line arguments (``--ros-args`` ...), as given to ``main``.
        multi_threaded: Spin on a MultiThreadedExecutor (for nodes whose action
            callbacks wait on other services or actions).
    """
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor() if multi_threaded else SingleThreadedExecutor()
    try:
        node = node_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
