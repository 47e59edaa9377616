"""Seam scans of the live simulated cell under CPU load: profile density and measured lengths (JSON).

    .venv/bin/python bench/bench_scan_load.py [--hogs N] [--speed-mm-s V] [--joints N]

The graph of ``test/test_weld_laser_sim_scan.py`` (sim_cell in fast mode
without a cap, its profiler at 100 Hz streaming during the scans and sim time
waiting for laser_profiler's answers; rsi_bridge, laser_profiler; each a
process) scans the paper's three joints (the first ``--joints``) both ways
from their true seam frames, while ``--hogs`` busy-looping processes load the
machine. Per joint:
the profiles the scan recorded per second of sim time (the sensor's rate is
100 Hz), the longest hole between consecutive profiles in sim time, and the
measured length against the truth (300 mm).
"""

import argparse
import json
import math
import multiprocessing
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'test'))

from conftest import child_env  # noqa: E402
from test_weld_laser_sim_scan import (HAND_LASER_FILE, SCENE, TCP_IN_SEAM, _graph,  # noqa: E402
                                      _wait)
from weld_bringup.supervisor import Supervisor  # noqa: E402
from weld_core.action_client import ThreadSafeActionClient  # noqa: E402
from weld_core.conversions import pose_to_msg  # noqa: E402
from weld_core.frames import Pose  # noqa: E402
from weld_interfaces.action import ScanSeam  # noqa: E402
from weld_laser.laser_profiler_node import laser_lead_mm  # noqa: E402
from weld_localization.hand_eye import read_hand_eye  # noqa: E402
from weld_sim.scene import load_scene  # noqa: E402


def _hog() -> None:
    while True:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--hogs', type=int, default=10, help='busy-looping processes')
    parser.add_argument('--speed-mm-s', type=float, default=20.0)
    parser.add_argument('--joints', type=int, default=3, choices=(1, 2, 3),
                        help='scan the first N joints of the scene')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    scene = load_scene(SCENE)
    frames = {j.sequence: j.seam_pose @ Pose(np.array([0.0, -20.0, 0.0])) for j in scene.joints}
    lead = laser_lead_mm(TCP_IN_SEAM, read_hand_eye(HAND_LASER_FILE))
    start = frames[1] @ Pose(np.array([0.0, -lead, 0.0])) @ TCP_IN_SEAM
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(args.hogs)]
    for hog in hogs:
        hog.start()
    context = Context()
    rclpy.init(context=context)
    node = Node('bench_scan_load', context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    rows = {}
    wall = time.monotonic()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            supervisor = Supervisor(_graph(Path(tmp), start), log_dir=Path(tmp) / 'logs',
                                    output=None, env=child_env())
            with supervisor:
                supervisor.wait_until_ready(timeout_s=120)
                client = ThreadSafeActionClient(node, ScanSeam, '/laser/scan_seam')
                assert client.wait_for_server(timeout_sec=30)
                for joint in scene.joints[:args.joints]:
                    goal = ScanSeam.Goal(joint_sequence=joint.sequence,
                                         seam_frame=pose_to_msg(frames[joint.sequence]),
                                         scan_length=0.34, speed=args.speed_mm_s * 1e-3,
                                         profile_spacing=0.0)
                    handle = _wait(client.send_goal_async(goal), 60)
                    result = _wait(handle.get_result_async(), 900).result
                    stamps = np.array([p.header.stamp.sec + p.header.stamp.nanosec * 1e-9
                                       for p in result.profiles])
                    holes = np.diff(stamps)
                    rows[joint.name] = {
                        'success': bool(result.success), 'message': result.message,
                        'length_mm': round(result.features.length * 1e3, 2),
                        'true_length_mm': joint.groove.length_mm,
                        'profiles': int(stamps.size),
                        'profiles_per_sim_s': round(stamps.size / (stamps[-1] - stamps[0]), 1)
                        if stamps.size > 1 else 0.0,
                        'longest_hole_s': round(float(holes.max()), 3) if holes.size else math.nan}
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        for hog in hogs:
            hog.terminate()
    print(json.dumps({'machine': platform.node(), 'cpus': os.cpu_count(), 'hogs': args.hogs,
                      'load_avg': os.getloadavg(), 'wall_s': round(time.monotonic() - wall, 1),
                      'joints': rows}, indent=2))


if __name__ == '__main__':
    main()
