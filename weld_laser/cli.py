"""``weld measure PROFILES [--json]``: groove features of recorded laser profiles.

PROFILES is a rosbag2 (folder, or its .mcap) with a PointCloud2 topic
(``--topic``, default /scancontrol_pointcloud) or an .npz whose array
``points`` is (M, N, 2): x and z in mm, NaN or inf invalid. Prints every
profile's features and the aggregate (IQR outlier rejection, then the mean);
``--json`` prints ``{"profiles": [...], "aggregate": {...}}``, ``null`` where no
groove was found.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from weld_core.errors import WeldError
from weld_laser.bag_profiles import DEFAULT_TOPIC, read_profiles
from weld_laser.profile_features import ExtractionParams, ProfileFeatures, extract_profile_features
from weld_laser.seam_scan import aggregate_feature

#: Keys of every JSON record: key -> ProfileFeatures attribute.
JSON_FEATURES = {
    'thickness_mm': 'thickness_mm',
    'groove_angle_deg': 'groove_angle_deg',
    'root_gap_mm': 'root_gap_mm',
    'root_face_mm': 'root_face_mm',
    'seam_x_mm': 'seam_x_mm',
    'seam_z_mm': 'seam_z_mm',
    'top_tilt_deg': 'top_tilt_deg',
    'root_offset_mm': 'root_offset_mm',
    'remaining_area_mm2': 'remaining_area_mm2',
}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``measure`` subcommand."""
    parser = subparsers.add_parser(
        'measure', help='groove features of recorded laser profiles (bag or .npz)',
        description=__doc__.split('\n\n')[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('profiles', metavar='PROFILES',
                        help='rosbag2 folder or .mcap, or .npz with points (M, N, 2) in mm')
    parser.add_argument('--topic', default=DEFAULT_TOPIC,
                        help=f'PointCloud2 topic of a bag (default {DEFAULT_TOPIC})')
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--min-thickness', type=float, default=8.0, metavar='MM',
                        help='thinnest plate of the ROI, mm (default 8)')
    parser.add_argument('--max-thickness', type=float, default=20.0, metavar='MM',
                        help='thickest plate of the ROI, mm (default 20)')
    parser.add_argument('--noise', type=float, default=0.02, metavar='MM',
                        help='expected profile noise (1 sigma), mm (default 0.02)')
    parser.set_defaults(func=measure_command)


def _number(value: float) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def profile_record(index: int, stamp_s: float, f: ProfileFeatures) -> dict:
    """JSON-ready record of one profile (null for unknown values)."""
    record = {'index': index, 'stamp_s': stamp_s, 'valid': f.valid,
              'reason': f.reason or None, 'kind': f.kind or None}
    record.update({key: _number(getattr(f, attr)) if f.valid else None
                   for key, attr in JSON_FEATURES.items()})
    record['confidence'] = float(f.confidence) if f.valid else None
    return record


def aggregate_record(features: list[ProfileFeatures]) -> dict:
    """Aggregate of the valid profiles: IQR-rejected mean per feature (null if none)."""
    valid = [f for f in features if f.valid]
    record: dict = {'profiles': len(features), 'valid_profiles': len(valid)}
    for key, attr in JSON_FEATURES.items():
        values = np.array([getattr(f, attr) for f in valid], dtype=float)
        stat = aggregate_feature(values, np.ones(values.size)) if values.size else None
        record[key] = _number(stat.value) if stat is not None and stat.samples else None
        record[key.rsplit('_', 1)[0] + '_spread_' + key.rsplit('_', 1)[1]] = (
            _number(stat.spread) if stat is not None and stat.samples else None)
    record['confidence'] = float(np.median([f.confidence for f in valid])) if valid else None
    return record


def _fmt(value: float | None, digits: int = 2) -> str:
    return '-' if value is None else f'{value:.{digits}f}'


def measure_command(args: argparse.Namespace) -> int:
    """Handler of ``weld measure``; returns the exit code (2 for a user error)."""
    try:
        params = ExtractionParams(min_thickness_mm=args.min_thickness,
                                  max_thickness_mm=args.max_thickness, noise_mm=args.noise)
        records, features = [], []
        for profile in read_profiles(args.profiles, args.topic):
            f = extract_profile_features(profile.x_mm, profile.z_mm, params)
            features.append(f)
            records.append(profile_record(profile.index, profile.stamp_s, f))
    except WeldError as exc:
        print(f'weld measure: {exc}', file=sys.stderr)
        return 2
    if not records:
        print(f'weld measure: {args.profiles}: no profiles', file=sys.stderr)
        return 2
    aggregate = aggregate_record(features)
    if args.json:
        json.dump({'profiles': records, 'aggregate': aggregate}, sys.stdout, indent=1)
        print()
        return 0
    print(f'{"#":>5} {"thick":>7} {"angle":>7} {"gap":>6} {"face":>6} {"seam x":>8} '
          f'{"seam z":>8} {"conf":>5}  note')
    for r in records:
        note = r['reason'] or (r['kind'] if r['kind'] != 'empty' else '')
        print(f'{r["index"]:>5} {_fmt(r["thickness_mm"]):>7} {_fmt(r["groove_angle_deg"]):>7} '
              f'{_fmt(r["root_gap_mm"]):>6} {_fmt(r["root_face_mm"]):>6} '
              f'{_fmt(r["seam_x_mm"]):>8} {_fmt(r["seam_z_mm"]):>8} '
              f'{_fmt(r["confidence"]):>5}  {note}')
    a = aggregate
    print(f'aggregate of {a["valid_profiles"]}/{a["profiles"]} profiles with a groove: '
          f'thickness {_fmt(a["thickness_mm"])} mm, groove angle {_fmt(a["groove_angle_deg"])} '
          f'deg, root gap {_fmt(a["root_gap_mm"])} mm, root face {_fmt(a["root_face_mm"])} mm, '
          f'seam x {_fmt(a["seam_x_mm"])} z {_fmt(a["seam_z_mm"])} mm, '
          f'confidence {_fmt(a["confidence"])}')
    return 0
