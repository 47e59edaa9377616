"""``weld`` subcommands of the simulated cell.

* ``weld sim-scene FILE [--seed N] [--json]``: validate a scene file and print
  its joints (true seam pose, groove, QR placement error) or the whole ground
  truth as JSON. A bad file prints the reason naming the field, exit code 2.
* ``weld sim-cell [--seed N] [--out DIR]``: regenerate the nominal cell
  calibration (DIR) and the simulator's truth (DIR/sim_truth).
"""

from __future__ import annotations

import argparse
import json
import sys

from weld_core.errors import WeldError
from weld_sim.calibration import config_dir, main as calibration_main
from weld_sim.scene import load_scene


def _scene(args: argparse.Namespace) -> int:
    try:
        scene = load_scene(args.file, args.seed)
    except WeldError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(scene.ground_truth(), indent=2))
        return 0
    print(f'scene {scene.name!r}, seed {scene.seed}, {len(scene.joints)} joint(s), '
          f'table z {scene.table_z_mm:.1f} mm')
    for j in scene.joints:
        g = j.groove
        x, y, z, a, b, c = j.seam_pose.to_kuka()
        e = j.qr_error
        print(f'  {j.sequence} {j.name}: seam X {x:.1f} Y {y:.1f} Z {z:.1f} mm, '
              f'A {a:.2f} B {b:.2f} C {c:.2f} deg; t {g.thickness_mm:.2f} mm, '
              f'angle {g.groove_angle_deg:.2f} deg, gap {g.root_gap_mm:.2f} mm, '
              f'face {g.root_face_mm:.2f} mm, length {g.length_mm:.0f} mm; QR off by '
              f'({e.offset_x_mm:.2f}, {e.offset_y_mm:.2f}) mm, {e.angle_deg:.2f} deg')
    return 0


def _cell(args: argparse.Namespace) -> int:
    return calibration_main(['--seed', str(args.seed), '--out', args.out])


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sim-scene`` and ``sim-cell`` to the ``weld`` command."""
    p = subparsers.add_parser('sim-scene', help='validate a simulated scene file and show it')
    p.add_argument('file', help='scene YAML')
    p.add_argument('--seed', type=int, default=None, help='override the file seed')
    p.add_argument('--json', action='store_true', help='print the ground truth as JSON')
    p.set_defaults(func=_scene)
    p = subparsers.add_parser('sim-cell', help='regenerate nominal and true cell calibration')
    p.add_argument('--seed', type=int, default=2022)
    p.add_argument('--out', default=str(config_dir() / 'cell'))
    p.set_defaults(func=_cell)
