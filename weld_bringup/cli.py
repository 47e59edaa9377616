"""The ``weld`` command: run nodes, look at the graph, and every package's tools.

Subcommands of this module: ``run``, ``node list``, ``topic list|echo|hz``,
``demo``. Other packages add theirs through ``register(subparsers)`` in their
own ``cli.py`` (see :data:`PLUGIN_MODULES`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from importlib import metadata

DISTRIBUTION = 'weld_automation'

# Packages whose cli.py adds subcommands; a package not written yet is skipped.
PLUGIN_MODULES = (
    'weld_sim.cli',
    'weld_rsi_bridge.cli',
    'weld_localization.cli',
    'weld_laser.cli',
    'weld_scheduler.cli',
    'weld_bringup.bag_cli',
    'weld_bringup.regress_cli',
    'weld_bringup.job_cli',
    'weld_bringup.up_cli',
    'weld_bringup.doctor_cli',
)


class CliError(Exception):
    """A user error on the command line: printed as one line, exit code 2."""


# --- nodes of the package ----------------------------------------------------------

def package_nodes() -> dict[str, str]:
    """Node executables of the package: name -> ``module:function``."""
    nodes = {}
    for entry in metadata.entry_points(group='console_scripts'):
        dist = getattr(entry, 'dist', None)
        if dist is not None and dist.name.replace('-', '_') == DISTRIBUTION and entry.name != 'weld':
            nodes[entry.name] = entry.value
    return dict(sorted(nodes.items()))


def node_command(node: str, node_args: list[str]) -> list[str]:
    """The command line that runs one node of the package in its own process.

    Raises:
        CliError: No such node in the package.
    """
    nodes = package_nodes()
    if node not in nodes:
        raise CliError(f"unknown node {node!r}; the package's nodes are: {', '.join(nodes)}")
    module, _, function = nodes[node].partition(':')
    code = (f'import sys; sys.argv[0] = {node!r}; from {module} import {function}; '
            f'sys.exit({function}())')
    return [sys.executable, '-c', code, *node_args]


def cmd_run(args: argparse.Namespace) -> int:
    """``weld run NODE [--ros-args ...]``: exec the node, as ``ros2 run`` does."""
    command = node_command(args.node, args.node_args)
    sys.stdout.flush()
    os.execv(command[0], command)
    return 0  # not reached


# --- graph introspection -----------------------------------------------------------

class _GraphNode:
    """A short-lived rclpy node for introspection commands."""

    def __init__(self, use_sim_time: bool = False) -> None:
        import rclpy
        from rclpy.parameter import Parameter

        self._rclpy = rclpy
        rclpy.init(args=None)
        self.node = rclpy.create_node(
            f'weld_cli_{os.getpid()}',
            parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])

    def ok(self) -> bool:
        return self._rclpy.ok()

    def spin_once(self, timeout_s: float) -> None:
        self._rclpy.spin_once(self.node, timeout_sec=timeout_s)

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def cmd_node_list(args: argparse.Namespace) -> int:
    """``weld node list``: nodes running in the graph."""
    from weld_bringup.introspection import wait_for_graph

    graph = _GraphNode()
    try:
        wait_for_graph(graph.node, args.spin_time)
        names = sorted(f'{ns.rstrip("/")}/{name}' for name, ns in
                       graph.node.get_node_names_and_namespaces() if name != graph.node.get_name())
    finally:
        graph.close()
    print('\n'.join(names) if names else '(no nodes found)')
    return 0


def cmd_node_executables(_args: argparse.Namespace) -> int:
    """``weld node executables``: the nodes ``weld run`` can start."""
    for name, target in package_nodes().items():
        print(f'{name:22s} {target}')
    return 0


def cmd_topic_list(args: argparse.Namespace) -> int:
    """``weld topic list``: topics with their types."""
    from weld_bringup.introspection import wait_for_graph

    graph = _GraphNode()
    try:
        wait_for_graph(graph.node, args.spin_time)
        topics = sorted(graph.node.get_topic_names_and_types())
    finally:
        graph.close()
    for name, types in topics:
        print(f'{name} [{", ".join(types)}]')
    return 0


def _subscribe(args: argparse.Namespace, callback):
    """Create a graph node subscribed to ``args.topic``; returns (graph, subscription)."""
    from weld_bringup.introspection import (import_message_type, matching_qos, topic_type)

    graph = _GraphNode(use_sim_time=getattr(args, 'use_sim_time', False))
    try:
        discovered = topic_type(graph.node, args.topic, args.timeout)
        message_type = import_message_type(args.type or discovered)
        qos = matching_qos(graph.node, args.topic)
        graph.node.create_subscription(message_type, args.topic, callback, qos)
    except BaseException:
        graph.close()
        raise
    return graph


def cmd_topic_echo(args: argparse.Namespace) -> int:
    """``weld topic echo TOPIC [--once]``: print messages as YAML."""
    from weld_bringup.introspection import message_to_yaml

    received = []

    def on_message(message) -> None:
        received.append(1)
        print(message_to_yaml(message), '---', sep='\n', flush=True)

    graph = _subscribe(args, on_message)
    try:
        while graph.ok():
            graph.spin_once(0.1)
            if received and (args.once or (args.count and len(received) >= args.count)):
                break
    except KeyboardInterrupt:
        pass
    finally:
        graph.close()
    return 0


def cmd_topic_hz(args: argparse.Namespace) -> int:
    """``weld topic hz TOPIC``: receive rate, printed every second."""
    from weld_bringup.introspection import RateMeter

    meter = RateMeter(window=args.window)
    graph = None

    def on_message(_message) -> None:
        if args.use_sim_time:
            meter.add(graph.node.get_clock().now().nanoseconds * 1e-9)
        else:
            meter.add(time.monotonic())

    graph = _subscribe(args, on_message)
    start = time.monotonic()
    next_print = start + 1.0
    stats = None
    try:
        while graph.ok():
            graph.spin_once(0.05)
            now = time.monotonic()
            if now >= next_print:
                next_print += 1.0
                stats = meter.statistics()
                if stats is not None and not args.json:
                    print(f'average rate: {stats.rate_hz:.3f}\n'
                          f'\tmin: {stats.min_period_s:.4f}s max: {stats.max_period_s:.4f}s '
                          f'std dev: {stats.std_period_s:.5f}s window: {stats.window}',
                          flush=True)
            if args.duration and now - start >= args.duration:
                break
    except KeyboardInterrupt:
        pass
    finally:
        graph.close()
    stats = meter.statistics()
    if args.json:
        print(json.dumps(None if stats is None else {
            'topic': args.topic, 'rate_hz': stats.rate_hz, 'min_period_s': stats.min_period_s,
            'max_period_s': stats.max_period_s, 'std_period_s': stats.std_period_s,
            'window': stats.window}))
    elif stats is None:
        print(f'no messages received on {args.topic}', file=sys.stderr)
        return 1
    return 0


# --- parser ------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """The ``weld`` argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog='weld', description='Sensor-driven multi-pass robotic welding cell: nodes, '
                                 'graph tools, calibration, measurement, planning, jobs.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)

    run = sub.add_parser('run', help='run a node of the package (as ros2 run weld_automation NODE)')
    run.add_argument('node', help='node executable, e.g. rsi_bridge')
    run.add_argument('node_args', nargs=argparse.REMAINDER,
                     help='arguments for the node, e.g. --ros-args -p fast_mode:=true')
    run.set_defaults(func=cmd_run)

    node = sub.add_parser('node', help='nodes: list running ones, or the executables')
    node_sub = node.add_subparsers(dest='node_command', metavar='ACTION', required=True)
    node_list = node_sub.add_parser('list', help='nodes running in the graph')
    node_list.add_argument('--spin-time', type=float, default=3.0,
                           help='seconds of discovery before listing (default 3)')
    node_list.set_defaults(func=cmd_node_list)
    node_sub.add_parser('executables', help='the nodes weld run can start').set_defaults(
        func=cmd_node_executables)

    topic = sub.add_parser('topic', help='topics: list, echo, hz')
    topic_sub = topic.add_subparsers(dest='topic_command', metavar='ACTION', required=True)
    topic_list = topic_sub.add_parser('list', help='topics with their types')
    topic_list.add_argument('--spin-time', type=float, default=3.0,
                            help='seconds of discovery before listing (default 3)')
    topic_list.set_defaults(func=cmd_topic_list)
    for name, func, text in (('echo', cmd_topic_echo, 'print messages of a topic'),
                             ('hz', cmd_topic_hz, 'receive rate of a topic')):
        p = topic_sub.add_parser(name, help=text)
        p.add_argument('topic', help='topic name, e.g. /rsi/tcp_pose')
        p.add_argument('type', nargs='?', default=None,
                       help='message type (default: discovered), e.g. std_msgs/msg/String')
        p.add_argument('--timeout', type=float, default=5.0,
                       help='seconds to wait for the topic to appear (default 5)')
        p.set_defaults(func=func)
        if name == 'echo':
            p.add_argument('--once', action='store_true', help='print one message and exit')
            p.add_argument('--count', type=int, default=0, help='exit after N messages')
        else:
            p.add_argument('--window', type=int, default=10000,
                           help='periods in the statistics window')
            p.add_argument('--duration', type=float, default=0.0,
                           help='exit after this many seconds (default: run until Ctrl-C)')
            p.add_argument('--use-sim-time', action='store_true',
                           help='measure in sim time (/clock)')
            p.add_argument('--json', action='store_true', help='print the final figures as JSON')

    for module_name in PLUGIN_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name is not None and module_name.startswith(error.name):
                continue  # that package has no CLI yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``weld`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        return 0  # output piped into head & co.
    except CliError as error:
        print(f'weld: error: {error}', file=sys.stderr)
        return 2
    except Exception as error:  # noqa: BLE001 - user-facing boundary
        from weld_core.errors import WeldError
        if isinstance(error, WeldError):
            print(f'weld: error: {error}', file=sys.stderr)
            return 2
        raise


if __name__ == '__main__':
    sys.exit(main())
