"""Collecting calibration views on a cell: the robot moves the camera over a board and takes frames.

``weld calibrate collect`` drives a running graph (a real cell or the
simulated one, the same interfaces): for each planned view it moves the TCP
through the RSI bridge (``/rsi/move_linear``), triggers the camera
(``/camera/trigger``), takes the frame that comes after it
(``/camera/image_raw``) and writes it with the TCP the controller reported at
the move's end, in the poses-file layout ``weld calibrate hand-eye --poses``
reads. The views (:func:`plan_tcp_views`) are planned from the board's pose in
base and the NOMINAL hand-eye and camera (good to millimetres and a few
pixels: enough to keep the board in the image); the calibrations then measure
what they really are.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import Pose
from weld_localization.calibration_views import CheckerboardTarget, viewing_camera_poses
from weld_localization.camera_calibration import CameraCalibration


class CollectError(WeldError):
    """The views could not be collected (the message names the view and why)."""


class _Intrinsics:
    """A camera calibration as :func:`viewing_camera_poses` checks views against it."""

    def __init__(self, camera: CameraCalibration) -> None:
        self.camera_matrix = camera.camera_matrix
        self.dist_coeffs = camera.distortion
        self.width, self.height = camera.image_size


def plan_tcp_views(target: CheckerboardTarget, hand_eye: Pose, camera: CameraCalibration,
                   count: int, seed: int = 1, distance_mm: tuple[float, float] = (420.0, 520.0),
                   max_tilt_deg: float = 25.0, max_roll_deg: float = 60.0,
                   min_clearance_mm: float = 60.0) -> list[Pose]:
    """TCP poses (base, mm) from which the camera sees the whole board, from varied directions.

    Args:
        target: The board and its pose in base.
        hand_eye: Camera optical frame in the TCP frame (gHe, nominal), mm.
        camera: The camera's (nominal) intrinsics and image size.
        count: Number of views (10 or more for a hand-eye calibration).
        seed: Seed of the view directions.
        distance_mm: Range of camera-to-board distances, mm (an eye-in-hand camera
            mounted up the wire axis has the torch between it and the board).
        max_tilt_deg: Largest angle between a view and the board normal, deg.
        max_roll_deg: Largest roll about the optical axis, deg.
        min_clearance_mm: Least height of the TCP above the board's face, mm.

    Raises:
        CollectError: No view keeps the TCP that clear (the board too close for the mount).
    """
    rng = np.random.default_rng(seed)
    to_tcp = hand_eye.inverse()
    to_board = target.pose_in_base.inverse()
    views: list[Pose] = []
    for _ in range(200 * count):
        try:
            (view,) = viewing_camera_poses(target, 1, rng, distance_mm=distance_mm,
                                           max_tilt_deg=max_tilt_deg, max_roll_deg=max_roll_deg,
                                           camera=_Intrinsics(camera), margin_px=40.0)
        except ValueError as exc:
            raise CollectError(str(exc)) from None
        tcp = view @ to_tcp
        # the face looks along -Z of {T}: height above it is -z
        if -to_board.transform_points(tcp.position_mm[None])[0, 2] >= min_clearance_mm:
            views.append(tcp)
            if len(views) == count:
                return views
    raise CollectError(f'no view {distance_mm[0]:g}-{distance_mm[1]:g} mm from the board keeps '
                       f'the TCP {min_clearance_mm:g} mm above it')


class Collector:
    """The graph's robot and camera as the collection uses them (a client node of its own).

    Args:
        node: An rclpy node spinning on some executor (its clients are created here).
        speed_mm_s: Speed of the moves between views, mm/s.
        acceleration_mm_s2: Their acceleration, mm/s^2.
        timeout_s: Longest wall-clock wait for one move, trigger or frame, s.
    """

    def __init__(self, node, speed_mm_s: float = 50.0, acceleration_mm_s2: float = 200.0,
                 timeout_s: float = 120.0) -> None:
        from rclpy.qos_overriding_options import QoSOverridingOptions
        from sensor_msgs.msg import Image
        from std_srvs.srv import Trigger

        from weld_core.action_client import ThreadSafeActionClient
        from weld_core.qos import IMAGE_QOS
        from weld_interfaces.action import MoveLinear

        self._node = node
        self._speed_mm_s = speed_mm_s
        self._acceleration_mm_s2 = acceleration_mm_s2
        self._timeout_s = timeout_s
        self._move = ThreadSafeActionClient(node, MoveLinear, '/rsi/move_linear')
        self._trigger = node.create_client(Trigger, '/camera/trigger')
        self._lock = threading.Condition()
        self._frames: list = []
        self.moved_until = None             # the last move's last cycle (builtin Time)
        node.create_subscription(Image, '/camera/image_raw', self._on_image, IMAGE_QOS,
                                 qos_overriding_options=QoSOverridingOptions
                                 .with_default_policies())

    def _on_image(self, msg) -> None:
        with self._lock:
            self._frames.append(msg)
            del self._frames[:-2]
            self._lock.notify_all()

    def _wait(self, future, what: str):
        deadline = time.monotonic() + self._timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise CollectError(f'{what}: no answer within {self._timeout_s:.0f} s')
            time.sleep(0.01)
        return future.result()

    def move_to(self, tcp: Pose, what: str) -> Pose:
        """Move the TCP there; the pose the controller reports at the move's end (base, mm)."""
        from weld_core.conversions import msg_to_pose, pose_to_stamped
        from weld_interfaces.action import MoveLinear

        if not self._move.wait_for_server(timeout_sec=10.0):
            raise CollectError('the RSI bridge action /rsi/move_linear is not available')
        goal = MoveLinear.Goal(target=pose_to_stamped(tcp, 'base',
                                                      self._node.get_clock().now().to_msg()),
                               speed=self._speed_mm_s * 1e-3,
                               acceleration=self._acceleration_mm_s2 * 1e-3)
        handle = self._wait(self._move.send_goal_async(goal), f'{what}: sending the move')
        if not handle.accepted:
            raise CollectError(f'{what}: the bridge rejected the move')
        try:
            result = self._wait(handle.get_result_async(), f'{what}: the move').result
        except BaseException:
            handle.cancel_goal_async()      # a timeout or Ctrl-C: the robot ramps down
            raise
        if not result.success:
            raise CollectError(f'{what}: move failed: {result.message}')
        self.moved_until = result.finished
        return msg_to_pose(result.final_pose.pose)

    def take_frame(self, what: str) -> np.ndarray:
        """Trigger the camera; the frame that came after the trigger (mono8 or bgr8 array)."""
        from std_srvs.srv import Trigger

        from weld_core.conversions import image_to_array

        if not self._trigger.wait_for_service(timeout_sec=10.0):
            raise CollectError('the camera trigger /camera/trigger is not available')
        from weld_core.conversions import stamp_to_seconds

        with self._lock:
            seen = self._frames[-1] if self._frames else None
        response = self._wait(self._trigger.call_async(Trigger.Request()), f'{what}: trigger')
        if not response.success:
            raise CollectError(f'{what}: trigger failed: {response.message}')
        # a frame exposed at rest: after the trigger, stamped at or after the move's end
        not_before_s = stamp_to_seconds(self.moved_until) if self.moved_until else 0.0

        def fresh() -> bool:
            return bool(self._frames) and self._frames[-1] is not seen and \
                stamp_to_seconds(self._frames[-1].header.stamp) >= not_before_s

        with self._lock:
            if not self._lock.wait_for(fresh, self._timeout_s):
                raise CollectError(f'{what}: no frame on /camera/image_raw within '
                                   f'{self._timeout_s:.0f} s of the trigger')
            frame = self._frames[-1]
        return image_to_array(frame)


def _check_new_folder(out: Path) -> None:
    if out.is_dir() and (any(out.glob('view_*.png')) or (out / 'poses.yaml').exists()):
        raise CollectError(f'{out} already holds a data set: give a new folder')


def collect_views(collector: Collector, tcp_poses: list[Pose], folder: str | Path,
                  say: Callable[[str], None] = print) -> Path:
    """Move to each view, take a frame there and write the data set.

    Layout: ``folder/view_NNN.png`` and ``folder/poses.yaml`` (the TCP reported
    at each view, as :func:`weld_localization.hand_eye.read_pose_file` reads).

    Returns:
        The poses file.

    Raises:
        CollectError: A move, trigger or frame failed (nothing is written for that
            view; the views before it are kept on disk, the poses file is not).
    """
    from weld_localization.hand_eye import write_pose_file

    out = Path(folder)
    _check_new_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for index, tcp in enumerate(tcp_poses):
        what = f'view {index + 1}/{len(tcp_poses)}'
        reached = collector.move_to(tcp, what)
        image = collector.take_frame(what)
        name = f'view_{index:03d}.png'
        if not cv2.imwrite(str(out / name), image):
            raise CollectError(f'{what}: cannot write {out / name}')
        rows.append((reached, name))
        say(f'{what}: TCP {", ".join(f"{v:.1f}" for v in reached.to_kuka())}')
    return write_pose_file(out / 'poses.yaml', rows)


def _truth_report(camera: CameraCalibration, hand_eye: Pose, truth_dir: Path) -> dict:
    """The calibrations against a truth folder (the simulator's): px, mm, deg."""
    from weld_localization.camera_calibration import read_camera_info
    from weld_localization.hand_eye import read_hand_eye

    true_camera = read_camera_info(truth_dir / 'camera_info.yaml')
    true_hand_eye = read_hand_eye(truth_dir / 'hand_eye.yaml')
    k, t = camera.camera_matrix, true_camera.camera_matrix
    return {'fx_px': float(k[0, 0] - t[0, 0]), 'fy_px': float(k[1, 1] - t[1, 1]),
            'cx_px': float(k[0, 2] - t[0, 2]), 'cy_px': float(k[1, 2] - t[1, 2]),
            'hand_eye_translation_mm': hand_eye.translation_error_mm(true_hand_eye),
            'hand_eye_rotation_deg': hand_eye.rotation_error_deg(true_hand_eye)}


def run_collection(args, say: Callable[[str], None] = print) -> dict:
    """``weld calibrate collect``: plan, collect, calibrate camera then hand-eye, report.

    Args:
        args: The command's arguments (target, out, count, seed, hand_eye, camera,
            speed, method, truth, force).
        say: Progress output.

    Returns:
        The summary (``written``: both files written).

    Raises:
        WeldError: A file is unreadable, a view could not be collected, or a
            calibration failed (the message says which).
    """
    from weld_core.node_runner import client_node
    from weld_localization.calibration_views import load_target
    from weld_localization.camera_calibration import (calibrate_camera_from_directory,
                                                      camera_verdict, read_camera_info,
                                                      write_camera_info)
    from weld_localization.cli import _gate
    from weld_localization.hand_eye import (calibrate_hand_eye, hand_eye_verdict, read_hand_eye,
                                            read_pose_file, resolve_records, write_hand_eye)

    target = load_target(args.target)
    nominal_camera = read_camera_info(args.camera)
    nominal_hand_eye = read_hand_eye(args.hand_eye)
    tcp_poses = plan_tcp_views(target, nominal_hand_eye, nominal_camera, args.count, args.seed)
    out = Path(args.out)
    _check_new_folder(out)          # before anything moves
    with client_node('weld_calibrate') as node:
        collector = Collector(node, speed_mm_s=args.speed)
        say(f'collecting {len(tcp_poses)} views of the {target.columns}x{target.rows} board '
            f'into {out}')
        poses_file = collect_views(collector, tcp_poses, out, say)

    board = target.board
    camera = calibrate_camera_from_directory(out, board, target.square_mm)
    summary = {'views': len(tcp_poses), 'poses_file': str(poses_file),
               'camera': camera.to_dict(), 'written': False}
    say(f'camera: fx {camera.camera_matrix[0, 0]:.2f} fy {camera.camera_matrix[1, 1]:.2f} '
        f'cx {camera.camera_matrix[0, 2]:.2f} cy {camera.camera_matrix[1, 2]:.2f} px, '
        f'RMS {camera.rms_px:.3f} px over {len(camera.per_image_rms_px)} views')
    if not _gate('collect', *camera_verdict(camera), args.force):
        return summary
    gripper, views, skipped = resolve_records(read_pose_file(poses_file), board,
                                              target.square_mm, camera)
    hand_eye = calibrate_hand_eye(gripper, views, args.method)
    summary['hand_eye'] = hand_eye.to_dict()
    summary['skipped'] = skipped
    say(f'hand-eye ({args.method}): residual over pose pairs '
        f'{hand_eye.translation_error_mm:.3f} mm, {hand_eye.rotation_error_rad:.5f} rad '
        f'({hand_eye.motion.poses} poses)')
    for warning in hand_eye.motion.warnings:
        say(f'warning: {warning}')
    if not _gate('collect', *hand_eye_verdict(hand_eye), args.force):
        return summary
    write_camera_info(out / 'camera_info.yaml', camera)
    write_hand_eye(out / 'hand_eye.yaml', hand_eye)
    summary['written'] = True
    say(f'written {out / "camera_info.yaml"} and {out / "hand_eye.yaml"}')
    if args.truth:
        report = _truth_report(camera, hand_eye.camera_in_tcp, Path(args.truth))
        summary['against_truth'] = report
        say('against the truth: fx {fx_px:+.2f} fy {fy_px:+.2f} cx {cx_px:+.2f} cy {cy_px:+.2f} '
            'px; hand-eye {hand_eye_translation_mm:.3f} mm, {hand_eye_rotation_deg:.4f} deg'
            .format(**report))
    return summary
