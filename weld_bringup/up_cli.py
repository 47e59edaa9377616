"""``weld up GRAPH``: bring up a graph from its YAML description, supervised.

``weld up sim`` starts ``config/graphs/sim.yaml`` (the simulated cell),
``weld up cell`` the real devices' graph; any path to a graph file works too.
Ctrl-C stops every node cleanly.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from weld_bringup.graph import GraphError, find_graph, parse_override
from weld_bringup.supervisor import Supervisor, SupervisorError


def graph_folders() -> list[Path]:
    """Where graph names are looked up: the source tree's config, then the install's."""
    here = Path(__file__).resolve().parent.parent / 'config' / 'graphs'
    folders = [here]
    try:
        from ament_index_python.packages import get_package_share_directory
        folders.append(Path(get_package_share_directory('weld_automation')) / 'config' / 'graphs')
    except Exception:  # noqa: BLE001 - not installed through ament: source tree only
        pass
    folders.append(Path(sys.prefix) / 'share' / 'weld_automation' / 'config' / 'graphs')
    return [f for f in dict.fromkeys(folders) if f.is_dir()]


def cmd_up(args: argparse.Namespace) -> int:
    """Start the graph and supervise it until Ctrl-C or a required node's exit."""
    try:
        path = find_graph(args.graph, graph_folders())
        overrides = {}
        for text in args.param or []:
            node, name, value = parse_override(text)
            overrides[f'{node}.{name}' if node else name] = value
        supervisor = Supervisor(path, overrides=overrides, log_dir=args.log_dir,
                                skip=args.skip or (), stop_timeout_s=args.stop_timeout)
    except (GraphError, SupervisorError) as error:
        print(f'weld up: error: {error}', file=sys.stderr)
        return 2
    if args.dry_run:
        for name, command in supervisor.commands().items():
            print(f'{name}: {shlex.join(command)}')
        return 0
    print(f'[weld up] graph {supervisor.graph.name} from {path}; logs in {supervisor.log_dir}',
          flush=True)
    return supervisor.run(ready_timeout_s=args.ready_timeout)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``weld up``."""
    up = subparsers.add_parser('up', help='bring up a graph (sim, cell or a YAML file), '
                                          'supervised; Ctrl-C stops it')
    up.add_argument('graph', help='graph name (sim, cell) or a graph YAML file')
    up.add_argument('-p', '--param', action='append', metavar='[NODE.]NAME:=VALUE',
                    help='override a parameter of one node or of every node (repeatable)')
    up.add_argument('--skip', action='append', metavar='NODE', help='do not start this node')
    up.add_argument('--log-dir', help='folder for the nodes\' logs (default: a temp folder)')
    up.add_argument('--ready-timeout', type=float, default=60.0,
                    help='seconds to wait for the graph\'s ready list (0: do not wait)')
    up.add_argument('--stop-timeout', type=float, default=10.0,
                    help='seconds between SIGINT and SIGTERM when stopping')
    up.add_argument('--dry-run', action='store_true', help='print the node commands and exit')
    up.set_defaults(func=cmd_up)
