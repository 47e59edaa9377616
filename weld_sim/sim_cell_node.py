"""sim_cell: the simulated cell, one world and one clock, speaking as the real devices do.

One node owns the world (:class:`weld_sim.cell_world.CellWorld`: scene,
deposits, true TCP) and its clock: the simulated KUKA controller's RSI cycles
(:class:`weld_sim.rsi_robot.RsiRobotLoop`, over real UDP to the bridge). Each
cycle the world is stepped at that cycle's sim time and true TCP, so the
welder deposits, the touch input switches and the profiler and the camera take
their samples at the exact instant of the sample; the true pose never crosses
DDS between devices.

In fast mode a cycle runs once the bridge answered the previous one, and sim
time waits for the profiles' consumer: where it answers each profile on
``profiler.answers_topic`` (laser_profiler's GrooveProfile, stamped as the
profile), sim time runs at most ``profiler.lead_s`` (and half the profile
queue's depth in profiles) past the oldest profile it has not answered yet
(:class:`weld_sim.pacing.AnsweredStream`); likewise at most 0.5 s past the
oldest camera exposure still rendering. While the TCP rests, sim time runs at most
``rest_real_time_factor`` times the wall clock, so the graph's latencies
between motions last what they would on a real cell.

Interfaces (as the real devices and their drivers offer them):
    UDP: RSI to the bridge (``rsi_config``: the controller's RSI_EthernetConfig.xml),
         with the welder's I/O in its fields (``welder.io_file``): the power source is
         switched and read only there, as on a real cell (``welder_io`` serves the
         welder's interface over the bridge)
    topic ``/clock`` (rosgraph_msgs/Clock, fast mode, every ``clock_every_n_cycles``)
    topic ``/scancontrol_pointcloud`` (sensor_msgs/PointCloud2, the scanCONTROL driver's)
    service ``/scancontrol/profile_transfer`` (std_srvs/SetBool)
    topic ``/camera/image_raw``, ``/camera/camera_info`` (the NOMINAL intrinsics)
    service ``/camera/trigger`` (std_srvs/Trigger: one frame, answered once published)
For the record, tests and benchmarks (never read by the algorithms):
    topic ``/sim/ground_truth``, ``/sim/deposits`` (std_msgs/String JSON, latched)
    topic ``/sim/tcp_pose_true`` (geometry_msgs/PoseStamped, every ``pose_every_n_cycles``)
    topic ``/sim/rsi_status`` (std_msgs/String JSON, latched), service ``/sim/rsi_reset``
    service ``/sim/drop_arc`` (std_srvs/Trigger): an injected fault, the arc goes out now
"""

from __future__ import annotations

import json
import queue
import threading
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from weld_core.async_wait import wait_until
from weld_core.conversions import (array_to_image, intrinsics_to_camera_info,
                                   profile_to_pointcloud2, seconds_to_stamp, stamp_to_seconds)
from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.qos import (CLOCK_QOS, IMAGE_QOS, LATCHED_QOS, SENSOR_QOS, STATE_QOS)
from weld_interfaces.msg import GrooveProfile
from weld_rsi_bridge.conversions import frame_to_stamped
from weld_rsi_bridge.protocol import load_rsi_config
from weld_rsi_bridge.welder_channels import WelderChannels, load_welder_channels
from weld_sim.calibration import camera_from_dict, config_dir, read_yaml
from weld_sim.camera_model import CameraSpec
from weld_sim.cell_world import (CellSettings, CellWorld, CycleEvents, FrameCapture,
                                 FrameRequest, WiredCell)
from weld_sim.conversions import deposits_to_msg, ground_truth_to_msg
from weld_sim.node_common import start_sim_node
from weld_sim.pacing import AnsweredStream, PaceGate
from weld_sim.params import Param
from weld_sim.profiler_model import ProfilerSpec
from weld_sim.rsi_robot import CorrectionLimits, KinematicModel, RsiRobot, RsiRobotLoop
from weld_sim.welder_model import PAPER_DEPOSITION_COEFFICIENT, WelderSpec

DEFAULT_CONFIG = str(config_dir() / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml')
# A KR3 R540-reachable pose above the work, torch (TCP X) pointing down.
DEFAULT_START = [350.0, 200.0, 150.0, 0.0, 90.0, 0.0]
_CAMERA_LEAD_S = 0.5    # fast mode: sim time past the oldest exposure still rendering, s


def _parameters() -> list[Param]:
    """The node's parameters besides the scene's (scene_file, seed, cell_truth_dir)."""
    return [
        # --- the controller
        Param('rsi_config', DEFAULT_CONFIG, 'RSI_EthernetConfig.xml of the controller',
              read_only=True),
        Param('correction_mode', 'relative', 'RSI_ON mode: relative or absolute', read_only=True,
              choices=('relative', 'absolute')),
        Param('cycle_ms', 4, 'RSI cycle, ms: 4 (#IPO_FAST) or 12 (#IPO)', 4, 12, read_only=True,
              step=8),
        Param('fast_mode', False, 'next datagram as soon as the reply is in; publish /clock',
              read_only=True),
        Param('fast_reply_timeout_ms', 50.0, 'fast mode: wait for a reply before sending the '
              'cycle again, ms', 1.0, 1000.0, read_only=True),
        Param('fast_link_timeout_s', 2.0, 'fast mode: wall time a cycle may go unanswered '
              'before it counts late (the PC is gone), s', 0.05, 600.0, read_only=True),
        Param('max_real_time_factor', 0.0, 'fast mode: cap of sim time / wall time (0: none)',
              0.0, 1000.0),
        Param('rest_real_time_factor', 1.0, 'fast mode: cap of sim time / wall time while the '
              'TCP rests (0: as moving)', 0.0, 1000.0),
        Param('start_pose', DEFAULT_START, 'TCP pose where RSI starts: X, Y, Z mm, A, B, C deg',
              read_only=True),
        Param('tool_x_mm', 150.0, 'flange to TCP along flange X (kinematic model), mm',
              0.0, 500.0, read_only=True),
        Param('joints_every_n_cycles', 1, 'update AIPos (inverse kinematics) every N moving '
              'cycles; RIst is exact every cycle', 1, 1000, read_only=True),
        Param('timeout_cycles', 100, 'late cycles in a row that stop RSI (KSS29002)',
              1, 100000, read_only=True),
        Param('max_offset_mm', 1000.0, 'correction limit: total offset per axis from the RSI '
              'start, mm', 0.0, 5000.0, read_only=True),
        Param('max_offset_deg', 90.0, 'correction limit: total rotation from the RSI start, deg',
              0.0, 180.0, read_only=True),
        Param('max_step_mm', 2.0, 'correction limit: translation in one cycle, mm',
              0.0, 100.0, read_only=True),
        Param('max_step_deg', 1.0, 'correction limit: rotation in one cycle, deg',
              0.0, 90.0, read_only=True),
        Param('pc_ip', '', "override of the config's IP_NUMBER (empty: use it)", read_only=True),
        Param('pc_port', 0, "override of the config's PORT (0: use it)", 0, 65535,
              read_only=True),
        Param('clock_every_n_cycles', 1, 'fast mode: publish /clock every N cycles',
              1, 1000, read_only=True),
        Param('pose_every_n_cycles', 10, 'publish /sim/tcp_pose_true (for the record) every N '
              'cycles', 1, 1000, read_only=True),
        Param('rt_priority', 0, 'SCHED_FIFO priority of the controller thread, 1..99 (0: normal '
              'scheduling); where not permitted it runs normally and logs so', 0, 99,
              read_only=True),
        Param('pace_timeout_s', 5.0, 'fast mode: wall time the profiles\' consumer may hold '
              'sim time without a new answer before sim time stops waiting for it, s',
              0.1, 600.0, read_only=True),
        Param('sim_start_time_s', 1.0, 'fast mode: sim time at the first cycle, s',
              0.0, 1.0e9, read_only=True),
        # --- the laser profiler
        Param('profiler.rate_hz', 25.0, 'Profile rate in sim time, Hz', 1.0, 2000.0),
        Param('profiler.frame_id', 'scancontrol', 'Frame of the published profiles',
              read_only=True),
        Param('profiler.depth_noise_mm', 0.02, 'Depth noise standard deviation, mm', 0.0, 2.0,
              read_only=True),
        Param('profiler.dropout_probability', 0.002, 'Chance of losing a valid point',
              0.0, 0.5, read_only=True),
        Param('profiler.outlier_probability', 0.001, 'Chance of a specular outlier per point',
              0.0, 0.5, read_only=True),
        Param('profiler.transfer_on_start', True, 'Stream profiles from the start (else only '
              'after /scancontrol/profile_transfer true)', read_only=True),
        Param('profiler.answers_topic', '/laser/profile_features', 'Topic on which the '
              'profiles\' consumer answers each one (GrooveProfile stamped as the profile); '
              'fast mode: sim time waits for it (empty: no)', read_only=True),
        Param('profiler.lead_s', 1.0, 'fast mode: sim time may run this far past the oldest '
              'profile the consumer has not answered (and at most 50 profiles), s',
              0.05, 60.0, read_only=True),
        # --- the camera
        Param('camera.rate_hz', 0.0, 'Free-running frame rate in sim time, Hz (0: only on '
              '/camera/trigger)', 0.0, 30.0, read_only=True),
        Param('camera.frame_id', 'camera', 'Optical frame of the images', read_only=True),
        Param('camera.encoding', 'mono8', 'Image encoding', read_only=True,
              choices=('mono8', 'bgr8')),
        Param('camera.blur_sigma_px', 0.8, 'Optical blur (Gaussian sigma), px', 0.0, 10.0,
              read_only=True),
        Param('camera.noise_sigma', 2.0, 'Sensor noise, grey levels', 0.0, 50.0,
              read_only=True),
        Param('camera.trigger_timeout_s', 10.0, 'Longest wall-clock wait of a trigger for its '
              'frame, s', 0.1, 600.0),
        Param('camera.camera_info_file', str(config_dir() / 'cell' / 'camera_info.yaml'),
              'Calibration published as CameraInfo (the NOMINAL intrinsics)', read_only=True),
        # --- the welder
        Param('welder.deposition_coefficient', PAPER_DEPOSITION_COEFFICIENT,
              'Deposited / melted wire volume (the paper a_H)', 0.5, 1.5, read_only=True),
        Param('welder.bead_width_mm', 6.0, 'Natural bead width without weaving, mm', 1.0, 30.0,
              read_only=True),
        Param('welder.arc_break_distance_mm', 15.0, 'The arc breaks when the wire tip is '
              'farther than this from the work, mm', 1.0, 100.0, read_only=True),
        Param('welder.deposit_every_n_cycles', 10, 'A deposit step every N RSI cycles while '
              'the arc burns', 1, 1000, read_only=True),
        Param('welder.io_file', str(config_dir() / 'cell' / 'welder_io.yaml'), 'Which RSI '
              'fields carry the welder\'s signals (weld_rsi_bridge.welder_channels; empty: '
              'the welder has no I/O: it never strikes)', read_only=True),
    ]


class SimCellNode(Node):
    """The simulated cell as one node (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides)."""
        super().__init__('sim_cell', **kwargs)
        p, scene, truth, seed = start_sim_node(self, _parameters())
        try:
            self._channels = load_welder_channels(p['welder.io_file']) \
                if p['welder.io_file'] else None
            self._world, self.robot, config = self._build(p, scene, truth, seed, self._channels)
            nominal = camera_from_dict(read_yaml(Path(p['camera.camera_info_file'])),
                                       p['camera.camera_info_file'])
        except (WeldError, ValueError) as exc:
            self.get_logger().fatal(f'cannot start: {exc}')
            raise SystemExit(2) from None
        self._nominal = nominal
        self._wired = WiredCell(self._world, self._channels)
        self._events: CycleEvents | None = None     # of the cycle sampled, to publish
        self._fast = p['fast_mode']
        self._clock_every = p['clock_every_n_cycles']
        self._pose_every = p['pose_every_n_cycles']
        self._profile_frame = p['profiler.frame_id']
        self._camera_frame = p['camera.frame_id']
        self._answers_topic = p['profiler.answers_topic']
        self._consumer_present = False       # the answers topic has a publisher
        self._trigger_timeout_s = p['camera.trigger_timeout_s']

        self._clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS) if self._fast \
            else None
        self._pose_pub = self.create_publisher(PoseStamped, '/sim/tcp_pose_true', STATE_QOS)
        self._status_pub = self.create_publisher(String, '/sim/rsi_status', LATCHED_QOS)
        overridable = QoSOverridingOptions.with_default_policies()
        self._cloud_pub = self.create_publisher(PointCloud2, '/scancontrol_pointcloud',
                                                SENSOR_QOS, qos_overriding_options=overridable)
        self._image_pub = self.create_publisher(Image, '/camera/image_raw', IMAGE_QOS,
                                                qos_overriding_options=overridable)
        self._info_pub = self.create_publisher(CameraInfo, '/camera/camera_info', IMAGE_QOS,
                                               qos_overriding_options=overridable)
        self._deposit_pub = self.create_publisher(String, '/sim/deposits', LATCHED_QOS)
        self._truth_pub = self.create_publisher(String, '/sim/ground_truth', LATCHED_QOS)

        # the services act at the latest cycle under the world's lock and return at
        # once; the trigger waits for its frame in a coroutine of its own group
        self.create_service(Trigger, '/sim/rsi_reset', self._on_reset)
        self.create_service(Trigger, '/sim/drop_arc', self._on_drop_arc)
        self.create_service(SetBool, '/scancontrol/profile_transfer', self._on_transfer)
        self.create_service(Trigger, '/camera/trigger', self._on_trigger,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.pace_gate = PaceGate(timeout_s=p['pace_timeout_s'])
        # fast mode: no profile more than the lead past the oldest one its consumer has
        # not answered (at most half its queue in flight), no exposure more than the
        # lead past the oldest one still rendering
        self._profile_pace = AnsweredStream(self.pace_gate, 'profile consumer',
                                            p['profiler.lead_s'], SENSOR_QOS.depth // 2)
        self._camera_pace = AnsweredStream(self.pace_gate, 'camera rendering', _CAMERA_LEAD_S)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._fast and self._answers_topic:
            self.create_subscription(GrooveProfile, self._answers_topic, self._on_answer,
                                     SENSOR_QOS)
            self.create_timer(1.0, self._check_consumer, clock=steady)
            self._check_consumer()

        # camera frames are rendered off the RSI thread, in the order they were taken
        self._frames: queue.Queue[tuple[FrameCapture, tuple[FrameRequest, ...]] | None] = \
            queue.Queue()
        self._camera_thread = threading.Thread(target=self._render_frames, name='sim_camera',
                                               daemon=True)
        self._camera_thread.start()

        address = (p['pc_ip'] or config.ip_number, p['pc_port'] or config.port)
        self.loop = RsiRobotLoop(self.robot, address, fast_mode=self._fast,
                                 fast_reply_timeout_s=p['fast_reply_timeout_ms'] / 1000.0,
                                 max_real_time_factor=p['max_real_time_factor'],
                                 rest_real_time_factor=p['rest_real_time_factor'],
                                 fast_link_timeout_s=p['fast_link_timeout_s'],
                                 on_cycle=self._on_cycle, on_sample=self._on_sample,
                                 rt_priority=p['rt_priority'],
                                 pace=self.pace_gate if self._fast else None)
        self._world.set_transfer(p['profiler.transfer_on_start'])
        self.create_timer(0.2, self._publish_status, clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_deposits()
        self.loop.start()
        camera = f'{p["camera.rate_hz"]:g} Hz' if p['camera.rate_hz'] else 'triggered'
        self.get_logger().info(
            f'simulated cell {scene.name!r} ({len(scene.joints)} joints): KUKA controller '
            f'sending to {address[0]}:{address[1]} from port {self.loop.address[1]} '
            f'({p["correction_mode"]}, {p["cycle_ms"]} ms, '
            f'{"fast mode" if self._fast else "real time"}), RSI started at {p["start_pose"]}; '
            f'profiler {p["profiler.rate_hz"]:g} Hz; camera {camera}')

    @staticmethod
    def _build(p: dict, scene, truth, seed: int, channels: WelderChannels | None
               ) -> tuple[CellWorld, RsiRobot, object]:
        """The world and the controller from the parameters."""
        config = load_rsi_config(p['rsi_config'])
        if channels is not None:
            channels.check(config)
        if len(p['start_pose']) != 6:
            raise ValueError('parameter start_pose needs 6 values: X, Y, Z mm, A, B, C deg')
        cycle_s = p['cycle_ms'] / 1000.0
        settings = CellSettings(
            cycle_s=cycle_s, profile_rate_hz=p['profiler.rate_hz'],
            camera_rate_hz=p['camera.rate_hz'],
            deposit_every_n_cycles=p['welder.deposit_every_n_cycles'],
            arc_break_distance_mm=p['welder.arc_break_distance_mm'])
        world = CellWorld(
            scene, truth, seed, settings,
            welder_spec=WelderSpec(wire_diameter_mm=truth.wire_diameter_mm,
                                   stickout_mm=truth.stickout_mm,
                                   deposition_coefficient=p['welder.deposition_coefficient'],
                                   bead_width_mm=p['welder.bead_width_mm']),
            profiler_spec=ProfilerSpec(depth_noise_mm=p['profiler.depth_noise_mm'],
                                       dropout_probability=p['profiler.dropout_probability'],
                                       outlier_probability=p['profiler.outlier_probability']),
            camera_spec=CameraSpec(blur_sigma_px=p['camera.blur_sigma_px'],
                                   noise_sigma=p['camera.noise_sigma'],
                                   color=p['camera.encoding'] == 'bgr8'))
        limits = CorrectionLimits(p['max_offset_mm'], p['max_offset_deg'], p['max_step_mm'],
                                  p['max_step_deg'])
        # Fast mode: IPOC (ms) is the sim time, so a bridge can stamp from it (stamp_from_ipoc).
        ipoc_start = int(round(p['sim_start_time_s'] * 1000)) if p['fast_mode'] else 435413237
        robot = RsiRobot(config, tuple(p['start_pose']), p['correction_mode'], cycle_s,
                         p['timeout_cycles'], limits, ipoc_start=ipoc_start,
                         model=KinematicModel(tool_x_mm=p['tool_x_mm']),
                         joints_every_n_cycles=p['joints_every_n_cycles'],
                         input_fields=channels.input_fields if channels else (),
                         start_time_s=p['sim_start_time_s'])
        return world, robot, config

    # --- the clock: the controller's thread, once per cycle ---------------------------

    def _now_s(self) -> float:
        """The world's time of a cycle: sim time in fast mode, else the node's clock."""
        return self.robot.sim_time_s if self._fast else \
            self.get_clock().now().nanoseconds * 1e-9

    def _on_sample(self, robot: RsiRobot) -> None:
        """The world at the instant of the datagram about to go out (its I/O with it)."""
        self._events = self._wired.sample(robot, self._now_s())

    def _on_cycle(self, robot: RsiRobot) -> None:
        """What the sampled cycle produced, published while the bridge works on its reply."""
        t = self._now_s()
        if self._fast and robot.cycles % self._clock_every == 0:
            self._clock_pub.publish(ClockMsg(clock=seconds_to_stamp(t)))
        if robot.cycles % self._pose_every == 0:
            self._pose_pub.publish(frame_to_stamped(robot.frame, seconds_to_stamp(t)))
        events, self._events = self._events, None
        if events is not None:
            self._publish_events(events)

    def _publish_events(self, events: CycleEvents) -> None:
        if events.profile is not None:
            sample = events.profile
            profile = sample.profile
            self._cloud_pub.publish(profile_to_pointcloud2(
                profile.x_mm, profile.z_mm, seconds_to_stamp(sample.sim_time_s),
                self._profile_frame, profile.intensity))
            if self._consumer_present:
                self._profile_pace.published(sample.sim_time_s, self._world.profile_period_s)
        if events.frame is not None:
            if self._fast:
                self._camera_pace.published(events.frame[0].sim_time_s, 0.0)
            self._frames.put(events.frame)
        for message in events.messages:
            self.get_logger().warning(message)
        if events.deposits_changed:
            self._publish_deposits()

    def _publish_deposits(self) -> None:
        world = self._world
        with world.lock:
            deposits = deposits_to_msg(world.scene.name, world.welder.deposits)
        self._deposit_pub.publish(deposits)
        self._truth_pub.publish(ground_truth_to_msg(world.ground_truth()))

    # --- camera -----------------------------------------------------------------------

    def _render_frames(self) -> None:
        n = self._nominal
        while True:
            item = self._frames.get()
            if item is None:
                return
            capture, requests = item
            try:
                image = self._world.render_frame(capture)
                stamp = seconds_to_stamp(capture.sim_time_s)
                self._image_pub.publish(array_to_image(image, stamp, self._camera_frame))
                self._info_pub.publish(intrinsics_to_camera_info(
                    n.camera_matrix, n.dist_coeffs, n.size, stamp, self._camera_frame))
            except Exception as exc:  # noqa: BLE001 - a failed frame must not end the camera
                self.get_logger().error(f'camera frame at {capture.sim_time_s:.3f} s failed: '
                                        f'{exc!r}')
            if self._fast:
                self._camera_pace.answered(capture.sim_time_s, 0.0)
            for request in requests:
                request.done.set()

    async def _on_trigger(self, _request, response: Trigger.Response) -> Trigger.Response:
        request = self._world.request_frame()
        done = await wait_until(self, request.done.is_set, self._trigger_timeout_s, poll_s=0.01)
        response.success = done
        response.message = ('frame published' if done else
                            f'no frame within {self._trigger_timeout_s:g} s: is the controller '
                            'cycling (RSI active, the bridge answering)?')
        return response

    # --- profiler -----------------------------------------------------------------------

    def _on_transfer(self, request: SetBool.Request, response: SetBool.Response):
        on = bool(request.data)
        self._world.set_transfer(on)
        self._profile_pace.release()
        response.success = True
        response.message = 'profile transfer ' + ('started' if on else 'stopped')
        return response

    def _on_answer(self, msg: GrooveProfile) -> None:
        self._profile_pace.answered(stamp_to_seconds(msg.header.stamp),
                                    self._world.profile_period_s)

    def _check_consumer(self) -> None:
        # a graph query: once a second on the wall clock, not per profile
        present = self.count_publishers(self._answers_topic) > 0
        if self._consumer_present and not present:
            self._profile_pace.release()
        self._consumer_present = present

    # --- welder -------------------------------------------------------------------------

    def _on_drop_arc(self, _request, response: Trigger.Response) -> Trigger.Response:
        burned = self._world.drop_arc('arc dropped: an injected fault')
        response.success = burned
        response.message = 'arc dropped' if burned else 'no arc burns'
        return response

    # --- controller -----------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'max_real_time_factor':
                self.loop.max_real_time_factor = float(parameter.value)
            elif parameter.name == 'rest_real_time_factor':
                self.loop.rest_real_time_factor = float(parameter.value)
            elif parameter.name == 'profiler.rate_hz':
                self._world.set_profile_rate(float(parameter.value))
            elif parameter.name == 'camera.trigger_timeout_s':
                self._trigger_timeout_s = float(parameter.value)
        return SetParametersResult(successful=True)

    def _publish_status(self) -> None:
        robot = self.robot
        status = {'active': robot.active, 'stop_reason': robot.stop_reason, 'delay': robot.delay,
                  'late_in_row': robot.late_in_row, 'ipoc': robot.ipoc, 'cycles': robot.cycles,
                  'sim_time_s': round(robot.sim_time_s, 6), 'out_of_reach': robot.out_of_reach,
                  'mode': robot.mode, 'fast_mode': self._fast,
                  'waiting_for': list(self.pace_gate.behind(robot.sim_time_s)),
                  'resends_for_slow_pc': self.loop.resends}
        while self.pace_gate.dropped:
            self.get_logger().warning(
                f'the {self.pace_gate.dropped.pop(0)} held sim time for more than '
                f'{self.pace_gate.timeout_s:g} s without a new answer: sim time goes on '
                '(a profile it never answered)')
        while self.loop.events:
            self.get_logger().warning(self.loop.events.pop(0))
        self._status_pub.publish(String(data=json.dumps(status)))

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response):
        was = self.robot.stop_reason
        self.loop.restart()
        response.success = True
        response.message = f'RSI restarted at the current pose (was: {was or "running"})'
        self.get_logger().info(response.message)
        return response

    def destroy_node(self) -> None:
        """Stop the controller and the camera threads, then destroy the node."""
        self.loop.stop()
        self._frames.put(None)
        self._camera_thread.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run sim_cell."""
    run_node(SimCellNode, args)


if __name__ == '__main__':
    main()
