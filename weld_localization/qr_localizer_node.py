"""Node ``qr_localizer``: joint poses in base from the eye-in-hand camera's fiducials.

Subscribes ``/camera/image_raw`` and ``/camera/camera_info`` (IMAGE_QOS) and
``/rsi/tcp_pose`` (PoseStamped, base; buffered so the pose at an image's stamp
is interpolated; with ``camera_trigger_service`` set, only during a request).
Serves ``/localization/localize`` (weld_interfaces/srv/Localize): it waits up
to the request's timeout for an image that arrives after the call, else uses
the latest image (the TCP pose is looked up at that image's stamp, so an older
image is still consistent), and returns every joint ordered by sequence
number. Publishes ``/localization/joints`` (JointLocationArray, LATCHED_QOS)
and ``/localization/debug_image`` (the detections drawn).

The service callback is a coroutine: it waits for the frame without holding
the (single-threaded) executor, so images and poses keep arriving meanwhile.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger
from weld_interfaces.msg import JointLocationArray
from weld_interfaces.srv import Localize

from weld_core.async_wait import wait_until
from weld_core.conversions import (ConversionError, array_to_image, camera_info_to_intrinsics,
                                   image_to_array, msg_to_pose, stamp_to_seconds)
from weld_core.errors import WeldError
from weld_core.frames import Pose
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import IMAGE_QOS, LATCHED_QOS, STATE_QOS
from weld_core.switched_subscription import SwitchedSubscription
from weld_localization.conversions import joints_to_array
from weld_localization.errors import NoMarkerError
from weld_localization.fiducials import detect_markers, to_gray
from weld_localization.hand_eye import read_hand_eye
from weld_localization.localization import (LocalizationSettings, PoseBuffer, draw_joints,
                                            localize_markers)

_MARKER_TYPES = ('qr', 'aruco', 'both')
_REPO_CONFIG = Path(__file__).resolve().parents[1] / 'config'


class QrLocalizerNode(Node):
    """Locates the joints' fiducial markers in base on request."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, overrides)."""
        super().__init__('qr_localizer', **kwargs)
        default_hand_eye = _REPO_CONFIG / 'cell' / 'hand_eye.yaml'
        declare(self, [
            Param('marker_size_mm', 60.1, 'Edge of the dark marker symbol (no quiet zone), mm',
                  5.0, 500.0),
            Param('marker_type', 'qr', 'Fiducials to look for: qr, aruco (aruco_dictionary; '
                  'AprilTag too) or both'),
            Param('aruco_dictionary', 'DICT_4X4_50',
                  'OpenCV dictionary of ArUco/AprilTag markers; the id is the sequence'),
            Param('qr_detector', 'auto', 'QR detector: classic, aruco or auto (both, merged)'),
            Param('hand_eye_file', str(default_hand_eye) if default_hand_eye.is_file() else '',
                  'Hand-eye YAML, camera in the TCP frame (config/cell/hand_eye.yaml, '
                  'weld calibrate hand-eye); empty: use hand_eye_kuka', read_only=True),
            Param('hand_eye_kuka', [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  'gHe, camera in the TCP frame: X Y Z (mm) A B C (deg), when no file',
                  read_only=True),
            Param('max_obliquity_deg', 60.0,
                  'Largest angle between view ray and marker normal, deg', 1.0, 89.0),
            Param('max_reprojection_error_px', 3.0,
                  'Largest RMS reprojection error of a marker, px', 0.01, 100.0),
            Param('ambiguity_ratio', 1.5,
                  'Error ratio above which the better planar solution is taken outright',
                  1.0, 100.0),
            Param('expected_normal_base', [0.0, 0.0, 1.0],
                  'Prior plate normal in base for ambiguous poses (zeros: no prior)'),
            Param('pose_tolerance_s', 0.1,
                  'How far an image stamp may lie outside the buffered TCP poses, s', 0.0, 10.0),
            Param('default_timeout_s', 2.0, 'Wait for a fresh image when the request gives 0, s',
                  0.0, 60.0),
            Param('retrigger_s', 3.0,
                  'Trigger the camera again when no frame came within this long, s', 0.1, 60.0),
            Param('camera_trigger_service', '', 'std_srvs/Trigger service that makes a '
                  'software-triggered camera take a frame, called by localize (empty: the '
                  'camera streams)', read_only=True),
        ])
        self.add_on_set_parameters_callback(self._check_parameters)

        try:
            self._hand_eye = self._load_hand_eye()
        except WeldError as exc:
            self.get_logger().fatal(f'cannot start: {exc}')
            raise SystemExit(2) from exc
        self._lock = threading.Lock()
        self._image: Image | None = None
        self._image_count = 0
        self._camera: tuple[np.ndarray, np.ndarray] | None = None
        self._poses = PoseBuffer(capacity=5000)

        sensors = MutuallyExclusiveCallbackGroup()
        overridable = QoSOverridingOptions.with_default_policies()
        self.create_subscription(Image, '/camera/image_raw', self._on_image, IMAGE_QOS,
                                 callback_group=sensors, qos_overriding_options=overridable)
        self.create_subscription(CameraInfo, '/camera/camera_info', self._on_camera_info,
                                 IMAGE_QOS, callback_group=sensors,
                                 qos_overriding_options=overridable)
        # with a camera trigger, frames come only during a localisation, and so are the
        # poses taken (25-50 Hz of sim time: 500-1 000 callbacks a wall second at 20x)
        self._pose_stream = SwitchedSubscription(self, PoseStamped, '/rsi/tcp_pose',
                                                 self._on_pose, STATE_QOS,
                                                 callback_group=sensors,
                                                 on_start=self._clear_poses)
        self._localizing = 0
        self._joints_pub = self.create_publisher(JointLocationArray, '/localization/joints',
                                                 LATCHED_QOS)
        self._debug_pub = self.create_publisher(Image, '/localization/debug_image', IMAGE_QOS)
        self._service_group = ReentrantCallbackGroup()
        trigger = self.get_parameter('camera_trigger_service').value
        self._trigger = (self.create_client(Trigger, trigger, callback_group=self._service_group)
                         if trigger else None)
        self.create_service(Localize, '/localization/localize', self._on_localize,
                            callback_group=self._service_group)
        if self._trigger is None:
            self._pose_stream.switch(True)      # frames come all the time: so must their poses
        x, y, z, a, b, c = self._hand_eye.to_kuka()
        self.get_logger().info(f'qr_localizer ready; gHe X {x:.1f} Y {y:.1f} Z {z:.1f} mm '
                               f'A {a:.2f} B {b:.2f} C {c:.2f} deg')

    # --- parameters ---------------------------------------------------------------

    def _check_parameters(self, parameters) -> SetParametersResult:
        for p in parameters:
            if p.name == 'marker_type' and p.value not in _MARKER_TYPES:
                return SetParametersResult(successful=False,
                                           reason=f'marker_type must be one of {_MARKER_TYPES}')
            if p.name == 'qr_detector' and p.value not in ('classic', 'aruco', 'auto'):
                return SetParametersResult(successful=False,
                                           reason='qr_detector must be classic, aruco or auto')
            if p.name == 'aruco_dictionary' and not hasattr(
                    cv2.aruco, p.value.upper() if p.value.upper().startswith('DICT_')
                    else 'DICT_' + p.value.upper()):
                return SetParametersResult(successful=False,
                                           reason=f'unknown ArUco dictionary {p.value!r}')
            if p.name == 'expected_normal_base' and len(p.value) != 3:
                return SetParametersResult(successful=False,
                                           reason='expected_normal_base needs 3 values')
        return SetParametersResult(successful=True)

    def _load_hand_eye(self) -> Pose:
        path = self.get_parameter('hand_eye_file').value
        if path:
            pose = read_hand_eye(path)   # a bad file stops the node at start with its reason
            self.get_logger().info(f'hand-eye from {path}')
            return pose
        values = list(self.get_parameter('hand_eye_kuka').value)
        if len(values) != 6:
            raise WeldError(f'hand_eye_kuka needs 6 values X Y Z A B C, got {len(values)}')
        if not any(values):
            self.get_logger().warn('no hand_eye_file and hand_eye_kuka all zero: camera at TCP')
        return Pose.from_kuka(*values)

    def _settings(self) -> LocalizationSettings:
        normal = list(self.get_parameter('expected_normal_base').value)
        return LocalizationSettings(
            marker_size_mm=self.get_parameter('marker_size_mm').value,
            max_obliquity_deg=self.get_parameter('max_obliquity_deg').value,
            max_reprojection_error_px=self.get_parameter('max_reprojection_error_px').value,
            ambiguity_ratio=self.get_parameter('ambiguity_ratio').value,
            expected_normal_base=tuple(normal) if any(normal) else None)

    # --- inputs -------------------------------------------------------------------

    def _on_image(self, msg: Image) -> None:
        with self._lock:
            self._image = msg
            self._image_count += 1

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            k, d, _ = camera_info_to_intrinsics(msg)
        except ConversionError as exc:
            self.get_logger().warn(f'camera_info ignored: {exc}', throttle_duration_sec=5.0)
            return
        with self._lock:
            self._camera = (k, d)

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            pose = msg_to_pose(msg.pose)
        except ConversionError as exc:
            self.get_logger().warn(f'tcp pose ignored: {exc}', throttle_duration_sec=5.0)
            return
        with self._lock:
            self._poses.add(stamp_to_seconds(msg.header.stamp), pose)

    # --- service ------------------------------------------------------------------

    def _clear_poses(self) -> None:
        with self._lock:
            self._poses.clear()     # no interpolation across the time without poses

    def _has_poses(self) -> bool:
        with self._lock:
            return len(self._poses) > 0

    async def _on_localize(self, request: Localize.Request,
                           response: Localize.Response) -> Localize.Response:
        if self._trigger is None:
            return await self._localize_request(request, response)
        with self._lock:
            self._localizing += 1       # concurrent requests share the subscription
        self._pose_stream.switch(True)
        try:
            # the frame of the trigger below is stamped after this pose: the buffer covers it
            await wait_until(self, self._has_poses, 2.0)
            return await self._localize_request(request, response)
        finally:
            with self._lock:
                self._localizing -= 1
                last = self._localizing == 0
            if last:
                self._pose_stream.switch(False)

    async def _localize_request(self, request: Localize.Request,
                                response: Localize.Response) -> Localize.Response:
        timeout = request.timeout if request.timeout > 0 else \
            self.get_parameter('default_timeout_s').value
        with self._lock:
            seen = self._image_count
        if self._trigger is not None:
            if not await wait_until(self, self._trigger.service_is_ready, timeout, poll_s=0.1):
                response.success = False
                response.message = (f'camera trigger {self._trigger.srv_name} is not available')
                return self._fail(response)

        def arrived() -> bool:
            # an image newer than the call, and intrinsics to go with it
            with self._lock:
                return self._image_count != seen and self._camera is not None

        deadline = time.monotonic() + timeout
        while (remaining := deadline - time.monotonic()) > 0 and self.context.ok():
            wait_s = remaining
            if self._trigger is not None:
                # the frame arrives on the topic; a best-effort 5 MP frame can be
                # lost, so trigger again until one comes
                self._trigger.call_async(Trigger.Request())
                wait_s = min(remaining, self.get_parameter('retrigger_s').value)
            if await wait_until(self, arrived, wait_s):
                break
        with self._lock:
            image, camera = self._image, self._camera
            fresh = self._image_count != seen
        if image is None:
            response.success = False
            response.message = f'no image on /camera/image_raw within {timeout:g} s'
            return self._fail(response)
        if camera is None:
            response.success = False
            response.message = 'no valid /camera/camera_info received'
            return self._fail(response)
        try:
            joints, drawn = self._localize(image, camera)
        except WeldError as exc:
            response.success = False
            response.message = str(exc)
            return self._fail(response)
        stamp = image.header.stamp
        array = joints_to_array(joints, stamp)
        response.success = True
        response.joints = array.joints
        response.message = (f'{len(joints)} joint(s): sequence '
                            f'{[j.sequence_number for j in joints]}'
                            + ('' if fresh else ' (from the latest image, none arrived after '
                               'the request)'))
        self._joints_pub.publish(array)
        self._debug_pub.publish(array_to_image(drawn, stamp, image.header.frame_id or 'camera'))
        self.get_logger().info(response.message)
        return response

    def _fail(self, response: Localize.Response) -> Localize.Response:
        self.get_logger().error(f'localize failed: {response.message}')
        return response

    def _localize(self, image_msg: Image, camera: tuple[np.ndarray, np.ndarray]):
        k, d = camera
        gray = to_gray(image_to_array(image_msg))
        found = detect_markers(gray, self.get_parameter('marker_type').value,
                               self.get_parameter('aruco_dictionary').value,
                               self.get_parameter('qr_detector').value)
        for reason in found.rejected:
            self.get_logger().warn(f'marker ignored: {reason}')
        if not found.markers:
            raise NoMarkerError('no joint marker in view' +
                                (f' ({"; ".join(found.rejected)})' if found.rejected else ''))
        with self._lock:
            tcp = self._poses.pose_at(stamp_to_seconds(image_msg.header.stamp),
                                      self.get_parameter('pose_tolerance_s').value)
        joints = localize_markers(found.markers, k, d, tcp, self._hand_eye, self._settings())
        return joints, draw_joints(gray, joints, k, d)


def main(args: list[str] | None = None) -> None:
    """Run the qr_localizer node."""
    run_node(QrLocalizerNode, args)


if __name__ == '__main__':
    main()
