"""Benchmark of workpiece localisation on synthetic 5 MP images with known truth.

Prints JSON: vision-only marker pose error (camera frame, and base frame through
a hand-eye calibrated at the paper's noise level) for QR and ArUco over random
placements within +/-10 deg at about 350 mm, the hand-eye residual, and the time
per 5 MP image (2448x2048); and the commissioning chain from checkerboard images:
30 views rendered by the simulated eye-in-hand camera (true intrinsics and mount),
camera calibration from them, then hand-eye calibration (every OpenCV method)
from the same images, with exact TCP poses and with TCP poses carrying robot
errors. Run:

    .venv/bin/python bench/bench_localization.py [--placements 50] [--seed 0]
        [--board-views 30] [--robot-error-mm 0.5] [--robot-error-deg 0.05]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import cv2
import numpy as np

from weld_core.frames import Pose, homogeneous
from weld_localization.fiducials import detect_aruco_markers, detect_qr_codes
from weld_localization.hand_eye import calibrate_hand_eye
from weld_localization.localization import LocalizationSettings, localize_markers
from weld_localization.synthetic import (PinholeRenderer, aruco_texture, look_at_marker,
                                         qr_texture)

# the paper's camera (Blackfly 5 MP): K in px, plumb_bob k1, k2, k3
K = np.array([[2359.7, 0.0, 1187.1], [0.0, 2358.2, 1031.5], [0.0, 0.0, 1.0]])
D = np.array([-0.0775, 0.0987, 0.0, 0.0, -0.0093])
SIZE = (2448, 2048)
M = 60.1
CAMERA_IN_TCP = Pose.from_matrix(np.array([[0.0317, -0.0028, 0.9995, -236.5988],
                                           [0.4691, 0.8831, -0.0124, -48.9340],
                                           [-0.8826, 0.4693, 0.0293, -18.4055],
                                           [0, 0, 0, 1.0]]))


def hand_eye_at_paper_noise(rng, poses=30, noise_mm=0.6, noise_rad=0.002):
    """Hand-eye calibration from 30 simulated poses with target-pose noise."""
    target_in_base = Pose.from_kuka(600.0, 0.0, 0.0, 10.0, 0.0, 0.0).to_matrix()
    g_h_e = CAMERA_IN_TCP.to_matrix()
    tcp, target = [], []
    for _ in range(poses):
        rotation = cv2.Rodrigues(rng.uniform(-0.4, 0.4, 3))[0] @ \
            Pose.from_kuka(0, 0, 0, 0, 90, 0).rotation
        g = homogeneous(rotation, [550 + rng.uniform(-80, 80), rng.uniform(-80, 80),
                                   450 + rng.uniform(-50, 50)])
        t = np.linalg.inv(g_h_e) @ np.linalg.inv(g) @ target_in_base
        noise = homogeneous(cv2.Rodrigues(rng.normal(0, noise_rad, 3))[0],
                            rng.normal(0, noise_mm, 3))
        tcp.append(g)
        target.append(t @ noise)
    results = {}
    for method in ('tsai', 'park', 'horaud', 'andreff', 'daniilidis'):
        r = calibrate_hand_eye(tcp, target, method)
        results[method] = {
            'residual_translation_mm': round(r.translation_error_mm, 4),
            'residual_rotation_rad': round(r.rotation_error_rad, 5),
            'gHe_error_mm': round(r.camera_in_tcp.translation_error_mm(CAMERA_IN_TCP), 3),
            'gHe_error_deg': round(r.camera_in_tcp.rotation_error_deg(CAMERA_IN_TCP), 4)}
    return calibrate_hand_eye(tcp, target, 'tsai').camera_in_tcp, results


def hand_eye_from_images(rng, views=30, robot_error_mm=0.5, robot_error_deg=0.05):
    """Camera then hand-eye calibration from checkerboard images of the simulated cell.

    The simulated camera (TRUE intrinsics of config/cell/sim_truth, the true mount)
    renders a 9x6, 20 mm board from ``views`` TCP poses; the intrinsics are
    calibrated from those images, then gHe from the same images with the TCP poses
    as the controller reports them: exact, and with a robot error (per-axis normal,
    ``robot_error_mm`` and ``robot_error_deg`` sigma) like an uncompensated arm's.
    """
    from scipy.spatial.transform import Rotation

    from weld_localization.camera_calibration import calibrate_camera
    from weld_localization.hand_eye import board_pose_from_image
    from weld_sim.calibration import config_dir, load_cell
    from weld_sim.calibration_target import CheckerboardTarget, TargetCamera, viewing_camera_poses

    truth = load_cell(config_dir() / 'cell' / 'sim_truth')
    target = CheckerboardTarget(columns=9, rows=6, square_mm=20.0)
    camera = TargetCamera(target, truth.camera, seed=0)
    cameras = viewing_camera_poses(target, views, rng, distance_mm=(300.0, 420.0),
                                   max_tilt_deg=35.0, max_roll_deg=90.0, aim_spread_mm=60.0,
                                   camera=truth.camera)
    tcp = [c @ truth.hand_eye.inverse() for c in cameras]
    images, render_s, detect_s = {}, [], []
    for i, pose in enumerate(cameras):
        started = time.perf_counter()
        images[f'view_{i:02d}'] = camera.render(pose, rng)
        render_s.append(time.perf_counter() - started)
    calibration = calibrate_camera(images, target.board, target.square_mm)
    k, tk = calibration.camera_matrix, truth.camera.camera_matrix
    gripper, boards = [], []
    for pose, image in zip(tcp, images.values()):
        started = time.perf_counter()
        view = board_pose_from_image(image, target.board, target.square_mm, calibration)
        detect_s.append(time.perf_counter() - started)
        if view is not None:
            gripper.append(pose)
            boards.append(view.target_in_camera)
    told = []
    for pose in gripper:
        delta = Rotation.from_rotvec(np.radians(rng.normal(0, robot_error_deg, 3))).as_matrix()
        shift = rng.normal(0, robot_error_mm, 3)
        told.append(Pose.from_matrix(homogeneous(pose.rotation @ delta, pose.position_mm + shift)))
    report = {
        'views': views, 'board': '9x6 x 20 mm', 'used': len(boards),
        'camera_calibration': {
            'rms_px': round(calibration.rms_px, 4), 'paper_rms_px': 0.2727,
            'fx_fy_cx_cy_error_px': [round(float(v), 3) for v in
                                     (k[0, 0] - tk[0, 0], k[1, 1] - tk[1, 1],
                                      k[0, 2] - tk[0, 2], k[1, 2] - tk[1, 2])],
            'distortion': [round(float(v), 5) for v in calibration.distortion],
            'true_distortion': list(truth.camera.distortion)},
        'render_s_per_5mp_image_median': round(float(np.median(render_s)), 3),
        'board_pose_s_per_5mp_image': {'median': round(float(np.median(detect_s)), 3),
                                       'max': round(float(np.max(detect_s)), 3)},
        'robot_error_sigma': {'mm': robot_error_mm, 'deg': robot_error_deg},
    }
    for label, poses in (('exact_tcp', gripper), ('tcp_with_robot_error', told)):
        report[label] = {}
        for method in ('tsai', 'park', 'horaud', 'andreff', 'daniilidis'):
            r = calibrate_hand_eye([p.to_matrix() for p in poses], boards, method)
            report[label][method] = {
                'residual_translation_mm': round(r.translation_error_mm, 4),
                'residual_rotation_rad': round(r.rotation_error_rad, 5),
                'gHe_error_mm': round(r.camera_in_tcp.translation_error_mm(truth.hand_eye), 3),
                'gHe_error_deg': round(r.camera_in_tcp.rotation_error_deg(truth.hand_eye), 4),
                'warnings': r.motion.warnings}
    return report


def stats(values):
    a = np.asarray(values, dtype=float)
    return {'mean': round(float(a.mean()), 4), 'max': round(float(a.max()), 4),
            'p95': round(float(np.percentile(a, 95)), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--placements', type=int, default=50)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--board-views', type=int, default=30,
                        help='checkerboard views for the calibration chain (0: skip it)')
    parser.add_argument('--robot-error-mm', type=float, default=0.5)
    parser.add_argument('--robot-error-deg', type=float, default=0.05)
    parser.add_argument('--only-images', action='store_true',
                        help='run only the calibration chain from images')
    args = parser.parse_args()
    if args.only_images:
        # seed + 1, as in the full run, so that both give the same figures
        chain = hand_eye_from_images(np.random.default_rng(args.seed + 1), args.board_views,
                                     args.robot_error_mm, args.robot_error_deg)
        print(json.dumps(chain, indent=2))
        return
    rng = np.random.default_rng(args.seed)
    estimated_hand_eye, hand_eye = hand_eye_at_paper_noise(rng)
    renderer = PinholeRenderer(K, D, SIZE)
    tcp = Pose.from_kuka(450.0, 0.0, 420.0, 0.0, 90.0, 0.0)
    base_to_camera = tcp.to_matrix() @ CAMERA_IN_TCP.to_matrix()
    settings = LocalizationSettings(marker_size_mm=M, expected_normal_base=None)
    textures = {'qr': qr_texture(1, 'J1', M, module_px=20), 'aruco': aruco_texture(1, M)}
    errors = {k: {'camera_t': [], 'camera_r': [], 'base_t': [], 'base_r': [], 'time_s': [],
                  'missed': 0, 'ambiguous': 0} for k in textures}
    for i in range(args.placements):
        pose = look_at_marker(350.0 + rng.uniform(-15, 15), rng.uniform(-10, 10),
                              rng.uniform(-10, 10), rng.uniform(-180, 180),
                              tuple(rng.uniform(-60, 60, 2)), M)
        truth_camera = Pose.from_matrix(pose)
        truth_base = Pose.from_matrix(base_to_camera @ pose)
        for kind, texture in textures.items():
            image = renderer.render([(texture, pose)], noise_sigma=2.0, blur_sigma_px=0.8,
                                    seed=i)
            started = time.perf_counter()
            found = detect_qr_codes(image) if kind == 'qr' else detect_aruco_markers(image)
            if not found.markers:
                errors[kind]['missed'] += 1
                continue
            camera = localize_markers(found.markers, K, D, Pose(), Pose(), settings)[0]
            elapsed = time.perf_counter() - started
            base = localize_markers(found.markers, K, D, tcp, estimated_hand_eye, settings)[0]
            e = errors[kind]
            e['time_s'].append(elapsed)
            e['camera_t'].append(camera.joint_in_camera.translation_error_mm(truth_camera))
            e['camera_r'].append(camera.joint_in_camera.rotation_error_deg(truth_camera))
            e['base_t'].append(base.joint_in_base.translation_error_mm(truth_base))
            e['base_r'].append(base.joint_in_base.rotation_error_deg(truth_base))
            e['ambiguous'] += int(camera.ambiguous)
    report = {
        'machine': f'{platform.node()} {platform.machine()} {platform.processor() or ""}'.strip(),
        'opencv': cv2.__version__, 'placements': args.placements, 'seed': args.seed,
        'image_size': list(SIZE), 'marker_size_mm': M,
        'hand_eye_30_poses_noise_0.6mm_0.002rad': hand_eye,
        'paper': {'vision_only_max_mm': 3.0, 'vision_only_max_deg': 5.78,
                  'hand_eye_residual_mm': 1.4181, 'hand_eye_residual_rad': 0.0049},
    }
    if args.board_views:
        report['calibration_from_images'] = hand_eye_from_images(
            np.random.default_rng(args.seed + 1), args.board_views, args.robot_error_mm,
            args.robot_error_deg)
    for kind, e in errors.items():
        report[kind] = {
            'detected': len(e['time_s']), 'missed': e['missed'], 'ambiguous': e['ambiguous'],
            'camera_frame_translation_mm': stats(e['camera_t']),
            'camera_frame_rotation_deg': stats(e['camera_r']),
            'base_frame_translation_mm_with_calibrated_hand_eye': stats(e['base_t']),
            'base_frame_rotation_deg_with_calibrated_hand_eye': stats(e['base_r']),
            'time_per_5mp_image_s': {'median': round(float(np.median(e['time_s'])), 3),
                                     'max': round(float(np.max(e['time_s'])), 3)},
        }
    print(json.dumps(report, indent=2))


if __name__ == '__main__':
    main()
