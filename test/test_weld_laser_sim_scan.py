"""scan_seam against the simulated cell: sim_cell (its controller and profiler) + rsi_bridge
(RSI UDP, fast mode) and laser_profiler as processes, on sim time.

The laser node gets the nominal hand-laser calibration (config/cell/hand_laser.yaml);
the simulation renders with the true one. For each of the paper's three joints the goal
frame is its true seam frame (as after a perfect compensation), 20 mm before its start.
"""
import math
import threading
import time

import numpy as np
import pytest
import rclpy
import yaml
from weld_core.action_client import ThreadSafeActionClient
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from conftest import REPO_ROOT, child_env, stop_spinning
from weld_bringup.supervisor import Supervisor
from weld_core.conversions import msg_to_point, pose_to_msg
from weld_core.frames import Pose
from weld_interfaces.action import ScanSeam
from weld_laser.laser_profiler_node import laser_lead_mm
from weld_localization.hand_eye import read_hand_eye
from weld_sim.scene import load_scene

pytestmark = pytest.mark.slow

SCENE = REPO_ROOT / 'config' / 'scenes' / 'paper_three_joints.yaml'
RSI_CONFIG = str(REPO_ROOT / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml')
HAND_LASER_FILE = str(REPO_ROOT / 'config' / 'cell' / 'hand_laser.yaml')
TCP_IN_SEAM = Pose.from_kuka(0.0, 0.0, 30.0, 90.0, 80.0, 0.0)


def _graph(tmp_path, start: Pose) -> str:
    graph = {
        'graph': 'laser_sim',
        'parameters': {'use_sim_time': True, 'scene_file': str(SCENE), 'seed': -1},
        'ready': {'topics': ['/clock', '/rsi/tcp_pose'], 'actions': ['/rsi/move_linear',
                                                                      '/laser/scan_seam']},
        'nodes': [
            # as in config/graphs/sim.yaml, the profiles stream only during the scans
            # (laser_profiler switches the transfer), and sim time waits for laser_profiler's
            # answers to them; 100 Hz: 0.2 mm apart at 20 mm/s. The lead keeps at most 25
            # profiles unanswered (as sim.yaml's 1 s at 25 Hz): at 1 s, 100 of them filled
            # laser_profiler's queue (SENSOR_QOS keeps 100) under load and holes of up to
            # 0.28 s of profiles were lost (bench/bench_scan_load.py, 10 hogs)
            {'name': 'sim_cell', 'executable': 'sim_cell', 'required': True,
             'parameters': {'use_sim_time': False, 'fast_mode': True, 'rsi_config': RSI_CONFIG,
                            'correction_mode': 'relative',
                            'start_pose': [float(v) for v in start.to_kuka()],
                            'profiler.rate_hz': 100.0, 'profiler.transfer_on_start': False,
                            'profiler.lead_s': 0.25}},
            # as in config/graphs/sim.yaml: the bridge stamps from the IPOC (the sim time
            # of the cycle); on the node clock it stamped with the last /clock received,
            # which lags the sim under load (fast mode: 20 ms late is 2.4 mm at 20 mm/s)
            {'name': 'rsi_bridge', 'executable': 'rsi_bridge', 'required': True,
             'parameters': {'rsi_config': RSI_CONFIG, 'correction_mode': 'relative',
                            'use_sim_time': False, 'stamp_from_ipoc': True,
                            # the controller holds its cycle while laser_profiler catches up
                            'watchdog_ms': 1000}},
            {'name': 'laser_profiler', 'executable': 'laser_profiler', 'required': True,
             'parameters': {'hand_laser_file': HAND_LASER_FILE,
                            'transfer_service': '/scancontrol/profile_transfer'}},
        ],
    }
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(graph, sort_keys=False))
    return str(path)


def _wait(future, timeout_s):
    end = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < end:
        time.sleep(0.05)
    assert future.done(), 'timed out'
    return future.result()


def test_scan_seam_on_the_simulated_cell(tmp_path, ros_domain_id):
    scene = load_scene(SCENE)
    frames = {j.sequence: j.seam_pose @ Pose(np.array([0.0, -20.0, 0.0])) for j in scene.joints}
    nominal = read_hand_eye(HAND_LASER_FILE)
    lead = laser_lead_mm(TCP_IN_SEAM, nominal)
    start = frames[1] @ Pose(np.array([0.0, -lead, 0.0])) @ TCP_IN_SEAM
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node('laser_sim_test', context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    supervisor = Supervisor(_graph(tmp_path, start), log_dir=tmp_path / 'logs', output=None,
                            env=child_env())
    results = {}
    try:
        with supervisor:
            supervisor.wait_until_ready(timeout_s=90)
            client = ThreadSafeActionClient(node, ScanSeam, '/laser/scan_seam')
            assert client.wait_for_server(timeout_sec=30)
            for sequence, frame in frames.items():
                goal = ScanSeam.Goal(joint_sequence=sequence, seam_frame=pose_to_msg(frame),
                                     scan_length=0.34, speed=0.02, profile_spacing=0.001)
                handle = _wait(client.send_goal_async(goal), 30)
                assert handle.accepted
                results[sequence] = _wait(handle.get_result_async(), 600).result
    finally:
        stop_spinning(executor, thread, (node,))
        rclpy.try_shutdown(context=context)
    for joint in scene.joints:
        result = results[joint.sequence]
        assert result.success, result.message
        g = joint.groove
        f = result.features
        print(joint.name, result.message)
        assert f.joint_sequence == joint.sequence
        assert f.thickness.value * 1e3 == pytest.approx(g.thickness_mm, abs=0.2)
        assert math.degrees(f.groove_angle.value) == pytest.approx(g.groove_angle_deg, abs=0.3)
        assert f.root_gap.value * 1e3 == pytest.approx(g.root_gap_mm, abs=0.2)
        assert f.root_face.value * 1e3 == pytest.approx(g.root_face_mm, abs=0.2)
        # ends within 0.2 mm idle, lengths within 0.5 mm with ten CPU hogs
        # (bench/bench_scan_load.py), since the profiles are taken in the cell's own
        # cycles and sim time waits for laser_profiler's answers (weld_sim.pacing)
        assert f.length * 1e3 == pytest.approx(g.length_mm, abs=1.0)
        inv = joint.seam_pose.inverse()
        # the nominal hand-laser calibration is off by ~0.3 mm / 0.1 deg
        start_err = inv.transform_points(msg_to_point(f.start_point))[0]
        end_err = inv.transform_points(msg_to_point(f.end_point))[0] - [0.0, g.length_mm, 0.0]
        print(joint.name, 'start error', np.round(start_err, 2), 'end error', np.round(end_err, 2))
        assert np.abs(start_err).max() < 4.0
        assert np.abs(end_err).max() < 4.0
        assert f.thickness.samples > 50      # fast mode: the count depends on the load
