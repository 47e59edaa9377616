"""Calibration as a commissioning engineer runs it: the robot takes the views, the commands calibrate.

Unit: the board file's validation, the planned views (every one sees the
whole board in the nominal camera), and the residual verdicts that warn about
or refuse poor data. On the simulated cell (its graph's sim_cell and
rsi_bridge, over real RSI UDP and DDS): ``weld calibrate collect`` moves the
camera over the board lying in the paper scene, takes a frame at each view,
calibrates camera and hand-eye and reports them against the simulator's truth.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from conftest import REPO_ROOT, child_env
from weld_core.errors import ConfigError
from weld_core.frames import Pose
from weld_localization.calibration_collect import plan_tcp_views
from weld_localization.calibration_views import load_target, target_from_dict
from weld_localization.camera_calibration import (CAMERA_RMS_REFUSE_PX, camera_verdict,
                                                  read_camera_info)
from weld_localization.hand_eye import hand_eye_verdict, read_hand_eye

CELL = REPO_ROOT / 'config' / 'cell'
TARGET = CELL / 'calibration_target.yaml'


def test_the_shipped_board_file_is_the_board_in_the_paper_scene():
    from weld_sim.scene import load_scene
    scene = load_scene(REPO_ROOT / 'config' / 'scenes' / 'paper_three_joints.yaml')
    board, placed = load_target(TARGET), scene.calibration_target
    assert (board.columns, board.rows, board.square_mm, board.margin_mm) == \
        (placed.columns, placed.rows, placed.square_mm, placed.margin_mm)
    assert board.pose_in_base.translation_error_mm(placed.pose_in_base) < 1e-9
    assert board.pose_in_base.rotation_error_deg(placed.pose_in_base) < 1e-9


@pytest.mark.parametrize('change, message', [
    ({'columns': 8}, 'one count even and one odd'),
    ({'square_mm': 0.0}, 'square_mm=0.0'),
    ({'pose_kuka': [1.0, 2.0]}, 'pose_kuka needs 6'),
    ({'colour': 'red'}, "unknown key(s) ['colour']"),
])
def test_a_bad_board_is_refused_naming_the_key(change, message):
    data = {'columns': 9, 'rows': 6, 'square_mm': 20.0, 'pose_kuka': [0, 0, 0, 0, 0, 180]}
    data.update(change)
    with pytest.raises(ConfigError, match=re.escape(message)):
        target_from_dict(data, 'board')
    with pytest.raises(ConfigError, match="missing 'rows'"):
        target_from_dict({'columns': 9, 'pose_kuka': [0] * 6}, 'board')


def test_every_planned_view_sees_the_whole_board_with_varied_rotations():
    import cv2
    board = load_target(TARGET)
    camera = read_camera_info(CELL / 'camera_info.yaml')
    hand_eye = read_hand_eye(CELL / 'hand_eye.yaml')
    views = plan_tcp_views(board, hand_eye, camera, 15, seed=3)
    assert len(views) == 15
    axes = []
    for tcp in views:
        optical = tcp @ hand_eye
        local = optical.inverse().transform_points(board.corners_in_base_mm())
        assert np.all(local[:, 2] > 250.0)                  # in front, at a working distance
        # the torch (between the camera and the board) well clear of it
        assert -board.pose_in_base.inverse().transform_points(tcp.position_mm[None])[0, 2] >= 60.0
        pixels, _ = cv2.projectPoints(local, np.zeros(3), np.zeros(3), camera.camera_matrix,
                                      camera.distortion)
        w, h = camera.image_size
        assert np.all(pixels >= 0) and np.all(pixels.reshape(-1, 2) < (w, h))
        axes.append(optical.rotation[:, 2])
    # the views look at the board from several directions (a hand-eye data set needs it)
    spread = max(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))) for a in axes for b in axes)
    assert spread > 15.0


def test_residuals_warn_about_and_refuse_poor_data():
    from weld_localization.camera_calibration import CameraCalibration
    from weld_localization.hand_eye import HandEyeResult, MotionQuality

    good = HandEyeResult(Pose(), 'park', 0.3, 0.001, [], MotionQuality(15, 40.0, 40.0, ()))
    assert hand_eye_verdict(good) == ([], None)
    warned, refused = hand_eye_verdict(replace(good, translation_error_mm=3.5))
    assert refused is None and '3.50 mm' in warned[0]
    # the figure that passed without a word before: a 47 mm residual
    warned, refused = hand_eye_verdict(replace(good, translation_error_mm=47.0))
    assert not warned and refused.startswith('residual over pose pairs 47.00 mm')
    camera = CameraCalibration(np.eye(3), np.zeros(5), (640, 480), rms_px=0.2)
    assert camera_verdict(camera) == ([], None)
    warned, refused = camera_verdict(replace(camera, rms_px=CAMERA_RMS_REFUSE_PX + 1.0))
    assert refused.startswith('RMS reprojection error 4.000 px')


@pytest.mark.slow
def test_collect_on_the_simulated_cell_calibrates_camera_and_hand_eye(tmp_path):
    import subprocess
    import sys

    from weld_bringup.demo import CONFIG_DIR, free_udp_port
    from weld_bringup.supervisor import Supervisor

    port = free_udp_port()
    graph = CONFIG_DIR / 'graphs' / 'sim.yaml'
    keep = {'sim_cell', 'rsi_bridge'}
    skip = [n.name for n in __import__('weld_bringup.graph', fromlist=['load_graph'])
            .load_graph(graph).nodes if n.name not in keep]
    supervisor = Supervisor(graph, overrides={'rsi_bridge.port': port, 'sim_cell.pc_port': port},
                            skip=skip, log_dir=tmp_path / 'logs', output=None, env=child_env())
    with supervisor:
        supervisor.wait_until_ready(topics=['/clock', '/rsi/tcp_pose'],
                                    services=['/camera/trigger'],
                                    actions=['/rsi/move_linear'], timeout_s=180)
        out = tmp_path / 'calibration'
        run = subprocess.run(
            [sys.executable, '-m', 'weld_bringup.cli', 'calibrate', 'collect', '--out',
             str(out), '--count', '12', '--speed', '80', '--truth', str(CELL / 'sim_truth'),
             '--json'], env=child_env(), capture_output=True, text=True, timeout=1200)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout)
    print(json.dumps(summary['against_truth'], indent=1))
    assert summary['written'] and summary['views'] == 12
    assert (out / 'camera_info.yaml').is_file() and (out / 'hand_eye.yaml').is_file()
    assert len(summary['camera']['per_image_rms_px']) == 12
    truth = summary['against_truth']
    for key in ('fx_px', 'fy_px', 'cx_px', 'cy_px'):
        assert abs(truth[key]) < 3.0, truth
    assert truth['hand_eye_translation_mm'] < 1.0 and truth['hand_eye_rotation_deg'] < 0.1, truth
    # the same folder again: refused, the data set kept
    again = subprocess.run(
        [sys.executable, '-m', 'weld_bringup.cli', 'calibrate', 'collect', '--out', str(out),
         '--count', '3'], env=child_env(), capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and 'already holds a data set' in again.stderr
    assert (out / 'hand_eye.yaml').is_file()
