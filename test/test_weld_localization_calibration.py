"""Camera calibration, camera_info YAML, hand-eye calibration and the calibrate CLI."""

import json

import cv2
import numpy as np
import pytest
import yaml

from weld_core.frames import Pose, homogeneous
from weld_localization import cli
from weld_localization.camera_calibration import (CameraCalibration, calibrate_camera,
                                                  camera_info_yaml, read_camera_info,
                                                  write_camera_info)
from weld_localization.errors import CalibrationError, DegenerateMotionError
from weld_localization.hand_eye import (calibrate_hand_eye, read_hand_eye, read_pose_file,
                                        write_hand_eye)
from weld_localization.synthetic import PinholeRenderer, PlanarTexture, checkerboard_texture

K = np.array([[900.0, 0.0, 322.0], [0.0, 905.0, 238.0], [0.0, 0.0, 1.0]])
D = np.array([-0.12, 0.09, 0.001, -0.0005, 0.0])
SIZE = (640, 480)
BOARD = (7, 5)
SQUARE = 12.0


def board_views(count, seed=0):
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(count):
        rotation = cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3))[0]
        centre_board = np.array([(BOARD[0] - 1) * SQUARE / 2, (BOARD[1] - 1) * SQUARE / 2, 0])
        position = np.array([rng.uniform(-20, 20), rng.uniform(-15, 15), rng.uniform(260, 330)])
        views.append(homogeneous(rotation, position - rotation @ centre_board))
    return views


@pytest.fixture(scope='module')
def board_images():
    renderer = PinholeRenderer(K, D, SIZE)
    texture = checkerboard_texture(*BOARD, SQUARE, square_px=30)
    return {f'view_{i:02d}.png': renderer.render([(texture, pose)], seed=i, background=200)
            for i, pose in enumerate(board_views(12))}


def test_camera_calibration_recovers_intrinsics(board_images, tmp_path):
    images = dict(board_images)
    images['broken.png'] = None
    images['blank.png'] = np.full((SIZE[1], SIZE[0]), 128, np.uint8)
    result = calibrate_camera(images, BOARD, SQUARE)
    assert result.rejected['broken.png'] == 'unreadable image'
    assert 'board not found' in result.rejected['blank.png']
    np.testing.assert_allclose(result.camera_matrix[[0, 1, 0, 1], [0, 1, 2, 2]],
                               K[[0, 1, 0, 1], [0, 1, 2, 2]], rtol=0.02)
    assert result.distortion[0] == pytest.approx(D[0], abs=0.04)
    assert 0.0 < result.rms_px < 0.5
    assert len(result.per_image_rms_px) == 12

    out = tmp_path / 'cam' / 'camera.yaml'
    write_camera_info(out, result)
    document = yaml.safe_load(out.read_text())
    assert document['distortion_model'] == 'plumb_bob'
    assert document['camera_matrix']['rows'] == 3 and len(document['camera_matrix']['data']) == 9
    assert len(document['projection_matrix']['data']) == 12
    back = read_camera_info(out)
    np.testing.assert_allclose(back.camera_matrix, result.camera_matrix)
    np.testing.assert_allclose(back.distortion, result.distortion)
    assert back.image_size == SIZE
    assert not [p for p in out.parent.iterdir() if p.name.startswith('.')]  # no temp file left


def test_camera_calibration_names_outliers(board_images):
    images = dict(board_images)
    # a board printed 20 % too long in one direction: no pose fits its corners
    board = checkerboard_texture(*BOARD, SQUARE, 30)
    stretched = PlanarTexture(cv2.resize(board.image, None, fx=1.0, fy=1.2,
                                         interpolation=cv2.INTER_NEAREST),
                              board.mm_per_px, (board.origin_px[0], board.origin_px[1] * 1.2),
                              'right')
    images['odd.png'] = PinholeRenderer(K, D, SIZE).render(
        [(stretched, board_views(1, seed=9)[0])], background=200)
    result = calibrate_camera(images, BOARD, SQUARE, outlier_factor=3.0)
    assert 'outlier' in result.rejected.get('odd.png', ''), result.per_image_rms_px


def test_too_few_images_and_bad_yaml(tmp_path):
    with pytest.raises(CalibrationError, match='usable image'):
        calibrate_camera({'a.png': None}, BOARD, SQUARE)
    with pytest.raises(CalibrationError, match="cannot read camera calibration '.*none.yaml': "
                                               "No such file"):
        read_camera_info(tmp_path / 'none.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('camera_matrix: {rows: 3, cols: 3, data: [1, 2]}\nimage_width: 1\n')
    with pytest.raises(CalibrationError, match='camera_matrix'):
        read_camera_info(bad)


def synthetic_hand_eye(count, noise_mm=0.0, noise_rad=0.0, seed=1, spin_only=False):
    rng = np.random.default_rng(seed)
    camera_in_tcp = Pose.from_kuka(-236.6, -48.9, -18.4, 27.9, -88.0, 0.0).to_matrix()
    target_in_base = Pose.from_kuka(600.0, 20.0, 0.0, 12.0, 0.0, 0.0).to_matrix()
    tcp, target = [], []
    for _ in range(count):
        if spin_only:
            rotvec = np.array([0.0, 0.0, rng.uniform(-0.6, 0.6)])
        else:
            rotvec = rng.uniform(-0.5, 0.5, 3)
        rotation = cv2.Rodrigues(rotvec)[0] @ Pose.from_kuka(0, 0, 0, 0, 90, 0).rotation
        g = homogeneous(rotation, [550 + rng.uniform(-80, 80), rng.uniform(-80, 80),
                                   400 + rng.uniform(-50, 50)])
        t = np.linalg.inv(camera_in_tcp) @ np.linalg.inv(g) @ target_in_base
        noise = homogeneous(cv2.Rodrigues(rng.normal(0, noise_rad, 3))[0],
                            rng.normal(0, noise_mm, 3))
        tcp.append(g)
        target.append(t @ noise)
    return tcp, target, camera_in_tcp


@pytest.mark.parametrize('method', ['tsai', 'park', 'horaud', 'andreff', 'daniilidis'])
def test_hand_eye_methods_recover_the_transform(method):
    tcp, target, truth = synthetic_hand_eye(20, noise_mm=0.2, noise_rad=0.001)
    result = calibrate_hand_eye(tcp, target, method)
    truth_pose = Pose.from_matrix(truth)
    assert result.camera_in_tcp.translation_error_mm(truth_pose) < 3.0
    assert result.camera_in_tcp.rotation_error_deg(truth_pose) < 0.3
    assert 0.0 < result.translation_error_mm < 5.0
    assert 0.0 < result.rotation_error_rad < 0.01
    assert not result.motion.warnings


def test_hand_eye_residual_grows_with_noise():
    quiet = calibrate_hand_eye(*synthetic_hand_eye(20, 0.05, 0.0002)[:2])
    noisy = calibrate_hand_eye(*synthetic_hand_eye(20, 1.0, 0.003)[:2])
    assert noisy.translation_error_mm > 3 * quiet.translation_error_mm


def test_degenerate_motion_sets():
    tcp, target, _ = synthetic_hand_eye(2)
    with pytest.raises(DegenerateMotionError, match='at least 3'):
        calibrate_hand_eye(tcp, target)
    tcp, target, _ = synthetic_hand_eye(8)
    still = [homogeneous(tcp[0][:3, :3], g[:3, 3]) for g in tcp]   # translation only
    with pytest.raises(DegenerateMotionError, match='not observable'):
        calibrate_hand_eye(still, target)
    tcp, target, _ = synthetic_hand_eye(8, spin_only=True)
    with pytest.raises(DegenerateMotionError, match='one axis'):
        calibrate_hand_eye(tcp, target)
    tcp, target, _ = synthetic_hand_eye(5)
    assert any('only 5 poses' in w for w in calibrate_hand_eye(tcp, target).motion.warnings)
    with pytest.raises(CalibrationError, match='unknown hand-eye method'):
        calibrate_hand_eye(tcp, target, 'magic')


def write_poses_yaml(path, tcp, target):
    rows = [{'tcp': list(Pose.from_matrix(g).to_kuka()),
             'target': list(Pose.from_matrix(t).to_kuka())} for g, t in zip(tcp, target)]
    path.write_text(yaml.safe_dump({'poses': rows}))


def run_cli(argv):
    return cli.main(argv)


def test_cli_hand_eye_from_a_pose_file(tmp_path, capsys):
    tcp, target, truth = synthetic_hand_eye(15, 0.1, 0.0005)
    poses = tmp_path / 'poses.yaml'
    write_poses_yaml(poses, tcp, target)
    assert len(read_pose_file(poses)) == 15
    out = tmp_path / 'hand_eye.yaml'
    assert run_cli(['calibrate', 'hand-eye', '--poses', str(poses), '--method', 'park',
                    '--out', str(out), '--json']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['method'] == 'park' and summary['poses'] == 15
    assert read_hand_eye(out).translation_error_mm(Pose.from_matrix(truth)) < 2.0


def test_cli_camera_and_user_errors(board_images, tmp_path, capsys):
    folder = tmp_path / 'images'
    folder.mkdir()
    for name, image in board_images.items():
        cv2.imwrite(str(folder / name), image)
    (folder / 'corrupt.png').write_bytes(b'xx')
    out = tmp_path / 'camera.yaml'
    assert run_cli(['calibrate', 'camera', '--images', str(folder), '--board', '7x5',
                    '--square', '12', '--out', str(out), '--json']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['rejected'] == {'corrupt.png': 'unreadable image'}
    assert read_camera_info(out).image_size == SIZE
    assert run_cli(['calibrate', 'camera', '--images', str(tmp_path / 'nope'), '--board', '7x5',
                    '--square', '12', '--out', str(tmp_path / 'x.yaml')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    assert run_cli(['calibrate', 'camera', '--images', str(folder), '--board', '7by5',
                    '--square', '12', '--out', str(tmp_path / 'x.yaml')]) == 2
    assert 'COLSxROWS' in capsys.readouterr().err
    assert not (tmp_path / 'x.yaml').exists()
    assert run_cli(['calibrate', 'hand-eye', '--poses', str(tmp_path / 'none.yaml')]) == 2
