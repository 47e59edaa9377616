"""Camera renderer: QR corners where the pinhole + distortion model puts them, payloads decode."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from weld_core.frames import Pose
from weld_core.marker_payload import parse_joint_payload
from weld_sim.calibration import CellCalibration
from weld_sim.camera_model import CameraRenderer, CameraSpec
from weld_sim.scene import load_scene

PAPER = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'paper_three_joints.yaml'
CAL = CellCalibration()


@pytest.fixture(scope='module')
def scene():
    return load_scene(PAPER, seed=8)


@pytest.fixture(scope='module')
def renderer(scene):
    return CameraRenderer(scene, CAL.camera, CameraSpec(), seed=1)


def camera_over(joint, lift_mm=30.0, tilt_deg=0.0):
    """The camera with the torch at the paper's initial pose over a joint's marker, lifted."""
    tcp = joint.qr_pose() @ Pose.from_kuka(0.0, 0.0, 0.0, 90.0, 80.0 - tilt_deg, 0.0) \
        @ Pose(np.array([-lift_mm, 0.0, 0.0]))
    return tcp @ CAL.hand_eye


def refined(image, guesses):
    pts = np.asarray(guesses, dtype=np.float32).reshape(-1, 1, 2).copy()
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-3)
    cv2.cornerSubPix(image, pts, (7, 7), (-1, -1), criteria)
    return pts.reshape(-1, 2)


@pytest.mark.parametrize('sequence, lift, tilt', [(1, 30.0, 0.0), (2, 0.0, 8.0), (3, 60.0, -6.0)])
def test_qr_corners_land_where_the_pinhole_model_puts_them(scene, renderer, sequence, lift,
                                                           tilt):
    joint = scene.joint(sequence)
    camera = camera_over(joint, lift, tilt)
    image = renderer.render(camera, np.random.default_rng(0))
    assert image.shape == (2048, 2448) and image.dtype == np.uint8
    text, corners = cv2.QRCodeDetector().detectAndDecode(image)[:2]
    assert parse_joint_payload(text) == (sequence, f'joint_{sequence}')
    expected = renderer.project_points(camera, joint.qr_corners_base_mm())
    # the detector's corners agree to a pixel or so; W3, which has no finder
    # pattern, is the detector's own estimate and is looser
    error = np.linalg.norm(corners.reshape(4, 2) - expected, axis=1)
    assert error[[0, 1, 3]].max() < 2.5 and error[2] < 6.0
    # the three finder-pattern corners W1, W2, W4, refined, agree sub-pixel
    finders = expected[[0, 1, 3]]
    found = refined(image, finders + 1.5)
    assert np.linalg.norm(found - finders, axis=1).max() < 0.35


def test_distortion_is_rendered_not_just_the_pinhole(scene, renderer):
    joint = scene.joint(1)
    # shift the camera so that the marker sits near an image corner, where the
    # paper's k1 = -0.0775 moves points by several pixels
    camera = camera_over(joint, 30.0) @ Pose(np.array([-110.0, -80.0, 0.0]))
    image = renderer.render(camera, None)
    with_distortion = renderer.project_points(camera, joint.qr_corners_base_mm())[[0, 1, 3]]
    e_h_b = camera.inverse().to_matrix()
    rvec, _ = cv2.Rodrigues(e_h_b[:3, :3])
    pinhole, _ = cv2.projectPoints(joint.qr_corners_base_mm().reshape(-1, 1, 3), rvec,
                                   e_h_b[:3, 3], CAL.camera.camera_matrix, np.zeros(5))
    pinhole = pinhole.reshape(-1, 2)[[0, 1, 3]]
    assert np.linalg.norm(pinhole - with_distortion, axis=1).max() > 2.0
    found = refined(image, with_distortion + 1.0)
    assert np.linalg.norm(found - with_distortion, axis=1).max() < 0.35


def test_same_seed_same_frame_and_colour_option(scene, renderer):
    camera = camera_over(scene.joint(1))
    a = renderer.render(camera, np.random.default_rng(5))
    b = renderer.render(camera, np.random.default_rng(5))
    c = renderer.render(camera, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    small = CAL.camera.__class__(width=320, height=256, fx=300.0, fy=300.0, cx=160.0, cy=128.0)
    colour = CameraRenderer(scene, small, CameraSpec(color=True), seed=1).render(
        camera, None)
    assert colour.shape == (256, 320, 3)
