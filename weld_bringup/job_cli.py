"""``weld demo`` (the main job on the simulated cell), ``weld job run`` (a job on a graph that
is up) and ``weld report`` (from a run's bag)."""

from __future__ import annotations

import argparse
from pathlib import Path

from weld_bringup.demo import CONFIG_DIR, DemoOptions, run_job, write_outputs


def _override(text: str) -> tuple[str, object]:
    import yaml

    name, sep, value = text.partition(':=')
    if not sep or not name:
        raise argparse.ArgumentTypeError(f'{text!r}: expected NODE.PARAM:=VALUE or PARAM:=VALUE')
    return name, yaml.safe_load(value)


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the whole simulated job and write runs/<stamp>/."""
    options = DemoOptions(graph=Path(args.graph), scene_file=Path(args.scene),
                          runs_dir=Path(args.runs_dir), procedure_file=Path(args.wps),
                          first_joint=args.first_joint, job_timeout_s=args.timeout,
                          overrides=tuple(args.param), echo_nodes=args.echo_nodes)
    for path, what in ((options.graph, 'graph'), (options.scene_file, 'scene'),
                       (options.procedure_file, 'procedure')):
        if not path.is_file():
            print(f'weld demo: error: {what} file {path} does not exist')
            return 2
    code, _ = run_job(options, say=lambda text: print(text, flush=True))
    return code


def cmd_job_run(args: argparse.Namespace) -> int:
    """Send a job to the sequencer of the graph that is up, print its progress, wait for its end."""
    from weld_bringup.job_client import start_job
    from weld_core.node_runner import client_node
    from weld_interfaces.action import RunJob

    if args.wps and not Path(args.wps).is_file():
        print(f'weld job run: error: procedure file {args.wps} does not exist')
        return 2
    with client_node('weld_job') as node:
        goal = RunJob.Goal(first_joint=args.first_joint, resume=args.resume,
                           procedure_file=args.wps or '')
        job = start_job(node, goal, print, server_timeout_s=args.server_timeout)
        if job is None:
            print('weld job run: error: no sequencer serves /sequencer/run_job (is the graph '
                  'up? weld up sim | cell)')
            return 2
        try:
            if not job.done.wait(args.timeout):
                print(f'weld job run: the job did not end within {args.timeout:.0f} s')
                job.cancel(print)
        except KeyboardInterrupt:
            job.cancel(print)
    if job.result is None:
        print(f'weld job run: {job.error or "no result"}')
        return 1
    print(f'weld job run: {job.result.message}')
    return 0 if job.result.success else 1


def cmd_report(args: argparse.Namespace) -> int:
    """Re-make schedules, report and summary of a run folder from its bag."""
    run_dir = Path(args.run_dir)
    if not (run_dir / 'bag').is_dir():
        print(f'weld report: error: {run_dir} has no bag/ folder')
        return 2
    options = DemoOptions(procedure_file=Path(args.wps))
    return write_outputs(run_dir, options, None, say=print)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demo`` and ``report`` to the weld command."""
    demo = subparsers.add_parser(
        'demo', help='the main job: the simulated cell welds the paper\'s three joints, '
                     'with bag, schedules and report in runs/<stamp>/')
    demo.add_argument('--scene', default=str(CONFIG_DIR / 'scenes' / 'paper_three_joints.yaml'),
                      help='scene of the simulated cell (YAML)')
    demo.add_argument('--graph', default=str(CONFIG_DIR / 'graphs' / 'sim.yaml'),
                      help='graph description to bring up')
    demo.add_argument('--wps', default=str(CONFIG_DIR / 'wps' / 'paper_table_3_8.yaml'),
                      help='welding procedure (WPS YAML)')
    demo.add_argument('--runs-dir', default='runs', help='where runs/<stamp>/ is written')
    demo.add_argument('--first-joint', type=int, default=0,
                      help='sequence number to start from (resume a job)')
    demo.add_argument('--timeout', type=float, default=DemoOptions.job_timeout_s,
                      help='wall-time limit of the job, s (default %(default).0f)')
    demo.add_argument('-p', '--param', action='append', type=_override, default=[],
                      metavar='NODE.PARAM:=VALUE', help='parameter override (repeatable)')
    demo.add_argument('--echo-nodes', action='store_true',
                      help="print the nodes' output too (default: runs/<stamp>/graph.log)")
    demo.set_defaults(func=cmd_demo)
    job = subparsers.add_parser('job', help='jobs on a graph that is up (weld up sim | cell)')
    job_sub = job.add_subparsers(dest='job_command', required=True)
    run = job_sub.add_parser('run', help='run a job: every joint in view, in sequence order')
    run.add_argument('--first-joint', type=int, default=0,
                     help='sequence number to start from (0: the first in view)')
    run.add_argument('--resume', action='store_true',
                     help='go on with the joint the last job stopped in (or --first-joint): '
                          'finish the interrupted pass, re-scan its fill, re-plan, weld the '
                          'remaining passes')
    run.add_argument('--wps', default='', help="welding procedure (WPS YAML; default: the "
                                               "sequencer's procedure_file)")
    run.add_argument('--timeout', type=float, default=DemoOptions.job_timeout_s,
                     help='wall-time limit of the job, s (default %(default).0f)')
    run.add_argument('--server-timeout', type=float, default=30.0,
                     help='wait this long for the sequencer, s')
    run.set_defaults(func=cmd_job_run)
    report = subparsers.add_parser('report', help='re-make the report of a run from its bag')
    report.add_argument('run_dir', help='a runs/<stamp>/ folder')
    report.add_argument('--wps', default=str(CONFIG_DIR / 'wps' / 'paper_table_3_8.yaml'),
                        help='welding procedure the schedules are re-derived with')
    report.set_defaults(func=cmd_report)
