"""``weld localize`` offline: the paper's three joints in a frame of the simulated camera.

The frame is rendered with the TRUE cell calibration (config/cell/sim_truth); the
CLI gets the NOMINAL files (config/cell), as in the cell, so the joints come out
within the calibration error of the true marker poses. Once from an image file
with the TCP pose typed in, once from a bag (rosbag2 MCAP, messages serialised
by rclpy) with the pose interpolated from /rsi/tcp_pose at the frame's stamp.
The camera runs 2x2-binned (1224x1024) to keep the test quick.
"""

import json

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message

from conftest import REPO_ROOT
from weld_bringup.bag import BagMessage, write_messages
from weld_core.conversions import (array_to_image, intrinsics_to_camera_info, pose_to_stamped,
                                   seconds_to_stamp)
from weld_core.frames import Pose, homogeneous, kuka_abc_to_matrix
from weld_localization import cli
from weld_localization.camera_calibration import CameraCalibration, write_camera_info
from weld_sim.calibration import load_cell
from weld_sim.calibration_target import binned_camera
from weld_sim.camera_model import CameraRenderer
from weld_sim.scene import load_scene

SCENE = REPO_ROOT / 'config' / 'scenes' / 'paper_three_joints.yaml'
TRUTH = load_cell(REPO_ROOT / 'config' / 'cell' / 'sim_truth')
NOMINAL = load_cell(REPO_ROOT / 'config' / 'cell')
TRUE_CAMERA = binned_camera(TRUTH.camera, 2)
NOMINAL_CAMERA = binned_camera(NOMINAL.camera, 2)


def run_cli(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope='module')
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope='module')
def overview(scene):
    """A TCP pose whose camera looks down at the middle of the three codes from 520 mm."""
    middle = np.mean([j.qr_corners_base_mm().mean(axis=0) for j in scene.joints], axis=0)
    rotation = kuka_abc_to_matrix(90.0, 80.0, 0.0)
    g_h_e = TRUTH.hand_eye.to_matrix()
    position = middle - 520.0 * (rotation @ g_h_e[:3, 2])
    tcp = Pose.from_matrix(homogeneous(rotation, position - rotation @ g_h_e[:3, 3]))
    image = CameraRenderer(scene, TRUE_CAMERA, seed=0).render(tcp @ TRUTH.hand_eye,
                                                              np.random.default_rng(0))
    return tcp, image


@pytest.fixture(scope='module')
def camera_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('cell') / 'camera_info.yaml'
    write_camera_info(path, CameraCalibration(NOMINAL_CAMERA.camera_matrix,
                                              NOMINAL_CAMERA.dist_coeffs, NOMINAL_CAMERA.size))
    return str(path)


def check_joints(summary, scene):
    assert [j['sequence_number'] for j in summary['joints']] == [1, 2, 3]
    for joint in summary['joints']:
        truth = scene.joint(joint['sequence_number']).qr_pose()
        found = Pose.from_kuka(*joint['joint_in_base_kuka'])
        # nominal hand-eye 1.42 mm / 0.0049 rad off at ~520 mm, camera intrinsics off
        assert found.translation_error_mm(truth) < 6.0
        assert found.rotation_error_deg(truth) < 3.0
        assert joint['name'] == f'joint_{joint["sequence_number"]}'
        assert joint['reprojection_error_px'] < 1.0
        assert len(joint['corners_px']) == 4


def test_localize_an_image_file(scene, overview, camera_file, tmp_path, capsys):
    tcp, image = overview
    path = tmp_path / 'frame.png'
    cv2.imwrite(str(path), image)
    drawn = tmp_path / 'drawn.png'
    code, out, err = run_cli(['localize', str(path), '--tcp', *map(str, tcp.to_kuka()),
                              '--camera', camera_file, '--draw', str(drawn), '--json'], capsys)
    assert code == 0, err
    summary = json.loads(out)
    check_joints(summary, scene)
    assert cv2.imread(str(drawn)).shape == image.shape + (3,)


def test_localize_a_bag_frame(scene, overview, tmp_path, capsys):
    tcp, image = overview
    k, d = NOMINAL_CAMERA.camera_matrix, NOMINAL_CAMERA.dist_coeffs
    messages = []
    # the robot moves 20 mm along X between 10.0 and 10.2 s; the frame is at 10.1 s,
    # where it stood at the overview pose
    for i in range(11):
        t = 10.0 + 0.02 * i
        pose = Pose(tcp.position_mm + [200.0 * (t - 10.1), 0.0, 0.0], tcp.quaternion_xyzw)
        msg = pose_to_stamped(pose, 'base', seconds_to_stamp(t))
        messages.append(BagMessage('/rsi/tcp_pose', 'geometry_msgs/msg/PoseStamped',
                                   int(t * 1e9), serialize_message(msg)))
    info = intrinsics_to_camera_info(k, d, NOMINAL_CAMERA.size, seconds_to_stamp(10.1))
    messages.append(BagMessage('/camera/camera_info', 'sensor_msgs/msg/CameraInfo',
                               int(10.1e9), serialize_message(info)))
    for stamp in (10.04, 10.1):   # the last frame is the one at the overview pose
        frame = image if stamp == 10.1 else np.zeros_like(image)
        messages.append(BagMessage('/camera/image_raw', 'sensor_msgs/msg/Image',
                                   int(stamp * 1e9) + 1,
                                   serialize_message(array_to_image(frame,
                                                                    seconds_to_stamp(stamp)))))
    messages.sort(key=lambda m: m.stamp_ns)
    bag = tmp_path / 'bag'
    write_messages(bag, messages)
    # the camera intrinsics come from the bag's camera info, the pose from its poses
    code, out, err = run_cli(['localize', '--bag', str(bag), '--json'], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary['stamp_s'] == pytest.approx(10.1)
    assert Pose.from_kuka(*summary['tcp_kuka']).translation_error_mm(tcp) < 1e-3
    check_joints(summary, scene)
    code, out, _ = run_cli(['localize', '--bag', str(bag)], capsys)
    assert code == 0 and out.startswith('3 joint(s) in')
    assert '  1 joint_1 (qr): X ' in out
    # the first frame is black: no marker, named as such; a frame that is not there
    code, _, err = run_cli(['localize', '--bag', str(bag), '--index', '0'], capsys)
    assert code == 2 and 'no joint marker in view' in err and '[0] at 10.040 s' in err
    code, _, err = run_cli(['localize', '--bag', str(bag), '--index', '5'], capsys)
    assert code == 2 and '2 image(s) on /camera/image_raw, none with index 5' in err


def test_localize_user_errors(overview, camera_file, tmp_path, capsys):
    tcp, image = overview
    kuka = [str(v) for v in tcp.to_kuka()] + ['--camera', camera_file]
    code, _, err = run_cli(['localize', str(tmp_path / 'nope.png'), '--tcp', *kuka], capsys)
    assert code == 2 and 'does not exist' in err
    (tmp_path / 'junk.png').write_bytes(b'junk')
    code, _, err = run_cli(['localize', str(tmp_path / 'junk.png'), '--tcp', *kuka], capsys)
    assert code == 2 and 'not a readable image' in err
    small = tmp_path / 'small.png'
    cv2.imwrite(str(small), cv2.resize(image, None, fx=0.5, fy=0.5))
    code, _, err = run_cli(['localize', str(small), '--tcp', *kuka], capsys)
    assert code == 2 and 'camera calibration is for 1224x1024' in err
    path = tmp_path / 'frame.png'
    cv2.imwrite(str(path), image)
    code, _, err = run_cli(['localize', str(path), '--camera', camera_file], capsys)
    assert code == 2 and 'no TCP pose' in err
    code, _, err = run_cli(['localize', str(path), '--tcp', *kuka, '--max-obliquity', '5'],
                           capsys)
    assert code == 2 and 'from its normal' in err
    code, _, err = run_cli(['localize', str(path), '--tcp', *kuka, '--hand-eye',
                            str(tmp_path / 'none.yaml')], capsys)
    assert code == 2 and 'hand-eye file' in err
    code, _, err = run_cli(['localize', '--tcp', *kuka], capsys)
    assert code == 2 and 'one image file or --bag' in err
