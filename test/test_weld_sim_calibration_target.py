"""The simulated checkerboard target: corners where the true camera model puts them."""

import cv2
import numpy as np
import yaml

from weld_core.frames import Pose
from weld_sim.calibration import CellCalibration
from weld_sim.calibration_target import (BLACK, WHITE, CheckerboardTarget, TargetCamera,
                                         binned_camera, look_at, viewing_camera_poses,
                                         write_hand_eye_dataset)

TRUTH = CellCalibration()
CAMERA = binned_camera(TRUTH.camera, 3)


def test_texture_has_the_black_square_at_the_first_corner():
    target = CheckerboardTarget(columns=5, rows=4, square_mm=10.0, margin_mm=10.0)
    texture = target.texture(px_per_square=10)
    assert texture.shape == (5 * 10 + 20, 6 * 10 + 20)
    assert texture[15, 15] == BLACK          # outer square at the first inner corner
    assert texture[-16, -16] == WHITE        # the opposite one (5 + 4 odd: asymmetric)
    assert texture[5, 5] == WHITE            # margin
    np.testing.assert_allclose(target.corners_in_target_mm()[[0, 1, 5]],
                               [[0, 0, 0], [10, 0, 0], [0, 10, 0]])


def test_rendered_corners_match_the_true_projection():
    target = CheckerboardTarget()
    camera = TargetCamera(target, CAMERA, seed=1)
    rng = np.random.default_rng(0)
    poses = viewing_camera_poses(target, 4, rng, max_tilt_deg=35.0, camera=CAMERA)
    for pose in poses:
        # the view direction stays within the tilt of the board's face normal
        view = pose.rotation[:, 2]
        assert np.degrees(np.arccos(view @ target.pose_in_base.rotation[:, 2])) < 35.0 + 8.0
        image = camera.render(pose, rng)
        found, corners = cv2.findChessboardCorners(image, target.board)
        assert found
        corners = cv2.cornerSubPix(image, corners, (7, 7), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
        truth = camera.project_corners(pose)
        assert np.linalg.norm(corners.reshape(-1, 2) - truth, axis=1).max() < 0.25
        # the whole board is inside the image
        assert truth.min() > 0 and truth[:, 0].max() < CAMERA.width - 1


def test_binning_keeps_the_rays():
    full = TRUTH.camera
    half = binned_camera(full, 2)
    assert (half.width, half.height) == (full.width // 2, full.height // 2)
    # a sensor point seen at full-res pixel p is at (p + 0.5) / 2 - 0.5 binned: same ray
    full_px = np.array([[100.0, 200.0], [2000.0, 1500.0]])
    rays = cv2.undistortPoints(full_px.reshape(-1, 1, 2), full.camera_matrix, full.dist_coeffs)
    binned_rays = cv2.undistortPoints(((full_px + 0.5) / 2 - 0.5).reshape(-1, 1, 2),
                                      half.camera_matrix, half.dist_coeffs)
    np.testing.assert_allclose(binned_rays, rays, atol=1e-9)


def test_look_at_aims_the_optical_axis():
    pose = look_at(np.array([100.0, 0.0, 300.0]), np.array([0.0, 50.0, 0.0]), 30.0)
    direction = np.array([-100.0, 50.0, -300.0]) / np.linalg.norm([-100.0, 50.0, -300.0])
    np.testing.assert_allclose(pose.rotation[:, 2], direction, atol=1e-12)
    np.testing.assert_allclose(pose.rotation.T @ pose.rotation, np.eye(3), atol=1e-12)


def test_dataset_layout_is_the_poses_file_the_cli_reads(tmp_path):
    target = CheckerboardTarget()
    camera = TargetCamera(target, CAMERA)
    cameras = viewing_camera_poses(target, 2, np.random.default_rng(4), camera=CAMERA)
    tcp = [c @ TRUTH.hand_eye.inverse() for c in cameras]
    told = [Pose(t.position_mm + [0.5, 0.0, 0.0], t.quaternion_xyzw) for t in tcp]
    path = write_hand_eye_dataset(tmp_path / 'set', camera, TRUTH.hand_eye, tcp,
                                  reported_tcp_poses=told)
    rows = yaml.safe_load(path.read_text())['poses']
    assert [r['image'] for r in rows] == ['img_000.png', 'img_001.png']
    assert Pose.from_kuka(*rows[1]['tcp']).translation_error_mm(told[1]) < 1e-5
    image = cv2.imread(str(tmp_path / 'set' / 'img_001.png'), cv2.IMREAD_GRAYSCALE)
    assert image.shape == (CAMERA.height, CAMERA.width)
