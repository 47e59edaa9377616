"""``weld localize``: the joints in one image, offline (commissioning, replaying a bag).

The same chain as the ``qr_localizer`` node (detect, refine, planar PnP,
bHw = bHg . gHe . eHw) on an image file with a TCP pose given by hand, or on one
frame of a recorded bag with the TCP pose interpolated from the bag's pose topic
at the frame's stamp.
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
from pathlib import Path

import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import Pose

_CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'cell'
POSE_WINDOW = 50   # poses decoded on each side of a frame's stamp (0.2 s at 250 Hz)


class BagFrameError(WeldError):
    """The bag holds no usable image, camera info or TCP pose for the frame asked for."""


def _bag_frame(bag: str, image_topic: str, pose_topic: str, camera_topic: str, index: int,
               pose_tolerance_s: float,
               ) -> tuple[np.ndarray, float, Pose | None, tuple[np.ndarray, np.ndarray,
                                                               tuple[int, int]] | None]:
    """One image of a bag, its stamp, the TCP pose there and the camera info before it.

    Returns:
        ``(image, stamp_s, tcp or None when the bag has no poses, (K, D, size) or None)``.

    Raises:
        BagFrameError: No such image; the pose topic does not cover the stamp.
        BagError: The bag cannot be read.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image

    from weld_bringup.bag import read_bag
    from weld_core.conversions import (camera_info_to_intrinsics, image_to_array, msg_to_pose,
                                       stamp_to_seconds)
    from weld_localization.localization import PoseBuffer

    raw_poses: list[bytes] = []
    infos: list[tuple[float, CameraInfo]] = []
    chosen, count = None, 0
    for message in read_bag(bag, {image_topic, pose_topic, camera_topic}):
        # raw bytes only: decoding every frame, or the 250 Hz poses of a whole job, is slow
        if message.topic == image_topic:
            if index < 0 or count == index:
                chosen = message
            count += 1
        elif message.topic == pose_topic:
            raw_poses.append(message.data)
        elif message.topic == camera_topic:
            msg = deserialize_message(bytes(message.data), CameraInfo)
            infos.append((stamp_to_seconds(msg.header.stamp), msg))
    if chosen is None:
        raise BagFrameError(f'{bag}: {count} image(s) on {image_topic}, none with index {index}')
    image_msg = deserialize_message(bytes(chosen.data), Image)
    stamp = stamp_to_seconds(image_msg.header.stamp)
    tcp = None
    if raw_poses:
        def decoded(i: int) -> PoseStamped:
            return deserialize_message(bytes(raw_poses[i]), PoseStamped)

        # poses are recorded in stamp order: bisect on the stamps, decode a window around
        i = bisect.bisect_left(range(len(raw_poses)), stamp,
                               key=lambda j: stamp_to_seconds(decoded(j).header.stamp))
        buffer = PoseBuffer(capacity=2 * POSE_WINDOW)
        for j in range(max(0, i - POSE_WINDOW), min(len(raw_poses), i + POSE_WINDOW)):
            msg = decoded(j)
            buffer.add(stamp_to_seconds(msg.header.stamp), msg_to_pose(msg.pose))
        try:
            tcp = buffer.pose_at(stamp, pose_tolerance_s)
        except WeldError as exc:
            raise BagFrameError(f'{bag}: {pose_topic}: {exc}') from exc
    before = [msg for info_stamp, msg in infos if info_stamp <= stamp] or [m for _, m in infos]
    camera = camera_info_to_intrinsics(before[-1]) if before else None
    return image_to_array(image_msg), stamp, tcp, camera


def _joint_dict(joint) -> dict:
    x, y, z, a, b, c = joint.joint_in_base.to_kuka()
    return {'sequence_number': joint.sequence_number, 'name': joint.name,
            'marker_type': joint.marker_type, 'marker_size_mm': joint.marker_size_mm,
            'joint_in_base_kuka': [round(v, 4) for v in (x, y, z, a, b, c)],
            'joint_in_base_xyzw': [round(float(v), 8) for v in
                                   joint.joint_in_base.quaternion_xyzw],
            'joint_in_camera_mm': [round(float(v), 4) for v in
                                   joint.joint_in_camera.position_mm],
            'corners_px': np.round(joint.corners_px, 3).tolist(),
            'reprojection_error_px': round(joint.reprojection_error_px, 4),
            'obliquity_deg': round(joint.obliquity_deg, 3), 'ambiguous': joint.ambiguous}


def _localize(args: argparse.Namespace) -> int:
    import cv2

    from weld_localization.camera_calibration import read_camera_info
    from weld_localization.fiducials import detect_markers, load_image, to_gray
    from weld_localization.hand_eye import read_hand_eye
    from weld_localization.localization import (LocalizationSettings, draw_joints,
                                                localize_markers)

    def fail(message: str, rejected: list[str] = ()) -> int:
        print(f'weld localize: error: {message}', file=sys.stderr)
        for reason in rejected:
            print(f'  marker ignored: {reason}', file=sys.stderr)
        return 2

    if (args.image is None) == (args.bag is None):
        return fail('give one image file or --bag')
    source, stamp = args.image or args.bag, None
    try:
        tcp = Pose.from_kuka(*args.tcp) if args.tcp else None
        camera = None
        if args.bag:
            image, stamp, bag_tcp, camera = _bag_frame(
                args.bag, args.image_topic, args.pose_topic, args.camera_info_topic, args.index,
                args.pose_tolerance_s)
            if tcp is None:
                tcp = bag_tcp
            source = f'{args.bag} {args.image_topic}[{args.index}] at {stamp:.3f} s'
        else:
            image = load_image(args.image)
        if tcp is None:
            return fail('no TCP pose: give --tcp X Y Z A B C' +
                        (f' (the bag has no {args.pose_topic})' if args.bag else ''))
        if args.camera or camera is None:
            calibration = read_camera_info(args.camera or _CONFIG / 'camera_info.yaml')
            camera = (calibration.camera_matrix, calibration.distortion, calibration.image_size)
        k, d, size = camera
        gray = to_gray(image)
        if (gray.shape[1], gray.shape[0]) != tuple(size):
            return fail(f'image is {gray.shape[1]}x{gray.shape[0]} px but the camera '
                        f'calibration is for {size[0]}x{size[1]}')
        hand_eye = read_hand_eye(args.hand_eye or _CONFIG / 'hand_eye.yaml')
        found = detect_markers(gray, args.marker_type, args.aruco_dictionary)
        if not found.markers:
            return fail(f'no joint marker in view in {source}', found.rejected)
        settings = LocalizationSettings(
            marker_size_mm=args.marker_size, max_obliquity_deg=args.max_obliquity,
            max_reprojection_error_px=args.max_reprojection_px,
            expected_normal_base=None if args.no_prior else tuple(args.expected_normal))
        joints = localize_markers(found.markers, k, d, tcp, hand_eye, settings)
    except (WeldError, ValueError) as exc:
        return fail(str(exc))
    if args.draw:
        if not cv2.imwrite(args.draw, draw_joints(gray, joints, k, d)):
            return fail(f'could not write {args.draw!r}')
    summary = {'source': source, 'stamp_s': stamp,
               'tcp_kuka': [round(v, 4) for v in tcp.to_kuka()],
               'joints': [_joint_dict(j) for j in joints], 'rejected': found.rejected}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f'{len(joints)} joint(s) in {source}')
    for joint in joints:
        x, y, z, a, b, c = joint.joint_in_base.to_kuka()
        print(f'  {joint.sequence_number} {joint.name or "-"} ({joint.marker_type}): '
              f'X {x:.2f} Y {y:.2f} Z {z:.2f} mm  A {a:.2f} B {b:.2f} C {c:.2f} deg  '
              f'reprojection {joint.reprojection_error_px:.3f} px  '
              f'obliquity {joint.obliquity_deg:.1f} deg'
              + ('  (planar ambiguity decided by the prior)' if joint.ambiguous else ''))
    for reason in found.rejected:
        print(f'  marker ignored: {reason}')
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``localize``."""
    parser = subparsers.add_parser(
        'localize', help='joints in one image file or bag frame, offline',
        description='Locate the joints (QR or ArUco/AprilTag markers) in one image: '
                    'bHw = bHg . gHe . eHw, printed as KUKA X Y Z A B C in base.')
    parser.add_argument('image', nargs='?', help='image file (or use --bag)')
    parser.add_argument('--bag', help='a recorded bag: use one of its camera frames')
    parser.add_argument('--index', type=int, default=-1,
                        help='which frame of the bag (0 = first, -1 = last; default -1)')
    parser.add_argument('--image-topic', default='/camera/image_raw')
    parser.add_argument('--pose-topic', default='/rsi/tcp_pose',
                        help='TCP poses in the bag (interpolated at the frame stamp)')
    parser.add_argument('--camera-info-topic', default='/camera/camera_info')
    parser.add_argument('--pose-tolerance-s', type=float, default=0.1,
                        help='how far the frame stamp may be outside the recorded poses, s')
    parser.add_argument('--tcp', type=float, nargs=6, metavar=('X', 'Y', 'Z', 'A', 'B', 'C'),
                        help='TCP pose bHg at the image, KUKA mm/deg (overrides the bag)')
    parser.add_argument('--camera', help='camera_info YAML (default: the bag\'s camera info, '
                                         'else config/cell/camera_info.yaml)')
    parser.add_argument('--hand-eye', help='hand-eye YAML (default config/cell/hand_eye.yaml)')
    parser.add_argument('--marker-type', default='qr', choices=['qr', 'aruco', 'both'])
    parser.add_argument('--aruco-dictionary', default='DICT_4X4_50')
    parser.add_argument('--marker-size', type=float, default=60.1,
                        help='marker edge without quiet zone, mm (default 60.1)')
    parser.add_argument('--max-obliquity', type=float, default=60.0, help='deg (default 60)')
    parser.add_argument('--max-reprojection-px', type=float, default=3.0)
    parser.add_argument('--expected-normal', type=float, nargs=3, default=[0.0, 0.0, 1.0],
                        metavar=('X', 'Y', 'Z'),
                        help='plate normal in base deciding the planar ambiguity (default +Z)')
    parser.add_argument('--no-prior', action='store_true',
                        help='decide the planar ambiguity by reprojection error only')
    parser.add_argument('--draw', help='write the detections drawn into this image file')
    parser.add_argument('--json', action='store_true', help='print the result as JSON')
    parser.set_defaults(func=_localize)
