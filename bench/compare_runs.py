"""Do two runs of the same job agree? The determinism check of the simulated cell.

Compares two ``runs/<stamp>/`` folders of the same scene and parameters (one
idle, one under load, say) within the tolerances the simulator promises:

* the outcome: job state, and per joint success and passes planned / welded;
* every plan the job made (``/planner/schedule`` in the bag, in order): the
  pass count, each pass's layer, place in the layer and parameter set (its
  wire feed), its travel speed within 0.5 % (the planner trims the cap's to
  the area left), and its lateral offset and height within 0.05 mm;
* the measured groove features within 0.01 mm / 0.01 deg;
* the deposited metal (the simulation's truth) within 0.5 %.

Prints JSON (``agree``, the list of ``differences``, what was compared) and
exits 1 when the runs differ.

Usage: python bench/compare_runs.py RUN_A RUN_B
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rclpy.serialization import deserialize_message

from weld_bringup.bag import read_bag
from weld_core.units import MM_PER_M
from weld_interfaces.msg import WeldSchedule

OFFSET_TOLERANCE_MM = 0.05
FEATURE_TOLERANCE_MM = 0.01
FEATURE_TOLERANCE_DEG = 0.01
FILL_TOLERANCE = 0.005          # relative
WIRE_FEED_TOLERANCE_MM_S = 1e-6     # the parameter set's: a table value
TRAVEL_TOLERANCE = 0.005            # relative: the cap's travel speed is trimmed


def plans(run_dir: Path) -> dict[int, list[list[dict]]]:
    """Every plan of the run, per joint, in order: each a list of passes (mm, mm/s)."""
    out: dict[int, list[list[dict]]] = {}
    for message in read_bag(run_dir / 'bag', topics=['/planner/schedule']):
        schedule = deserialize_message(bytes(message.data), WeldSchedule)
        out.setdefault(int(schedule.joint_sequence), []).append([
            {'layer': int(p.layer), 'pass_in_layer': int(p.pass_in_layer),
             'wire_feed_mm_s': p.wire_feed_speed * MM_PER_M,
             'travel_speed_mm_s': p.travel_speed * MM_PER_M,
             'offset_mm': p.lateral_offset * MM_PER_M, 'height_mm': p.height * MM_PER_M}
            for p in schedule.passes])
    return out


def compare(run_a: Path, run_b: Path) -> dict:
    """The differences between two runs beyond the tolerances (see the module docstring)."""
    a = json.loads((run_a / 'summary.json').read_text())
    b = json.loads((run_b / 'summary.json').read_text())
    differences: list[str] = []

    def differ(what: str, value_a, value_b) -> None:
        differences.append(f'{what}: {value_a!r} vs {value_b!r}')

    if a['state'] != b['state']:
        differ('job state', a['state'], b['state'])
    joints_a = {j['sequence']: j for j in a['joints']}
    joints_b = {j['sequence']: j for j in b['joints']}
    if set(joints_a) != set(joints_b):
        differ('joints', sorted(joints_a), sorted(joints_b))
    for sequence in sorted(set(joints_a) & set(joints_b)):
        ja, jb = joints_a[sequence], joints_b[sequence]
        where = f'joint {sequence}'
        for key in ('success', 'passes_planned', 'passes_completed'):
            if ja.get(key) != jb.get(key):
                differ(f'{where} {key}', ja.get(key), jb.get(key))
        for key, value_a in (ja.get('measured') or {}).items():
            value_b = (jb.get('measured') or {}).get(key)
            tolerance = FEATURE_TOLERANCE_DEG if key.endswith('_deg') else FEATURE_TOLERANCE_MM
            if value_b is None or abs(value_a - value_b) > tolerance:
                differ(f'{where} measured {key}', value_a, value_b)
        area_a = (ja.get('fill') or {}).get('deposited_area_mm2')
        area_b = (jb.get('fill') or {}).get('deposited_area_mm2')
        if area_a is not None and area_b is not None and \
                abs(area_a - area_b) > FILL_TOLERANCE * max(abs(area_a), 1e-9):
            differ(f'{where} deposited area mm^2', area_a, area_b)
    plans_a, plans_b = plans(run_a), plans(run_b)
    for sequence in sorted(set(plans_a) | set(plans_b)):
        pa, pb = plans_a.get(sequence, []), plans_b.get(sequence, [])
        if len(pa) != len(pb):
            differ(f'joint {sequence} plans', len(pa), len(pb))
        for k, (plan_a, plan_b) in enumerate(zip(pa, pb), start=1):
            where = f'joint {sequence} plan {k}'
            if len(plan_a) != len(plan_b):
                differ(f'{where} passes', len(plan_a), len(plan_b))
            for i, (pass_a, pass_b) in enumerate(zip(plan_a, plan_b), start=1):
                for key in ('layer', 'pass_in_layer'):
                    if pass_a[key] != pass_b[key]:
                        differ(f'{where} pass {i} {key}', pass_a[key], pass_b[key])
                travel_mm_s = TRAVEL_TOLERANCE * max(abs(pass_a['travel_speed_mm_s']), 1e-9)
                for key, tolerance in (('wire_feed_mm_s', WIRE_FEED_TOLERANCE_MM_S),
                                       ('travel_speed_mm_s', travel_mm_s),
                                       ('offset_mm', OFFSET_TOLERANCE_MM),
                                       ('height_mm', OFFSET_TOLERANCE_MM)):
                    if abs(pass_a[key] - pass_b[key]) > tolerance:
                        differ(f'{where} pass {i} {key}', round(pass_a[key], 4),
                               round(pass_b[key], 4))
    return {'agree': not differences, 'differences': differences,
            'runs': [str(run_a), str(run_b)],
            'wall_time_s': [a.get('wall_time_s'), b.get('wall_time_s')],
            'sim_time_s': [a.get('sim_time_s'), b.get('sim_time_s')],
            'plans': {str(s): [len(plans_a.get(s, [])), len(plans_b.get(s, []))]
                      for s in sorted(set(plans_a) | set(plans_b))},
            'tolerances': {'offset_height_mm': OFFSET_TOLERANCE_MM,
                           'travel_speed_relative': TRAVEL_TOLERANCE,
                           'features_mm': FEATURE_TOLERANCE_MM,
                           'features_deg': FEATURE_TOLERANCE_DEG,
                           'deposited_area_relative': FILL_TOLERANCE}}


def main(argv: list[str] | None = None) -> int:
    """Compare two run folders; print JSON; exit 1 when they differ."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('run_a', type=Path)
    parser.add_argument('run_b', type=Path)
    args = parser.parse_args(argv)
    for run in (args.run_a, args.run_b):
        if not (run / 'summary.json').is_file():
            parser.error(f'{run}: no summary.json (is it a run folder of weld demo?)')
    result = compare(args.run_a, args.run_b)
    print(json.dumps(result, indent=2))
    return 0 if result['agree'] else 1


if __name__ == '__main__':
    sys.exit(main())
