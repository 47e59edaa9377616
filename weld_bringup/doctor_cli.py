"""``weld doctor [GRAPH]``: check a cell before a job and say what is wrong.

Reads the graph description (``sim``, ``cell`` or a YAML file, as ``weld up``),
then, over DDS on this machine's ROS domain: which of its nodes run, their
parameters (each node's parameter service: the values it really runs with),
every topic they publish measured for ``--duration`` seconds against the rate
those parameters imply, the RSI link from ``/rsi/state``; and the calibration
files the nodes read. Prints a table (or ``--json``); exit code 0 when all is
well, 1 when a check failed, 2 on bad usage. Read-only: it calls no service
that changes anything and commands no motion; ``--probe-rsi`` plays the
robot's side of RSI for a few datagrams when no bridge is in the ROS graph.

The checks themselves are in :mod:`weld_bringup.doctor` (pure).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from weld_bringup import doctor as dr
from weld_bringup.graph import GraphSpec, apply_overrides, find_graph, load_graph, parse_override


@dataclass
class LiveFacts:
    """What the live part found (filled by :func:`gather_live`).

    Attributes:
        running: Fully qualified names of the nodes seen.
        parameters: Per node name, the parameter values it answered with.
        observations: Per topic, what was received.
        rsi_samples: RobotState samples of the bridge, in arrival order.
        window_s: Length of the measurement, s.
    """

    running: set[str] = field(default_factory=set)
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    observations: dict[str, dr.TopicObservation] = field(default_factory=dict)
    rsi_samples: list[dr.RsiSample] = field(default_factory=list)
    window_s: float = 0.0


def _node_names(node) -> set[str]:
    return {f'{ns.rstrip("/")}/{name}' for name, ns in node.get_node_names_and_namespaces()}


def _spin_until(executor, predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def _fetch_parameters(node, executor, graph: GraphSpec, running: set[str],
                      timeout_s: float) -> dict[str, dict[str, Any]]:
    """Ask every running node for the parameters the checks need (rcl_interfaces GetParameters)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    needed = dr.parameters_needed(graph)
    pending = {}
    for spec in graph.nodes:
        if spec.name in needed and spec.fqn in running:
            client = node.create_client(GetParameters, f'{spec.fqn}/get_parameters')
            pending[spec.name] = (client, needed[spec.name], None)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for name, (client, names, future) in list(pending.items()):
            if future is None and client.service_is_ready():
                pending[name] = (client, names,
                                 client.call_async(GetParameters.Request(names=list(names))))
        if all(f is not None and f.done() for _, _, f in pending.values()):
            break
        executor.spin_once(timeout_sec=0.05)
    values: dict[str, dict[str, Any]] = {}
    for name, (client, names, future) in pending.items():
        if future is not None and future.done() and future.result() is not None:
            answer = {}
            for key, value in zip(names, future.result().values):
                python = parameter_value_to_python(value)
                if python is not None:      # PARAMETER_NOT_SET: not declared by that node
                    answer[key] = python
            values[name] = answer
        node.destroy_client(client)
    return values


def gather_live(graph: GraphSpec, duration_s: float = 3.0, discovery_s: float = 5.0,
                table: Sequence[dr.TopicExpectation] = ()) -> tuple[LiveFacts, list]:
    """Discover the graph, read the nodes' parameters and measure the topics.

    Uses an rclpy context of its own on this process's ROS domain, with the
    graph's ``use_sim_time`` (so graph-time rates follow ``/clock``).

    Args:
        graph: The graph description (after overrides).
        duration_s: Measurement window, wall-clock s.
        discovery_s: Longest wait for the graph's nodes to appear, and again for
            the probe's subscriptions to match their publishers, s.
        table: Rate-table entries (override the derived expectations).

    Returns:
        The facts, and the topic expectations they were measured against.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from weld_bringup.introspection import import_message_type, matching_qos

    use_sim_time = bool(graph.parameters.get('use_sim_time', False))
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(
        f'weld_doctor_{os.getpid()}', context=context, enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    facts = LiveFacts()
    try:
        wanted = {spec.fqn for spec in graph.nodes}
        _spin_until(executor, lambda: wanted <= _node_names(node), discovery_s)
        executor.spin_once(timeout_sec=0.5)   # a moment for their topics and services
        facts.running = _node_names(node) & wanted
        facts.parameters = _fetch_parameters(node, executor, graph, facts.running, 5.0)
        merged = _merged_parameters(graph, facts.parameters)
        expectations = dr.expected_topics(graph, merged, table)
        bridge_state = _bridge_state_topic(graph)
        counts: dict[str, int] = {}
        subscriptions = []
        types = dict(node.get_topic_names_and_types())
        topics = {e.topic for e in expectations}
        if bridge_state:
            topics.add(bridge_state)
        for topic in sorted(topics):
            if topic not in types or not node.get_publishers_info_by_topic(topic):
                continue
            try:
                message_type = import_message_type(types[topic][0])
            except Exception:  # noqa: BLE001 - a type not installed here: judged silent
                continue
            counts[topic] = 0

            def on_message(message, topic=topic) -> None:
                if measuring[0]:
                    counts[topic] += 1
                    if topic == bridge_state:
                        facts.rsi_samples.append(_rsi_sample(message))
            subscriptions.append((topic, node.create_subscription(
                message_type, topic, on_message, matching_qos(node, topic, depth=1000))))
        # Until every subscription has matched the publishers the graph shows
        # (on a loaded machine that can take seconds; latched messages arrive
        # then, and count), at most the discovery time but never less than the
        # fixed 0.5 s this wait was before; then the window, timed on both clocks.
        measuring = [True]
        _spin_until(executor, lambda: all(
            subscription.get_publisher_count() >= node.count_publishers(topic)
            for topic, subscription in subscriptions), max(discovery_s, 0.5))
        executor.spin_once(timeout_sec=0.1)
        latched = dict(counts)
        for topic in counts:
            counts[topic] = 0
        start_wall, start_ros = time.monotonic(), node.get_clock().now().nanoseconds
        _spin_until(executor, lambda: False, duration_s)
        measuring[0] = False
        facts.window_s = time.monotonic() - start_wall
        ros_span_s = (node.get_clock().now().nanoseconds - start_ros) * 1e-9 \
            if start_ros > 0 else 0.0
        for topic in topics:
            count = counts.get(topic, 0)
            facts.observations[topic] = dr.TopicObservation(
                topic, node.count_publishers(topic), count + latched.get(topic, 0),
                count / ros_span_s if ros_span_s > 0 else None,
                count / facts.window_s, facts.window_s, use_sim_time)
        return facts, expectations
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _bridge_state_topic(graph: GraphSpec) -> str | None:
    bridge = next((n for n in graph.nodes if n.executable == 'rsi_bridge'), None)
    return dict(bridge.remappings).get('/rsi/state', '/rsi/state') if bridge else None


def _rsi_sample(message) -> dr.RsiSample:
    """A RobotState message as the pure sample (the one message conversion here)."""
    return dr.RsiSample(ipoc=int(message.ipoc), robot_delay=int(message.robot_delay),
                        late_replies=int(message.late_replies),
                        malformed_packets=int(message.malformed_packets),
                        foreign_packets=int(message.foreign_packets),
                        connected=bool(message.connected), rsi_active=bool(message.rsi_active),
                        fault=str(message.fault))


def _merged_parameters(graph: GraphSpec, live: Mapping[str, Mapping[str, Any]]
                       ) -> dict[str, dict[str, Any]]:
    """The description's parameters with the live answers on top."""
    merged = dr.described_parameters(graph)
    for name, values in live.items():
        merged.setdefault(name, {}).update(values)
    return merged


def run_doctor(graph: GraphSpec, args: argparse.Namespace) -> dr.Report:
    """All checks of one ``weld doctor`` run."""
    table = dr.load_rates_table(args.rates) if args.rates else []
    limits = dr.CalibrationLimits(mount_distance_mm=(args.min_mount_mm, args.max_mount_mm))
    checks: list[dr.Check] = []
    if args.offline:
        facts, expectations = LiveFacts(), []
    else:
        facts, expectations = gather_live(graph, args.duration, args.discovery, table)
        checks += dr.check_nodes(graph, facts.running)
        for expectation in expectations:
            observation = facts.observations[expectation.topic]
            checks.append(dr.check_topic(expectation, observation, args.min_rate_fraction))
    parameters = _merged_parameters(graph, facts.parameters)
    files = dr.calibration_files(graph, parameters)
    checks += dr.check_calibration_files(files, parameters, graph, limits, args.controller_config)
    checks += _rsi_checks(graph, args, facts, parameters)
    return dr.Report(graph.name, tuple(checks))


def _rsi_checks(graph: GraphSpec, args: argparse.Namespace, facts: LiveFacts,
                parameters: Mapping[str, Mapping[str, Any]]) -> list[dr.Check]:
    bridge = next((n for n in graph.nodes if n.executable == 'rsi_bridge'), None)
    if bridge is None and not args.probe_rsi:
        return []
    values = parameters.get(bridge.name, {}) if bridge else {}
    bridge_running = bridge is not None and bridge.fqn in facts.running
    state_topic = _bridge_state_topic(graph)
    publishers = facts.observations.get(state_topic) if state_topic else None
    if args.probe_rsi:
        if bridge_running or (publishers is not None and publishers.publishers):
            return [_link_check(values, facts, args.max_late_fraction),
                    dr.Check('rsi', 'RSI probe', dr.SKIP,
                             'a bridge is running: probing would disturb its link; its '
                             'RobotState is checked instead')]
        config = values.get('rsi_config') or str(dr.config_root(graph.source) /
                                                 dr.DEFAULT_FILES['rsi_config']
                                                 if graph.source else '')
        port = args.rsi_port or _listen_port(values, config)
        if port is None:
            return [dr.Check('rsi', 'RSI probe', dr.FAIL, f'no port to probe ({config} unreadable)',
                             'give --rsi-port or fix rsi_bridge.rsi_config')]
        return [dr.probe_rsi(args.rsi_host, port, config)]
    if args.offline:
        return []
    return [_link_check(values, facts, args.max_late_fraction)]


def _link_check(values: Mapping[str, Any], facts: LiveFacts,
                max_late_fraction: float) -> dr.Check:
    port = _listen_port(values, values.get('rsi_config'))
    return dr.check_rsi_link(facts.rsi_samples, facts.window_s,
                             float(values.get('cycle_ms') or 4), max_late_fraction, port=port)


def _listen_port(values: Mapping[str, Any], config: str | None) -> int | None:
    port = values.get('port')
    if isinstance(port, int) and port > 0:
        return port
    if not config:
        return None
    from weld_core.errors import WeldError
    from weld_rsi_bridge.protocol import load_rsi_config
    try:
        return load_rsi_config(config).port
    except WeldError:
        return None


def cmd_doctor(args: argparse.Namespace) -> int:
    """``weld doctor``: print the checks; 0 all well, 1 a check failed, 2 bad usage."""
    from weld_bringup.cli import package_nodes
    from weld_bringup.up_cli import graph_folders
    from weld_core.errors import WeldError

    try:
        if args.duration <= 0 or args.discovery < 0 or not 0 < args.min_rate_fraction <= 1:
            raise dr.DoctorError('--duration must be > 0, --discovery >= 0 and '
                                 '--min-rate-fraction in (0, 1]')
        if args.graph_name and args.graph_file and args.graph_name != args.graph_file:
            raise dr.DoctorError(f'two graphs given: {args.graph_name} and --graph '
                                 f'{args.graph_file}')
        path = find_graph(args.graph_file or args.graph_name or 'sim', graph_folders())
        overrides = {}
        for text in args.param or []:
            node, name, value = parse_override(text)
            overrides[f'{node}.{name}' if node else name] = value
        graph = apply_overrides(load_graph(path, executables=set(package_nodes())), overrides,
                                args.skip or ())
        if args.probe_rsi and args.offline:
            raise dr.DoctorError('--probe-rsi looks at the ROS graph first (it must not probe a '
                                 'running bridge): drop --offline')
        if args.rates:
            dr.load_rates_table(args.rates)      # bad usage before any waiting
        report = run_doctor(graph, args)
    except WeldError as error:
        print(f'weld doctor: error: {error}', file=sys.stderr)
        return 2
    print(dr.report_json(report) if args.json else dr.format_table(report), flush=True)
    return report.exit_code


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``weld doctor``."""
    p = subparsers.add_parser(
        'doctor', help='check a cell before a job: nodes up, topic rates, calibration '
                       'files, RSI link (exit 0 ok, 1 problems, 2 bad usage)',
        description='Checks the graph described by GRAPH against what runs: every node up, '
                    'topics alive at the rates their parameters imply, the calibration files '
                    'the nodes read, and the RSI link. Read-only: commands no motion.')
    p.add_argument('graph_name', nargs='?', metavar='GRAPH',
                   help='graph name (sim, cell) or a graph YAML file (default sim)')
    p.add_argument('--graph', dest='graph_file', metavar='FILE', help='the same, as an option')
    p.add_argument('-p', '--param', action='append', metavar='[NODE.]NAME:=VALUE',
                   help='a parameter override given to weld up (repeatable)')
    p.add_argument('--skip', action='append', metavar='NODE',
                   help='a node not started on purpose (as weld up --skip)')
    p.add_argument('--duration', type=float, default=3.0,
                   help='seconds of topic measurement (default 3)')
    p.add_argument('--discovery', type=float, default=5.0,
                   help='longest wait for the graph\'s nodes to appear, and for the '
                        'probe\'s subscriptions to match their publishers, s (default 5)')
    p.add_argument('--rates', metavar='FILE',
                   help='YAML table of expected rates, e.g. for device drivers outside the '
                        'graph: "rates: {/camera/image_raw: 10.0, /robot_description: latched}"')
    p.add_argument('--min-rate-fraction', type=float, default=0.8,
                   help='below this fraction of its expected rate a topic is slow (default 0.8)')
    p.add_argument('--max-late-fraction', type=float, default=0.01,
                   help='share of RSI cycles answered late that fails the link (default 0.01)')
    p.add_argument('--controller-config', metavar='FILE',
                   help="a copy of the controller's RSI_EthernetConfig.xml, to compare its PORT")
    p.add_argument('--min-mount-mm', type=float, default=20.0,
                   help='closest plausible distance of a torch-mounted device to the TCP, mm')
    p.add_argument('--max-mount-mm', type=float, default=1000.0,
                   help='farthest plausible distance of a torch-mounted device to the TCP, mm')
    p.add_argument('--probe-rsi', action='store_true',
                   help='when no bridge is in the ROS graph: send a few <Rob> datagrams to the '
                        'RSI port and check well-formed <Sen> answers (no motion)')
    p.add_argument('--rsi-host', default='127.0.0.1', help='where the bridge runs (probe)')
    p.add_argument('--rsi-port', type=int, default=0,
                   help='port to probe (default: the bridge\'s port or its config\'s PORT)')
    p.add_argument('--offline', action='store_true',
                   help='check only the description and the calibration files (no DDS)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.set_defaults(func=cmd_doctor)
