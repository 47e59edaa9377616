"""sim_camera: the eye-in-hand RGB camera, rendering the true scene at the true camera pose.

Subscribes ``/sim/tcp_pose_true`` (PoseStamped, base, m); publishes
``/camera/image_raw`` (mono8 or bgr8) and ``/camera/camera_info`` at
``rate_hz`` of the node clock (sim time with use_sim_time), both stamped with
the stamp of the pose the frame was rendered at, frame ``camera``.

The image uses the TRUE intrinsics and hand-eye transform (the physics); the
CameraInfo carries the NOMINAL intrinsics from ``camera_info_file`` (default
config/cell/camera_info.yaml), as a real driver publishes the calibration file
it was given, not the unknowable truth.

Rendering a 5 MP frame takes a sizeable fraction of a second, on the node's
single-threaded executor: the frame is rendered at the pose it started from,
and the poses that arrive meanwhile are taken after it (the latest counts).

With ``trigger_mode`` the camera is software-triggered, as industrial cameras
in a cell usually are: no frame runs on a timer, and each call of
``/camera/trigger`` (std_srvs/Trigger) renders and publishes one frame at the
pose the next true-pose message gives. The fast-mode demo uses it so that 5 MP
frames are rendered (and recorded) only when the localiser asks for one. A
triggered camera takes true poses only while a trigger waits for one: the
stream runs at 25-50 Hz of sim time, i.e. 500-1 000 callbacks a wall second
at 20x fast mode, for a frame every minute or so.
"""

from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from weld_core.async_wait import wait_until
from weld_core.conversions import array_to_image, intrinsics_to_camera_info
from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.qos import IMAGE_QOS, LATEST_QOS
from weld_core.switched_subscription import NO_EVENT_HANDLERS
from weld_sim.calibration import camera_from_dict, config_dir, read_yaml
from weld_sim.camera_model import CameraRenderer, CameraSpec
from weld_sim.node_common import node_rng, pose_from_msg, start_sim_node
from weld_sim.params import Param


class SimCameraNode(Node):
    """The simulated eye-in-hand camera."""

    def __init__(self, **kwargs) -> None:
        """Create the node; kwargs go to rclpy's Node (context, parameter_overrides)."""
        super().__init__('sim_camera', **kwargs)
        values, self.scene, truth, seed = start_sim_node(self, [
            Param('rate_hz', 2.0, 'Frame rate in node-clock (sim) time, Hz', 0.05, 30.0),
            Param('frame_id', 'camera', 'Optical frame of the images', read_only=True),
            Param('encoding', 'mono8', 'Image encoding', read_only=True,
                  choices=('mono8', 'bgr8')),
            Param('blur_sigma_px', 0.8, 'Optical blur (Gaussian sigma), px', 0.0, 10.0,
                  read_only=True),
            Param('noise_sigma', 2.0, 'Sensor noise, grey levels', 0.0, 50.0, read_only=True),
            Param('trigger_mode', False, 'Software trigger: a frame per /camera/trigger call '
                  'instead of rate_hz', read_only=True),
            Param('trigger_pose_timeout_s', 2.0, 'Trigger mode: longest wait for the true '
                  'pose of a frame, wall-clock s', 0.1, 60.0),
            Param('camera_info_file', str(config_dir() / 'cell' / 'camera_info.yaml'),
                  'Calibration published as CameraInfo (the NOMINAL intrinsics)',
                  read_only=True),
        ])
        try:
            self._nominal = camera_from_dict(read_yaml(Path(values['camera_info_file'])),
                                             values['camera_info_file'])
        except WeldError as exc:
            self.get_logger().fatal(f'cannot start: {exc}')
            raise SystemExit(2) from None
        spec = CameraSpec(blur_sigma_px=values['blur_sigma_px'],
                          noise_sigma=values['noise_sigma'],
                          color=values['encoding'] == 'bgr8')
        self._renderer = CameraRenderer(self.scene, truth.camera, spec, seed)
        self._hand_eye = truth.hand_eye
        self._rng = node_rng(seed, 5000)
        self._frame = values['frame_id']
        self._pose = None
        self._stamp = None
        overridable = QoSOverridingOptions.with_default_policies()
        self._image_pub = self.create_publisher(Image, '/camera/image_raw', IMAGE_QOS,
                                                qos_overriding_options=overridable)
        self._info_pub = self.create_publisher(CameraInfo, '/camera/camera_info', IMAGE_QOS,
                                               qos_overriding_options=overridable)
        self._group = MutuallyExclusiveCallbackGroup()
        self._pose_group = MutuallyExclusiveCallbackGroup()
        self._pose_timeout_s = values['trigger_pose_timeout_s']
        self._timer = None
        if not values['trigger_mode']:
            self.create_subscription(PoseStamped, '/sim/tcp_pose_true', self._on_pose,
                                     LATEST_QOS, callback_group=self._pose_group)
        if values['trigger_mode']:
            self.create_service(Trigger, '/camera/trigger', self._on_trigger,
                                callback_group=self._group)
            timing = 'software-triggered (/camera/trigger)'
        else:
            self._timer = self.create_timer(1.0 / values['rate_hz'], self._publish,
                                            callback_group=self._group)
            timing = f'at {values["rate_hz"]:g} Hz'
        self.add_post_set_parameters_callback(self._on_params)
        self.get_logger().info(f'scene {self.scene.name!r}, {truth.camera.width}x'
                               f'{truth.camera.height} {values["encoding"]} {timing}')

    def _on_params(self, params) -> None:
        for p in params:
            if p.name == 'rate_hz' and self._timer is not None:
                self._timer.cancel()
                self.destroy_timer(self._timer)
                self._timer = self.create_timer(1.0 / p.value, self._publish,
                                                callback_group=self._group)
            elif p.name == 'trigger_pose_timeout_s':
                self._pose_timeout_s = p.value

    def _on_pose(self, msg: PoseStamped) -> None:
        pose = pose_from_msg(self, msg)
        if pose is not None:
            self._pose, self._stamp = pose, msg.header.stamp

    async def _on_trigger(self, _request, response):
        # a coroutine: the pose it waits for comes through this node's own executor
        response.success = await self._wait_for_pose() and self._publish()
        response.message = ('frame published' if response.success else
                            f'no true TCP pose within {self._pose_timeout_s:g} s '
                            '(/sim/tcp_pose_true: is sim_robot cycling?): no frame')
        return response

    async def _wait_for_pose(self) -> bool:
        """Take the next true pose (trigger mode); False when none comes in time."""
        self._pose = None
        subscription = self.create_subscription(PoseStamped, '/sim/tcp_pose_true', self._on_pose,
                                                LATEST_QOS, callback_group=self._pose_group,
                                                event_callbacks=NO_EVENT_HANDLERS)
        try:
            return await wait_until(self, lambda: self._pose is not None, self._pose_timeout_s)
        finally:
            # on the executor's own thread: no other thread is iterating the subscriptions
            self.destroy_subscription(subscription)

    def _publish(self) -> bool:
        if self._pose is None:
            return False
        pose, stamp = self._pose, self._stamp
        frame = self._renderer.render(pose @ self._hand_eye, self._rng)
        n = self._nominal
        self._image_pub.publish(array_to_image(frame, stamp, self._frame))
        self._info_pub.publish(intrinsics_to_camera_info(n.camera_matrix, n.dist_coeffs, n.size,
                                                         stamp, self._frame))
        return True


def main(args=None) -> None:
    """Run the sim_camera node."""
    run_node(SimCameraNode, args)


if __name__ == '__main__':
    main()
