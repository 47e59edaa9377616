"""``weld plan``: plan a multi-pass schedule from a GROOVE.yaml and a WPS, print and save it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from weld_core.errors import WeldError
from weld_scheduler.planner import PAPER_WEIGHTS, CostWeights, plan_schedule
from weld_scheduler.schedule_io import (format_table, load_groove, schedule_to_dict,
                                        write_schedule_files)
from weld_scheduler.wps import load_procedure, resolve_procedure_path

DEFAULT_WPS = 'config/wps/paper_table_3_8.yaml'


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` subcommand.

    Args:
        subparsers: The ``weld`` CLI's subparsers.
    """
    parser = subparsers.add_parser(
        'plan', help='plan a multi-pass welding schedule for a V-groove',
        description='Plan the layers and passes of a V-groove from GROOVE.yaml '
                    '(thickness_mm, groove_angle_deg, root_gap_mm, root_face_mm, length_mm) '
                    'and a welding procedure; print the schedule, write CSV, YAML and a PNG '
                    'cross-section.')
    parser.add_argument('groove', help='GROOVE.yaml')
    parser.add_argument('--wps', default=DEFAULT_WPS,
                        help=f'welding procedure YAML (default {DEFAULT_WPS})')
    parser.add_argument('--out', default=None,
                        help='folder for schedule.csv, schedule.yaml and schedule.png')
    parser.add_argument('--json', action='store_true', help='print the schedule as JSON')
    parser.add_argument('--weights', default=None,
                        help='cost weights passes,consumable,time summing to 1 '
                             '(default 0.8,0.05,0.15, the paper\'s)')
    parser.add_argument('--completed-passes', type=int, default=0,
                        help='passes already welded (re-planning)')
    parser.add_argument('--fill-height', type=float, default=None,
                        help='measured fill above the root face after the welded passes, mm')
    parser.set_defaults(func=handle_plan)


def handle_plan(args: argparse.Namespace) -> int:
    """Run ``weld plan``; returns the exit code (0 ok, 2 bad input, 3 refused schedule)."""
    from weld_scheduler.errors import ProcedureLimitError, ScheduleError
    try:
        weights = PAPER_WEIGHTS if args.weights is None else CostWeights.parse(args.weights)
        groove = load_groove(args.groove)
        procedure = load_procedure(resolve_procedure_path(args.wps))
        schedule = plan_schedule(groove, procedure, weights,
                                 fill_height_mm=args.fill_height,
                                 completed_passes=args.completed_passes)
    except (ProcedureLimitError, ScheduleError) as exc:
        print(f'weld plan: schedule refused: {exc}', file=sys.stderr)
        return 3
    except WeldError as exc:
        print(f'weld plan: {exc}', file=sys.stderr)
        return 2
    written = []
    if args.out is not None:
        try:
            from weld_scheduler.plotting import draw_cross_section
            csv_path, yaml_path = write_schedule_files(schedule, args.out)
            png_path = draw_cross_section(schedule, Path(args.out) / 'schedule.png',
                                          title=f'{Path(args.groove).stem}: '
                                                f'{len(schedule.passes)} passes')
            written = [csv_path, yaml_path, png_path]
        except OSError as exc:
            print(f'weld plan: cannot write to {args.out!r}: {exc}', file=sys.stderr)
            return 2
    if args.json:
        data = schedule_to_dict(schedule)
        data['files'] = [str(p) for p in written]
        print(json.dumps(data, indent=2))
    else:
        print(f'{procedure.name} on {args.groove}')
        print(format_table(schedule))
        for path in written:
            print(f'wrote {path}')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m weld_scheduler.cli GROOVE.yaml ...``."""
    parser = argparse.ArgumentParser(prog='weld')
    register(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(['plan', *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
