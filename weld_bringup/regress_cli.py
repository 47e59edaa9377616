"""``weld regress record|check|update``: the bag replay regression of ``bags/``.

* ``record [--only NAME...]``: record the bags again from the simulated graph
  and write their expected files (minutes: the short job is a whole job);
* ``check [--only NAME...] [-p NODE_PARAM:=VALUE]``: replay every bag into the
  real nodes and compare with the expected files; exit 1 on a difference;
* ``update [--only NAME...]``: replay and rewrite the ``expected`` sections
  (tolerances, inputs and the recording's notes are kept), printing what
  moved, so that ``git diff bags/`` shows an intended change.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from weld_bringup.bag import BagError
from weld_bringup.regress import (BAG_NAMES, BAGS_DIR, RegressError, bag_path, compare,
                                  expected_path, load_expected, write_expected)


def _names(args: argparse.Namespace) -> list[str]:
    names = args.only or list(BAG_NAMES)
    unknown = [n for n in names if n not in BAG_NAMES]
    if unknown:
        raise RegressError(f'unknown bag(s) {", ".join(unknown)} (known: {", ".join(BAG_NAMES)})')
    return names


def _parameters(texts: list[str] | None) -> dict:
    import yaml
    out = {}
    for text in texts or []:
        if ':=' not in text:
            raise RegressError(f'-p {text!r}: expected NAME:=VALUE')
        name, value = text.split(':=', 1)
        out[name.strip()] = yaml.safe_load(value)
    return out


def check(name: str, bags_dir: Path = BAGS_DIR, parameters: dict | None = None):
    """Replay one bag and compare it with its expected file.

    Returns:
        (the :class:`~weld_bringup.regress.Comparison`, the replay's outputs).

    Raises:
        RegressError, BagError: The replay could not run.
    """
    from weld_bringup.replay import run_replay

    spec = load_expected(expected_path(name, bags_dir))
    actual = run_replay(spec['kind'], bag_path(name, bags_dir), spec['inputs'], parameters)
    return compare(name, spec['expected'], actual, spec['tolerances']), actual


def cmd_check(args: argparse.Namespace) -> int:
    """``weld regress check``: exit 0 when every replay is within tolerance."""
    failed = 0
    try:
        parameters = _parameters(args.param)
        for name in _names(args):
            comparison, _ = check(name, Path(args.bags_dir), parameters)
            print(comparison.report(), flush=True)
            failed += not comparison.ok
    except (RegressError, BagError) as error:
        print(f'weld regress check: error: {error}', file=sys.stderr)
        return 2
    return 1 if failed else 0


def cmd_update(args: argparse.Namespace) -> int:
    """``weld regress update``: accept the replays' current outputs as expected."""
    from weld_bringup.replay import run_replay

    try:
        for name in _names(args):
            path = expected_path(name, Path(args.bags_dir))
            spec = load_expected(path)
            actual = run_replay(spec['kind'], bag_path(name, Path(args.bags_dir)),
                                spec['inputs'])
            comparison = compare(name, spec['expected'], actual, spec['tolerances'])
            spec['expected'] = actual
            write_expected(path, spec)
            print(f'{path}: updated; before the update: {comparison.report()}', flush=True)
    except (RegressError, BagError) as error:
        print(f'weld regress update: error: {error}', file=sys.stderr)
        return 2
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    """``weld regress record``: record the bags again and write their expected files."""
    from weld_bringup.regress_record import record

    try:
        for name in _names(args):
            data = record(name, Path(args.bags_dir), job_run=args.from_run)
            print(f'{bag_path(name, Path(args.bags_dir))}: recorded; expected outputs in '
                  f'{expected_path(name, Path(args.bags_dir))}', flush=True)
            if not data['expected'].get('success', True):
                print(f'weld regress record: warning: the replay of {name} failed: '
                      f'{data["expected"].get("message")}', file=sys.stderr)
    except (RegressError, BagError) as error:
        print(f'weld regress record: error: {error}', file=sys.stderr)
        return 2
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``weld regress`` with ``record``, ``check`` and ``update``."""
    regress = subparsers.add_parser('regress', help='bag replay regression of bags/',
                                    description=__doc__.split('\n\n')[1],
                                    formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = regress.add_subparsers(dest='regress_command', metavar='ACTION', required=True)
    for action, func, text in (
            ('record', cmd_record, 'record the bags again from the simulated graph'),
            ('check', cmd_check, 'replay the bags into the nodes and compare'),
            ('update', cmd_update, 'accept the replays\' outputs as the expected ones')):
        parser = sub.add_parser(action, help=text)
        parser.add_argument('--only', nargs='+', metavar='NAME',
                            help=f'only these bags ({", ".join(BAG_NAMES)})')
        parser.add_argument('--bags-dir', default=str(BAGS_DIR),
                            help='folder of the bags (default: the repository\'s bags/)')
        if action == 'record':
            parser.add_argument('--from-run', metavar='RUN_DIR', type=Path,
                                help='short_job: take the bag of this finished short-joint run '
                                     '(weld demo --scene config/scenes/short_joint.yaml) instead '
                                     'of running the job again')
        if action == 'check':
            parser.add_argument('-p', '--param', action='append', metavar='NAME:=VALUE',
                                help='a parameter of the replayed node (try a change)')
        parser.set_defaults(func=func)
