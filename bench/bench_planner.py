"""Planner speed: planning time per paper joint, and re-planning after each pass.

Prints JSON. Run: .venv/bin/python bench/bench_planner.py [--repeats N]
"""

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from weld_core.groove import VGroove  # noqa: E402
from weld_scheduler.planner import PAPER_WEIGHTS, plan_schedule, replan  # noqa: E402
from weld_scheduler.wps import load_procedure  # noqa: E402

JOINTS = {'joint_1': (VGroove(15.28, 87.60, 2.09, 1.80, 300.0), 14, 3.78),
          'joint_2': (VGroove(15.10, 86.81, 2.10, 1.57, 300.0), 14, 3.35),
          'joint_3': (VGroove(9.87, 91.60, 2.22, 2.06, 300.0), 7, 3.34)}


def timed(fn, repeats):
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        samples.append((time.perf_counter() - start) * 1000.0)
    return result, samples


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--repeats', type=int, default=20)
    args = parser.parse_args()
    procedure = load_procedure(Path(__file__).resolve().parents[1] / 'config' / 'wps'
                               / 'paper_table_3_8.yaml')
    out = {'machine': platform.node(), 'python': platform.python_version(),
           'repeats': args.repeats, 'joints': {}}
    for name, (groove, paper_passes, paper_root_offset) in JOINTS.items():
        schedule, plan_ms = timed(lambda: plan_schedule(groove, procedure, PAPER_WEIGHTS),
                                  args.repeats)
        replan_ms = []
        for done in range(1, len(schedule.passes)):
            _, samples = timed(lambda: replan(schedule, procedure, completed_passes=done),
                               max(args.repeats // 4, 3))
            replan_ms.append(statistics.median(samples))
        out['joints'][name] = {
            'passes': len(schedule.passes), 'paper_passes': paper_passes,
            'layers': len(schedule.layers),
            'root_offset_mm': round(schedule.layers[0].top_z_mm - groove.root_face_mm, 3),
            'paper_root_offset_mm': paper_root_offset,
            'candidates': schedule.candidates_evaluated,
            'plan_ms_median': round(statistics.median(plan_ms), 2),
            'plan_ms_max': round(max(plan_ms), 2),
            'replan_ms_median_per_pass': [round(v, 2) for v in replan_ms],
            'replan_ms_max': round(max(replan_ms), 2) if replan_ms else None,
        }
    print(json.dumps(out, indent=2))


if __name__ == '__main__':
    main()
