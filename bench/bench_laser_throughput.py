"""Laser inspection benchmarks; prints one JSON object.

(a) ``throughput``: per-profile extraction of 1280-point profiles on one core,
    as a ratio to the scanCONTROL 2910-100's maximum profile frequency at full
    resolution (2000 Hz, Micro-Epsilon 2900-series data sheet) and to the
    paper's configured 100 Hz (Table 3.1).
(b) ``accuracy``: Monte-Carlo over random placements within +/-10 deg
    (weld_sim.scene.random_scene: grooves drawn over 8-20 mm, 60-120 deg,
    gap 0-3, root face 0.5-3; QR placement error up to 3 mm / 3 deg), plus a
    vision error on {W} and the nominal-vs-true hand-laser calibration error
    (weld_sim.calibration.nominal_from_truth). Profiles are rendered by
    weld_sim's ProfilerModel at the true sensor pose; the algorithms get only
    the nominal calibration and the estimated {W}.

    * before compensation: scan along {W} (origin put on the root by touch
      sensing), features in {W}'s cross-section; reference path = {W}'s
      axis from the nominal start over the nominal length.
    * after compensation: inspection scan along {W} -> start/end points and
      tilt -> Algorithms 2/3 (weld_localization.angle_compensation) -> the
      measuring scan along the corrected seam frame (both directions, IQR);
      reference path = the corrected frame from the measured start to end.

    Features use profiles every ``--spacing`` mm (paper: 1 mm); start and end
    use every profile, rendered every 0.1 mm within 4 mm of the ends (the
    real sensor gives one every 0.05 mm at 100 Hz and 5 mm/s).

Usage::

    .venv/bin/python bench/bench_laser_throughput.py [--part a|b|all] [--placements 100]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from weld_core.frames import Pose, homogeneous, matrix_to_kuka_abc, rotation_x, rotation_y, rotation_z  # noqa: E402
from weld_core.groove import VGroove  # noqa: E402
from weld_laser.laser_profiler_node import laser_lead_mm  # noqa: E402
from weld_laser.profile_features import (extract_profile_batch,  # noqa: E402
                                         extract_profile_features, warm_up)
from weld_laser.seam_scan import cross_section_profile, evaluate_scan, tag_profile  # noqa: E402
from weld_laser.synthetic import ProfilePlacement, synthesize_profile  # noqa: E402
from weld_localization.angle_compensation import compensate  # noqa: E402

SCANCONTROL_2910_MAX_HZ = 2000.0
PAPER_PROFILE_HZ = 100.0
TCP_IN_SEAM = Pose.from_kuka(0.0, 0.0, 30.0, 90.0, 80.0, 0.0)

PAPER_TABLE_3_3 = {'groove_angle_deg': {'before': 5.78, 'after': 0.76},
                   'root_gap_mm': {'before': 1.03, 'after': 0.22},
                   'root_face_mm': {'before': 1.69, 'after': 0.11},
                   'length_mm': {'before': 3.0, 'after': 0.4}}
PAPER_TABLE_3_4_MEAN_AFTER = {'groove_angle_deg': 0.40, 'root_gap_mm': 0.18,
                              'root_face_mm': 0.06, 'length_mm': 0.12}
PAPER_TABLE_3_5_BEFORE = {'X_mm': 2.08, 'Y_mm': 3.94, 'Z_mm': 1.41,
                          'A_deg': 1.01, 'B_deg': 1.15, 'C_deg': 0.80}


def throughput(seconds: float = 5.0) -> dict:
    """Profiles per second of the extraction over a mix of grooves (one core):
    the per-profile API (``extract_profile_features``, a dataclass per profile)
    and the batch API (``extract_profile_batch``, one call for all)."""
    rng = np.random.default_rng(0)
    profiles = []
    for t, a, g, f in [(8, 60, 0.0, 1.0), (12, 90, 2.0, 1.5), (16, 105, 1.0, 2.0),
                       (20, 120, 3.0, 3.0), (15.28, 87.6, 2.09, 1.8)]:
        for k in range(4):
            profiles.append(synthesize_profile(
                VGroove(t, a, g, f), ProfilePlacement(seam_x_mm=rng.uniform(-5, 5),
                                                      tilt_deg=rng.uniform(-5, 5)),
                n_points=1280, noise_mm=0.02, dropout_bursts=4, outlier_fraction=0.01, rng=rng))
    xs = np.array([x for x, _ in profiles])
    zs = np.array([z for _, z in profiles])
    warm_up()       # compile or load the kernel outside the timing
    out = {'points_per_profile': 1280, 'goal_ratio': 10.0,
           'load_average_1min': round(os.getloadavg()[0], 2)}
    for name, run in (('single', lambda: [extract_profile_features(x, z) for x, z in profiles]),
                      ('batch', lambda: extract_profile_batch(xs, zs))):
        # CPU time of this process (one core); best and median of 1 s chunks, as the
        # machine is shared (the best chunk is the least disturbed one)
        chunks, count, start = [], 0, time.process_time()
        while time.process_time() - start < seconds:
            t0, n = time.process_time(), 0
            while time.process_time() - t0 < 1.0:
                run()
                n += len(profiles)
            chunks.append(n / (time.process_time() - t0))
            count += n
        best, median = max(chunks), float(np.median(chunks))
        out[name] = {'profiles': count, 'profiles_per_s_best': round(best, 1),
                     'profiles_per_s_median': round(median, 1),
                     'us_per_profile_best': round(1e6 / best, 1),
                     'ratio_to_2910_max_2000hz_best': round(best / SCANCONTROL_2910_MAX_HZ, 2),
                     'ratio_to_2910_max_2000hz_median': round(median / SCANCONTROL_2910_MAX_HZ, 2),
                     'ratio_to_paper_100hz_best': round(best / PAPER_PROFILE_HZ, 1)}
    return out


def _scan(model, frame: Pose, hand_true: Pose, hand_nominal: Pose, ys, direction, rng):
    lead = laser_lead_mm(TCP_IN_SEAM, hand_nominal)
    tags = []
    for y in ys:
        tcp = frame @ Pose(np.array([0.0, y - lead, 0.0])) @ TCP_IN_SEAM
        prof = model.render(tcp @ hand_true, rng=rng)
        s_in_ref = frame.inverse() @ tcp @ hand_nominal
        f = extract_profile_features(*cross_section_profile(prof.x_mm, prof.z_mm, s_in_ref))
        tags.append(tag_profile(0.0, f, tcp, hand_nominal, 280.0, direction, frame))
    return tags


def _sample_ys(length_mm: float, spacing_mm: float, frame: Pose, true_seam: Pose,
               seam_length_mm: float, fine_mm: float = 0.1, window_mm: float = 4.0) -> np.ndarray:
    """Scan positions: every ``spacing_mm``, and every ``fine_mm`` near the true ends.

    The real sensor samples every 0.05 mm (100 Hz at 5 mm/s); rendering that
    everywhere is slow, and only the profiles near the end faces change the
    start/end result, so the bench renders densely there only. The algorithm
    does not see where that is.
    """
    ends = frame.inverse().transform_points(true_seam.transform_points(
        np.array([[0.0, 0.0, 0.0], [0.0, seam_length_mm, 0.0]])))[:, 1]
    ys = [np.arange(0.0, length_mm, spacing_mm)]
    for y in ends:
        ys.append(np.arange(y - window_mm, y + window_mm, fine_mm))
    all_ys = np.unique(np.round(np.concatenate(ys), 6))
    return all_ys[(all_ys >= 0.0) & (all_ys <= length_mm)]


def _abc_error(true: Pose, est: Pose) -> np.ndarray:
    return np.abs(np.array(matrix_to_kuka_abc(true.rotation.T @ est.rotation)))


def _frame_error(true_seam: Pose, start: np.ndarray, end: np.ndarray, frame: Pose,
                 length_mm: float) -> dict:
    """Path errors: |dX|, |dY|, |dZ| (base, mm) at start and end, and A, B, C (deg)."""
    t_start, t_end = true_seam.transform_points(np.array([[0.0, 0.0, 0.0],
                                                          [0.0, length_mm, 0.0]]))
    return {'start': np.abs(start - t_start), 'end': np.abs(end - t_end),
            'abc': _abc_error(true_seam, frame)}


def accuracy(placements: int, seed: int, vision_mm: float, vision_deg: float,
             spacing_mm: float = 1.0, verbose: bool = False) -> dict:
    """Monte-Carlo of feature and path errors before and after compensation."""
    from weld_sim.calibration import CellCalibration, nominal_from_truth
    from weld_sim.profiler_model import ProfilerModel
    from weld_sim.scene import random_scene

    truth_cal = CellCalibration()
    names = ('thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'root_face_mm', 'length_mm')
    errors = {'before': {k: [] for k in names}, 'after': {k: [] for k in names}}
    paths = {'before': [], 'after': []}
    failures = []
    t0 = time.perf_counter()
    for i in range(placements):
        rng = np.random.default_rng(seed + i)
        scene = random_scene(seed + i, n_joints=1, max_angle_deg=10.0)
        joint = scene.joints[0]
        g = joint.groove
        hand_nominal = nominal_from_truth(truth_cal, seed + i).hand_laser
        model = ProfilerModel(scene)
        # {W} as localisation would give it: the true marker frame plus a vision error
        axis = rng.normal(size=3)
        vision = homogeneous(
            rotation_z(rng.uniform(-vision_deg, vision_deg)) @
            rotation_y(rng.uniform(-vision_deg, vision_deg) / 3.0) @
            rotation_x(rng.uniform(-vision_deg, vision_deg) / 3.0),
            vision_mm * axis / np.linalg.norm(axis) * rng.uniform(0, 1))
        w_est = joint.qr_pose() @ Pose.from_matrix(vision)
        # touch sensing puts the origin on the root at the marker's position along the seam
        y_qr = float(joint.seam_pose.inverse().transform_points(w_est.position_mm)[0, 1])
        touch = joint.seam_pose.transform_points(np.array([0.0, y_qr, 0.0]))[0]
        f0 = Pose(touch, w_est.quaternion_xyzw)
        nominal_back = (g.length_mm - joint.qr_edge_mm) / 2.0      # QR sits mid-joint
        start_frame = f0 @ Pose(np.array([0.0, -nominal_back - 15.0, 0.0]))
        scan_len = g.length_mm + 30.0
        try:
            # before: features from a scan along {W}; path from {W} and the nominal length
            ys = _sample_ys(scan_len, spacing_mm, start_frame, joint.seam_pose, g.length_mm)
            tags = _scan(model, start_frame, truth_cal.hand_laser, hand_nominal, ys, 1, rng)
            before = evaluate_scan(tags, start_frame, hand_nominal,
                                   feature_spacing_mm=spacing_mm)
            before_start = (f0 @ Pose(np.array([0.0, -nominal_back, 0.0]))).position_mm
            before_end = (f0 @ Pose(np.array([0.0, g.length_mm - nominal_back, 0.0]))).position_mm
            paths['before'].append(_frame_error(joint.seam_pose, before_start, before_end, f0,
                                                g.length_mm))
            _collect(errors['before'], before, g, g.length_mm)
            # after: inspection (start/end, tilt) -> compensation -> measuring scan
            comp = compensate(w_est, np.array([before.start_point_mm, before.end_point_mm]),
                              before.top_tilt_about_y_deg)
            seam = comp.seam_frame
            measure_frame = seam @ Pose(np.array([0.0, -15.0, 0.0]))
            length = comp.seam_length_mm + 30.0
            ys = _sample_ys(length, spacing_mm, measure_frame, joint.seam_pose, g.length_mm)
            tags = _scan(model, measure_frame, truth_cal.hand_laser, hand_nominal, ys, 1, rng)
            tags += _scan(model, measure_frame, truth_cal.hand_laser, hand_nominal, ys[::-1],
                          -1, rng)
            after = evaluate_scan(tags, measure_frame, hand_nominal,
                                  feature_spacing_mm=spacing_mm)
            _collect(errors['after'], after, g, g.length_mm)
            paths['after'].append(_frame_error(joint.seam_pose, after.start_point_mm,
                                               after.end_point_mm, seam, g.length_mm))
            paths['after'][-1]['backing_seen'] = math.isfinite(after.features['thickness'].value)
            if verbose:
                print(i, g, 'after', {k: round(v[-1], 3) for k, v in errors['after'].items()
                                      if v}, np.round(paths['after'][-1]['start'], 2),
                      np.round(paths['after'][-1]['end'], 2), file=sys.stderr)
        except Exception as exc:  # a failed placement is counted, not hidden
            failures.append({'placement': i, 'error': f'{type(exc).__name__}: {exc}'})
    elapsed = time.perf_counter() - t0

    def summary(values):
        v = np.abs(np.array([x for x in values if np.isfinite(x)]))
        if v.size == 0:
            return {'n': 0}
        return {'n': int(v.size), 'mean': round(float(v.mean()), 3),
                'max': round(float(v.max()), 3), 'p95': round(float(np.percentile(v, 95)), 3)}

    feature_table = {k: {phase: summary(errors[phase][k]) for phase in ('before', 'after')}
                     for k in names}
    for k, paper in PAPER_TABLE_3_3.items():
        feature_table[k]['paper_table_3_3_max'] = paper
        feature_table[k]['paper_table_3_4_mean_after'] = PAPER_TABLE_3_4_MEAN_AFTER[k]
    path_table = {}
    for phase in ('before', 'after'):
        rows = paths[phase]
        if not rows:
            continue
        both = np.array([np.concatenate((r['start'], r['end'])) for r in rows])
        abc = np.array([r['abc'] for r in rows])
        path_table[phase] = {
            'X_mm': summary(np.concatenate((both[:, 0], both[:, 3]))),
            'Y_mm': summary(np.concatenate((both[:, 1], both[:, 4]))),
            'Z_mm': summary(np.concatenate((both[:, 2], both[:, 5]))),
            'A_deg': summary(abc[:, 0]), 'B_deg': summary(abc[:, 1]), 'C_deg': summary(abc[:, 2])}
    seen = [r for r in paths['after'] if r.get('backing_seen')]
    if seen:
        path_table['after_backing_seen_Z_mm'] = summary(np.concatenate(
            ([r['start'][2] for r in seen], [r['end'][2] for r in seen])))
    path_table['paper_table_3_5_max_before'] = PAPER_TABLE_3_5_BEFORE
    return {'placements': placements, 'failed': len(failures), 'failures': failures[:10],
            'seed': seed, 'vision_error': {'translation_mm': vision_mm, 'yaw_deg': vision_deg,
                                           'pitch_roll_deg': vision_deg / 3.0},
            'qr_placement_error_max': {'offset_mm': 3.0, 'angle_deg': 3.0},
            'profile_spacing_mm': spacing_mm, 'seconds': round(elapsed, 1),
            'features': feature_table, 'path': path_table}


def _collect(store: dict, result, groove: VGroove, length_mm: float) -> None:
    f = result.features
    store['thickness_mm'].append(f['thickness'].value - groove.thickness_mm)
    store['groove_angle_deg'].append(f['groove_angle'].value - groove.groove_angle_deg)
    if groove.root_gap_end_mm is None:
        store['root_gap_mm'].append(f['root_gap'].value - groove.root_gap_mm)
    store['root_face_mm'].append(f['root_face'].value - groove.root_face_mm)
    store['length_mm'].append(result.length_mm - length_mm)


def main() -> int:
    """Run the selected parts and print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--part', choices=('a', 'b', 'all'), default='all')
    parser.add_argument('--placements', type=int, default=100)
    parser.add_argument('--seed', type=int, default=5000)
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--vision-mm', type=float, default=1.0)
    parser.add_argument('--vision-deg', type=float, default=1.0)
    parser.add_argument('--spacing', type=float, default=1.0, help='profile spacing, mm')
    parser.add_argument('--verbose', action='store_true', help='per placement on stderr')
    args = parser.parse_args()
    out = {'bench': 'laser', 'date': time.strftime('%Y-%m-%d'),
           'machine': f'{platform.node()} {platform.machine()} python {platform.python_version()}'}
    if args.part in ('a', 'all'):
        out['throughput'] = throughput(args.seconds)
    if args.part in ('b', 'all'):
        out['accuracy'] = accuracy(args.placements, args.seed, args.vision_mm, args.vision_deg,
                                   args.spacing, args.verbose)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
