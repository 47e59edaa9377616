"""Camera and hand-eye calibration end to end from checkerboard images.

The images come from the simulated eye-in-hand camera (weld_sim's renderer,
the true cell calibration of weld_sim.calibration) looking at a checkerboard
(weld_sim.calibration_target); they are written to disk in the layout the CLI
reads and ``weld calibrate camera|hand-eye`` runs on them. The camera is the
paper's Blackfly in a 4x4-binned mode (612x512) to keep the tests quick; the
bench runs the full 5 MP sensor.
"""

import json
import re

import cv2
import numpy as np
import pytest
import yaml

from weld_core.frames import Pose
from weld_localization import cli
from weld_localization.camera_calibration import (CameraCalibration, find_board_corners,
                                                  read_camera_info, write_camera_info)
from weld_localization.hand_eye import (board_pose_from_image, orient_board_corners,
                                        read_hand_eye)
from weld_sim.calibration import CellCalibration, camera_from_dict
from weld_sim.calibration_target import (CheckerboardTarget, TargetCamera, binned_camera,
                                         look_at, viewing_camera_poses,
                                         write_hand_eye_dataset)

TRUTH = CellCalibration()
CAMERA = binned_camera(TRUTH.camera, 4)
TARGET = CheckerboardTarget(columns=9, rows=6, square_mm=20.0)
METHODS = ('tsai', 'park', 'horaud', 'andreff', 'daniilidis')
# gHe error against truth from noise-free robot poses and 12 images. The sim's mount
# turns the camera 180 deg from the TCP frame, where Tsai's tan(angle/2) is singular:
# it measured 0.1-0.7 deg there (0.02 deg with the paper's 92 deg mount), the others
# 0.01-0.03 deg
TOLERANCE_MM = {'tsai': 1.5, 'park': 0.6, 'horaud': 0.6, 'andreff': 0.8, 'daniilidis': 0.6}
TOLERANCE_DEG = {'tsai': 1.0, 'park': 0.1, 'horaud': 0.1, 'andreff': 0.1, 'daniilidis': 0.1}


def run_cli(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope='module')
def renderer():
    return TargetCamera(TARGET, CAMERA, seed=2)


def tcp_for(camera_pose):
    return camera_pose @ TRUTH.hand_eye.inverse()


@pytest.fixture(scope='module')
def hand_eye_set(renderer, tmp_path_factory):
    """12 good views, plus a missing, a corrupt, a wrong-size and a board-less image."""
    folder = tmp_path_factory.mktemp('hand_eye')
    rng = np.random.default_rng(3)
    tcp = [tcp_for(p) for p in viewing_camera_poses(TARGET, 12, rng, max_roll_deg=90.0,
                                                          camera=CAMERA)]
    poses_file = write_hand_eye_dataset(folder, renderer, TRUTH.hand_eye, tcp, rng)
    document = yaml.safe_load(poses_file.read_text())
    away = look_at(TARGET.centre_in_base_mm() + [300.0, 300.0, 350.0],
                   TARGET.centre_in_base_mm() + [450.0, 450.0, 0.0], 0.0)
    cv2.imwrite(str(folder / 'away.png'), renderer.render(away))
    (folder / 'corrupt.png').write_bytes(b'\x89PNG broken')
    cv2.imwrite(str(folder / 'small.png'), cv2.resize(renderer.render_at_tcp(
        tcp[0], TRUTH.hand_eye), None, fx=0.5, fy=0.5))
    for name, pose in (('away.png', tcp_for(away)), ('corrupt.png', tcp[1]),
                       ('missing.png', tcp[2]), ('small.png', tcp[0])):
        document['poses'].append({'tcp': list(pose.to_kuka()), 'image': name})
    poses_file.write_text(yaml.safe_dump(document))
    camera_file = folder / 'camera_info.yaml'
    write_camera_info(camera_file, CameraCalibration(CAMERA.camera_matrix, CAMERA.dist_coeffs,
                                                     CAMERA.size))
    return folder, poses_file, camera_file


def hand_eye_args(poses_file, camera_file, *extra):
    return ['calibrate', 'hand-eye', '--poses', str(poses_file), '--board', '9x6',
            '--square', '20', '--camera', str(camera_file), *extra]


@pytest.mark.parametrize('method', METHODS)
def test_hand_eye_from_images_recovers_the_true_mount(hand_eye_set, method, capsys, tmp_path):
    folder, poses_file, camera_file = hand_eye_set
    out = tmp_path / 'hand_eye.yaml'
    code, stdout, stderr = run_cli(hand_eye_args(poses_file, camera_file, '--method', method,
                                                 '--out', str(out), '--json'), capsys)
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary['method'] == method and summary['poses'] == 12
    assert summary['rejected'] == {
        'away.png': '9x6 board not found', 'corrupt.png': 'unreadable image',
        'missing.png': 'image does not exist',
        'small.png': "image size 306x256 is not the camera calibration's 612x512"}
    found = read_hand_eye(out)
    assert found.translation_error_mm(TRUTH.hand_eye) < TOLERANCE_MM[method]
    assert found.rotation_error_deg(TRUTH.hand_eye) < TOLERANCE_DEG[method]
    # the paper's residual: mean bHt difference over pose pairs; noise-free robot poses
    # leave only the image noise, far under the paper's 1.42 mm / 0.0049 rad
    assert 0.0 < summary['residual_translation_mm'] < 1.5
    assert 0.0 < summary['residual_rotation_rad'] < 0.01
    if method == 'tsai':
        assert summary['warnings'] == [w[len('warning: '):] for w in stderr.splitlines()]
        assert 'singular' in stderr and re.search(r'turned 1(79|80)\.\d deg', stderr)
    else:
        assert 'warning' not in stderr and not summary['warnings']


def test_hand_eye_text_output_names_the_skipped_images(hand_eye_set, capsys):
    _, poses_file, camera_file = hand_eye_set
    code, stdout, _ = run_cli(hand_eye_args(poses_file, camera_file), capsys)
    assert code == 0
    assert 'camera in tcp (gHe, tsai)' in stdout and '(12 poses)' in stdout
    for line in ('not used: away.png: 9x6 board not found', 'not used: corrupt.png',
                 'not used: missing.png: image does not exist', 'not used: small.png'):
        assert line in stdout


def test_board_orientation_is_fixed_by_the_black_corner_square(renderer):
    # rolled 180 deg about the optical axis: the board appears upside down
    camera = look_at(TARGET.centre_in_base_mm() + [20.0, -30.0, 330.0],
                     TARGET.centre_in_base_mm(), 180.0)
    image = renderer.render(camera)
    corners = find_board_corners(image, TARGET.board)
    truth = renderer.project_corners(camera)
    oriented = orient_board_corners(image, corners, TARGET.board)
    assert np.linalg.norm(oriented.reshape(-1, 2) - truth, axis=1).max() < 0.5
    flipped = orient_board_corners(image, corners[::-1].copy(), TARGET.board)
    np.testing.assert_allclose(flipped, oriented)
    view = board_pose_from_image(image, TARGET.board, 20.0, CameraCalibration(
        CAMERA.camera_matrix, CAMERA.dist_coeffs, CAMERA.size))
    truth_pose = camera.inverse() @ TARGET.pose_in_base
    got = Pose.from_matrix(view.target_in_camera)
    assert got.translation_error_mm(truth_pose) < 1.0
    assert got.rotation_error_deg(truth_pose) < 0.3
    assert view.reprojection_rms_px < 0.3


def test_symmetric_board_is_refused_for_hand_eye(hand_eye_set, capsys):
    _, poses_file, camera_file = hand_eye_set
    args = hand_eye_args(poses_file, camera_file)
    args[args.index('9x6')] = '8x6'
    code, _, stderr = run_cli(args, capsys)
    assert code == 2 and 'turned 180 deg' in stderr and '9x6' in stderr


def test_weak_and_degenerate_motion_from_images(renderer, tmp_path, capsys):
    rng = np.random.default_rng(5)
    # six views within a few degrees of each other: the motion warnings, and a result
    # whose residual (tens of mm) refuses it, with the figure; --force writes it anyway
    weak = [tcp_for(p) for p in viewing_camera_poses(TARGET, 6, rng, max_tilt_deg=5.0,
                                                     max_roll_deg=4.0, camera=CAMERA)]
    poses_file = write_hand_eye_dataset(tmp_path / 'weak', renderer, TRUTH.hand_eye, weak, rng)
    camera_file = tmp_path / 'camera_info.yaml'
    write_camera_info(camera_file, CameraCalibration(CAMERA.camera_matrix, CAMERA.dist_coeffs,
                                                     CAMERA.size))
    weak_out = tmp_path / 'weak_hand_eye.yaml'
    code, _, stderr = run_cli(hand_eye_args(poses_file, camera_file, '--out', str(weak_out)),
                              capsys)
    assert code == 2 and not weak_out.exists()
    assert re.search(r'refused, nothing written: residual over pose pairs \d+\.\d\d mm', stderr)
    code, _, stderr = run_cli(hand_eye_args(poses_file, camera_file, '--out', str(weak_out),
                                            '--force'), capsys)
    assert code == 0 and weak_out.exists()
    assert 'warning: only 6 poses' in stderr
    assert 'warning: little rotation between poses' in stderr
    # the camera only translated: the rotation is not observable, nothing is written
    base = viewing_camera_poses(TARGET, 1, rng, max_tilt_deg=0.0, max_roll_deg=0.0)[0]
    shifted = [Pose(base.position_mm + rng.uniform(-40, 40, 3), base.quaternion_xyzw)
               for _ in range(6)]
    poses_file = write_hand_eye_dataset(tmp_path / 'still', renderer, TRUTH.hand_eye,
                                        [tcp_for(p) for p in shifted], rng)
    out = tmp_path / 'hand_eye.yaml'
    code, _, stderr = run_cli(hand_eye_args(poses_file, camera_file, '--out', str(out)), capsys)
    assert code == 2 and 'not observable' in stderr
    assert not out.exists()


def test_hand_eye_with_no_usable_image_names_every_one(renderer, tmp_path, capsys):
    folder = tmp_path / 'bad'
    folder.mkdir()
    (folder / 'a.png').write_bytes(b'junk')
    rows = [{'tcp': [500.0, 0.0, 400.0, 0.0, 90.0, 0.0], 'image': 'a.png'},
            {'tcp': [500.0, 10.0, 400.0, 10.0, 90.0, 0.0], 'image': 'b.png'}]
    (folder / 'poses.yaml').write_text(yaml.safe_dump({'poses': rows}))
    camera_file = tmp_path / 'camera_info.yaml'
    write_camera_info(camera_file, CameraCalibration(CAMERA.camera_matrix, CAMERA.dist_coeffs,
                                                     CAMERA.size))
    code, _, stderr = run_cli(hand_eye_args(folder / 'poses.yaml', camera_file), capsys)
    assert code == 2
    assert '0 pose(s)' in stderr
    assert 'not used: a.png: unreadable image' in stderr
    assert 'not used: b.png: image does not exist' in stderr
    args = hand_eye_args(folder / 'poses.yaml', camera_file)
    del args[args.index('--camera'):args.index('--camera') + 2]
    code, _, stderr = run_cli(args, capsys)
    assert code == 2 and 'need --board, --square and --camera' in stderr


# --- camera calibration -----------------------------------------------------------------

@pytest.fixture(scope='module')
def camera_images(renderer, tmp_path_factory):
    """15 views of the board with the true (binned) paper camera, plus images that do not fit."""
    folder = tmp_path_factory.mktemp('camera')
    rng = np.random.default_rng(11)
    views = viewing_camera_poses(TARGET, 15, rng, distance_mm=(280.0, 420.0),
                                 max_tilt_deg=40.0, aim_spread_mm=90.0, camera=CAMERA)
    for i, camera in enumerate(views):
        cv2.imwrite(str(folder / f'view_{i:02d}.png'), renderer.render(camera, rng))
    # a frame from another camera mode (half the size), a frame without the board, a
    # corrupt file, and a frame whose pixels were stretched 20 % sideways (no pose fits)
    cv2.imwrite(str(folder / 'x_half.png'), cv2.resize(renderer.render(views[0]), None,
                                                         fx=0.5, fy=0.5))
    cv2.imwrite(str(folder / 'x_blank.png'), np.full((CAMERA.height, CAMERA.width), 90,
                                                     np.uint8))
    (folder / 'x_corrupt.png').write_bytes(b'not an image')
    (folder / 'notes.txt').write_text('not an image file: ignored')
    frame = renderer.render(views[3], rng)
    stretch = np.array([[1.2, 0.0, -0.2 * CAMERA.cx], [0.0, 1.0, 0.0]])
    cv2.imwrite(str(folder / 'x_stretched.png'),
                cv2.warpAffine(frame, stretch, (CAMERA.width, CAMERA.height),
                               borderValue=90))
    return folder


def test_camera_calibration_cli_recovers_the_true_intrinsics(camera_images, tmp_path, capsys):
    out = tmp_path / 'camera_info.yaml'
    code, stdout, stderr = run_cli(['calibrate', 'camera', '--images', str(camera_images),
                                    '--board', '9x6', '--square', '20', '--out', str(out),
                                    '--camera-name', 'blackfly', '--json'], capsys)
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary['rejected'].keys() == {'x_half.png', 'x_blank.png', 'x_corrupt.png',
                                          'x_stretched.png'}
    assert summary['rejected']['x_half.png'].startswith('image size (306, 256) differs')
    assert summary['rejected']['x_blank.png'] == '9x6 board not found'
    assert summary['rejected']['x_corrupt.png'] == 'unreadable image'
    assert summary['rejected']['x_stretched.png'].startswith('outlier')
    assert len(summary['per_image_rms_px']) == 15
    assert 0.0 < summary['rms_px'] < 0.2
    # intrinsics within 0.2 % (focal) and 1 px (principal point) of the true camera
    assert summary['fx'] == pytest.approx(CAMERA.fx, rel=2e-3)
    assert summary['fy'] == pytest.approx(CAMERA.fy, rel=2e-3)
    assert summary['cx'] == pytest.approx(CAMERA.cx, abs=1.0)
    assert summary['cy'] == pytest.approx(CAMERA.cy, abs=1.0)
    assert summary['distortion']['k1'] == pytest.approx(CAMERA.distortion[0], abs=0.02)
    # k1, k2, k3 trade off against each other: the whole model (K and distortion) must
    # put the true camera's rays within 0.5 px of where the true model does, over the
    # image but for its outer eighth, which the board views do not reach
    calibration = read_camera_info(out)
    grid = np.stack(np.meshgrid(np.linspace(0, CAMERA.width - 1, 16),
                                np.linspace(0, CAMERA.height - 1, 16)), -1)[2:-2, 2:-2]
    grid = grid.reshape(-1, 1, 2)
    rays = cv2.undistortPoints(grid, CAMERA.camera_matrix, CAMERA.dist_coeffs, R=None, P=None,
                               criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50,
                                         1e-9))
    rays = np.concatenate([rays.reshape(-1, 2), np.ones((len(grid), 1))], axis=1)
    again, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), calibration.camera_matrix,
                                 calibration.distortion)
    assert np.linalg.norm(again.reshape(-1, 2) - grid.reshape(-1, 2), axis=1).max() < 0.5

    # the file is the ROS camera_info YAML (camera_calibration_parsers' keys and shapes)
    document = yaml.safe_load(out.read_text())
    assert list(document) == ['image_width', 'image_height', 'camera_name', 'camera_matrix',
                              'distortion_model', 'distortion_coefficients',
                              'rectification_matrix', 'projection_matrix']
    assert (document['image_width'], document['image_height']) == CAMERA.size
    assert document['camera_name'] == 'blackfly'
    assert document['distortion_model'] == 'plumb_bob'
    for key, shape in (('camera_matrix', (3, 3)), ('distortion_coefficients', (1, 5)),
                       ('rectification_matrix', (3, 3)), ('projection_matrix', (3, 4))):
        assert (document[key]['rows'], document[key]['cols']) == shape
        assert len(document[key]['data']) == shape[0] * shape[1]
    np.testing.assert_allclose(np.reshape(document['projection_matrix']['data'], (3, 4))[:, :3],
                               calibration.camera_matrix)
    np.testing.assert_allclose(document['rectification_matrix']['data'], np.eye(3).ravel())
    # the simulated cell's own reader loads it too
    loaded = camera_from_dict(document, str(out))
    assert (loaded.fx, loaded.cy) == pytest.approx((summary['fx'], summary['cy']))


def test_camera_calibration_text_output_and_missing_images(camera_images, tmp_path, capsys):
    out = tmp_path / 'camera_info.yaml'
    code, stdout, _ = run_cli(['calibrate', 'camera', '--images', str(camera_images),
                               '--board', '9x6', '--square', '20', '--out', str(out)], capsys)
    assert code == 0
    assert 'RMS reprojection error' in stdout and 'over 15 images' in stdout
    assert 'view_07.png:' in stdout
    assert 'not used: x_corrupt.png: unreadable image' in stdout
    assert 'not used: x_blank.png: 9x6 board not found' in stdout
    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'readme.txt').write_text('no images here')
    code, _, stderr = run_cli(['calibrate', 'camera', '--images', str(empty), '--board', '9x6',
                               '--square', '20', '--out', str(tmp_path / 'x.yaml')], capsys)
    assert code == 2 and 'no image files' in stderr
    assert not (tmp_path / 'x.yaml').exists()
