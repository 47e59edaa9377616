"""Render cost of the simulated sensors, as ratios against the real sensors' rates.

Profiles: a scanCONTROL 2910-100 delivers 100 profiles/s in the paper's set-up
(Table 3.1), so a profile may cost at most 10 ms of wall time for the simulated
profiler to keep up in real time; ``realtime_ratio`` = 10 ms / render time
(above 1: faster than the real sensor). Camera: the sim publishes at 2 Hz by
default (a few fps is what localisation needs); ``realtime_ratio_2hz`` =
500 ms / render time. Bead deposition per 4 ms RSI cycle is timed too.

Run: .venv/bin/python bench/bench_sim.py [--profiles 2000] [--frames 10]
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from weld_core.frames import Pose  # noqa: E402
from weld_sim.calibration import CellCalibration  # noqa: E402
from weld_sim.camera_model import CameraRenderer, CameraSpec  # noqa: E402
from weld_sim.profiler_model import ProfilerModel  # noqa: E402
from weld_sim.scene import load_scene  # noqa: E402
from weld_sim.welder_model import WelderModel  # noqa: E402

SCENE = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'paper_three_joints.yaml'


def timed(fn, n):
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return samples


def summary(samples, period_s):
    ms = np.array(samples) * 1e3
    return {'n': len(samples), 'median_ms': round(float(np.median(ms)), 3),
            'p95_ms': round(float(np.percentile(ms, 95)), 3),
            'realtime_ratio': round(period_s * 1e3 / float(np.median(ms)), 2)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--profiles', type=int, default=2000)
    parser.add_argument('--frames', type=int, default=10)
    args = parser.parse_args()
    scene = load_scene(SCENE)
    cal = CellCalibration()
    joint = scene.joint(1)
    tcp = joint.qr_pose() @ Pose.from_kuka(-17.0, 0.0, 0.0, 90.0, 80.0, 0.0)
    sensor = tcp @ cal.hand_laser
    profiler = ProfilerModel(scene)
    rng = np.random.default_rng(0)
    bare = timed(lambda: profiler.render(sensor, None, rng), args.profiles)

    welder = WelderModel(scene)
    along = joint.seam_pose.rotation[:, 1]
    root = joint.seam_pose.transform_points(np.array([[0.0, 60.0, 3.0]]))[0]
    down = tcp.quaternion_xyzw
    k = [0]

    def deposit_step():
        k[0] += 1
        welder.deposit_step(Pose(root + along * 0.02 * k[0], down), 76.63, 0.004)

    deposit = timed(deposit_step, 5000)        # 5000 cycles of 4 ms = 100 mm at 5 mm/s
    filled = timed(lambda: profiler.render(sensor, welder.deposits, rng), args.profiles)

    t0 = time.perf_counter()
    renderer = CameraRenderer(scene, cal.camera, CameraSpec(), seed=0)
    camera_setup_s = time.perf_counter() - t0
    camera = tcp @ Pose(np.array([-30.0, 0.0, 0.0])) @ cal.hand_eye
    frames = timed(lambda: renderer.render(camera, rng), args.frames)

    out = {
        'bench': 'bench_sim',
        'date': time.strftime('%Y-%m-%d %H:%M:%S'),
        'machine': f'{platform.node()} {platform.machine()} {os.cpu_count()} cpu, '
                   f'load {os.getloadavg()[0]:.2f}',
        'profile_1280_points_bare': summary(bare, 0.010),
        'profile_1280_points_with_deposit': summary(filled, 0.010),
        'deposit_step_4ms_cycle': summary(deposit, 0.004),
        'camera_frame_2448x2048': {**summary(frames, 0.5),
                                   'realtime_ratio_2hz': round(500.0 / (statistics.median(
                                       frames) * 1e3), 2),
                                   'setup_s': round(camera_setup_s, 2)},
        'reference': {'profiler_rate_hz': 100, 'rsi_cycle_ms': 4, 'camera_rate_hz': 2},
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
