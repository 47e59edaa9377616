"""sim_profiler, sim_camera and sim_welder as real rclpy nodes on sim time.

A helper node plays sim_robot: it publishes /clock and /sim/tcp_pose_true (the
torch at the paper's initial pose over joint 1). The test checks what comes out
over DDS: a PointCloud2 in the scanCONTROL driver's layout, an image and the
nominal CameraInfo, the welder's state and service, and the latched ground
truth with the fill after a short weld.
"""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool

from conftest import wait_for
from weld_core.conversions import pointcloud2_to_profile, pose_to_stamped, seconds_to_stamp
from weld_core.frames import Pose
from weld_core.qos import COMMAND_QOS, IMAGE_QOS, LATCHED_QOS, SENSOR_QOS, STATE_QOS
from weld_interfaces.msg import WelderState
from weld_interfaces.srv import SetArc
from weld_sim.calibration import load_cell
from weld_sim.scene import load_scene
from weld_sim.sim_camera_node import SimCameraNode
from weld_sim.sim_profiler_node import SimProfilerNode
from weld_sim.sim_welder_node import SimWelderNode

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / 'config' / 'scenes' / 'paper_three_joints.yaml'

pytestmark = pytest.mark.slow


class FakeRobot(Node):
    """Publishes /clock and the true TCP pose, stepping sim time by 10 ms."""

    def __init__(self, context, start_pose: Pose):
        super().__init__('fake_sim_robot', context=context)
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.pose_pub = self.create_publisher(PoseStamped, '/sim/tcp_pose_true', STATE_QOS)
        self.pose = start_pose
        self.t = 100.0
        self.sent = set()
        self.lock = threading.Lock()

    def step(self, pose=None):
        with self.lock:
            if pose is not None:
                self.pose = pose
            self.t += 0.01
            stamp = seconds_to_stamp(self.t)
            self.clock_pub.publish(Clock(clock=stamp))
            self.pose_pub.publish(pose_to_stamped(self.pose, 'base', stamp))
            self.sent.add((stamp.sec, stamp.nanosec))


class Spinning:
    """Each node on a single-threaded executor and thread of its own (as each runs in
    its own process), and a thread stepping the fake robot every 10 ms."""

    def __init__(self, context, nodes, robot: FakeRobot):
        self.nodes = nodes
        self.robot = robot
        self.executors = [SingleThreadedExecutor(context=context) for _ in nodes]
        self.spinners = []
        for node, executor in zip(nodes, self.executors):
            executor.add_node(node)
            self.spinners.append(threading.Thread(target=executor.spin, daemon=True))
            self.spinners[-1].start()
        self._stop = threading.Event()
        self._clock = None

    def start_clock(self):
        self._stop.clear()
        self._clock = threading.Thread(target=self._run_clock, daemon=True)
        self._clock.start()

    def stop_clock(self):
        self._stop.set()
        if self._clock is not None:
            self._clock.join(timeout=10.0)
            self._clock = None

    def _run_clock(self):
        while not self._stop.is_set():
            self.robot.step()
            time.sleep(0.01)

    def close(self):
        self.stop_clock()
        time.sleep(0.2)          # let callbacks already taken by the executor finish
        for executor, spinner in zip(self.executors, self.spinners):
            executor.shutdown()
            spinner.join(timeout=10.0)
        for n in self.nodes:
            n.destroy_node()


def test_sim_nodes_publish_over_dds_on_sim_time(ros_context):
    scene = load_scene(SCENE)
    joint = scene.joint(1)
    start = joint.qr_pose() @ Pose.from_kuka(0.0, 0.0, 0.0, 90.0, 80.0, 0.0)
    common = [Parameter('use_sim_time', value=True), Parameter('scene_file', value=str(SCENE)),
              Parameter('seed', value=3)]
    profiler = SimProfilerNode(context=ros_context, parameter_overrides=common)
    camera = SimCameraNode(context=ros_context,
                           parameter_overrides=common + [Parameter('rate_hz', value=5.0)])
    welder = SimWelderNode(context=ros_context,
                           parameter_overrides=common + [Parameter('deposit_rate_hz', value=20.0)])
    robot = FakeRobot(ros_context, start)
    probe = Node('probe', context=ros_context)
    got = {'cloud': [], 'image': [], 'info': [], 'state': [], 'truth': [], 'pace': []}
    probe.create_subscription(PointCloud2, '/scancontrol_pointcloud',
                              lambda m: got['cloud'].append(m), SENSOR_QOS)
    probe.create_subscription(Header, '/sim/pace', lambda m: got['pace'].append(m),
                              COMMAND_QOS)
    probe.create_subscription(Image, '/camera/image_raw', lambda m: got['image'].append(m),
                              IMAGE_QOS)
    probe.create_subscription(CameraInfo, '/camera/camera_info', lambda m: got['info'].append(m),
                              IMAGE_QOS)
    probe.create_subscription(WelderState, '/welder/state', lambda m: got['state'].append(m),
                              STATE_QOS)
    probe.create_subscription(String, '/sim/ground_truth', lambda m: got['truth'].append(m),
                              LATCHED_QOS)
    arc = probe.create_client(SetArc, '/welder/set_arc')
    spinning = Spinning(ros_context, (profiler, camera, welder, robot, probe), robot)
    spinning.start_clock()
    try:
        assert wait_for(lambda: got['cloud'] and got['image'] and got['info'] and got['state']
                        and got['truth']), {k: len(v) for k, v in got.items()}

        cloud = got['cloud'][-1]
        assert cloud.header.frame_id == 'scancontrol'
        assert (cloud.height, cloud.width, cloud.point_step) == (1, 1280, 32)
        assert [f.name for f in cloud.fields] == ['x', 'y', 'z', 'intensity']
        # rendered at an instant of the profiler's own 100 Hz clock, between true poses
        stamp_s = cloud.header.stamp.sec + cloud.header.stamp.nanosec * 1e-9
        assert stamp_s * 100.0 == pytest.approx(round(stamp_s * 100.0), abs=1e-6)
        with robot.lock:
            sent = sorted(sec + nanosec * 1e-9 for sec, nanosec in robot.sent)
        assert sent[0] <= stamp_s <= sent[-1]
        # it paces the simulation: a horizon 0.1 s (pace_lead_s) past a pose it rendered
        # from (the welder takes no pose and does not pace without the arc or touch sensing)
        sources = {m.frame_id: m.stamp for m in got['pace']}      # the latest of each
        assert set(sources) == {'sim_profiler'}
        pace = sources['sim_profiler']
        assert sent[0] + 0.1 < pace.sec + pace.nanosec * 1e-9 <= sent[-1] + 0.1 + 1e-6
        x, z = pointcloud2_to_profile(cloud)
        assert np.isfinite(z).sum() > 1000
        assert 190.0 <= np.nanmin(z) and np.nanmax(z) <= 455.0

        image = got['image'][-1]
        assert (image.width, image.height, image.encoding) == (2448, 2048, 'mono8')
        with robot.lock:
            assert (image.header.stamp.sec, image.header.stamp.nanosec) in robot.sent
        nominal = load_cell(REPO / 'config' / 'cell')
        np.testing.assert_allclose(np.array(got['info'][-1].k).reshape(3, 3),
                                   nominal.camera.camera_matrix)

        truth = json.loads(got['truth'][-1].data)
        assert [j['sequence'] for j in truth['joints']] == [1, 2, 3]
        assert truth['fill'][0]['deposited_length_mm'] == 0.0

        assert arc.wait_for_service(timeout_sec=10.0)
        bad = arc.call_async(SetArc.Request(arc_on=True, wire_feed_speed=0.07663, current=900.0,
                                            voltage=21.9))
        assert wait_for(bad.done, 20.0)
        assert not bad.result().success and 'current' in bad.result().message
        good = arc.call_async(SetArc.Request(arc_on=True, wire_feed_speed=0.07663,
                                             current=144.0, voltage=21.9))
        assert wait_for(good.done, 20.0)
        assert good.result().success, good.result().message
        # weld 10 mm along the seam (+Y of {W}) at 5 mm/s of sim time
        spinning.stop_clock()
        along = joint.qr_pose().rotation[:, 1]
        for k in range(200):
            robot.step(Pose(start.position_mm + along * 0.05 * k, start.quaternion_xyzw))
            time.sleep(0.005)
        assert wait_for(lambda: got['state'] and got['state'][-1].arc_on, 20.0)
        # the wire tip runs on the surface, but the touch input is dead under the arc
        assert not got['state'][-1].touching
        # with the arc on it takes every pose, in lockstep
        assert wait_for(lambda: any(m.frame_id == 'sim_welder' for m in got['pace']), 20.0)
        # sim time goes on (the torch standing at the end): the welder publishes its
        # deposits on a sim-time timer, after it has worked through every pose
        spinning.start_clock()
        assert wait_for(lambda: json.loads(got['truth'][-1].data)['fill'][0]
                        ['deposited_length_mm'] >= 8.0, 30.0)
        fill = json.loads(got['truth'][-1].data)['fill'][0]
        assert fill['deposited_area_mm2_max'] > 10.0
    finally:
        spinning.close()


def test_triggered_camera_and_switched_profiler_take_true_poses_only_while_they_need_them(
        ros_context):
    """The pose stream costs a callback per pose: a triggered camera takes one per
    frame, the profiler takes them while its transfer is on."""
    from std_srvs.srv import SetBool, Trigger

    scene = load_scene(SCENE)
    joint = scene.joint(1)
    start = joint.qr_pose() @ Pose.from_kuka(0.0, 0.0, 0.0, 90.0, 80.0, 0.0)
    common = [Parameter('use_sim_time', value=True), Parameter('scene_file', value=str(SCENE)),
              Parameter('seed', value=3)]
    profiler = SimProfilerNode(context=ros_context, parameter_overrides=common + [
        Parameter('transfer_on_start', value=False)])
    camera = SimCameraNode(context=ros_context, parameter_overrides=common + [
        Parameter('trigger_mode', value=True), Parameter('trigger_pose_timeout_s', value=1.0)])
    robot = FakeRobot(ros_context, start)
    probe = Node('probe', context=ros_context)
    images = []
    probe.create_subscription(Image, '/camera/image_raw', images.append, IMAGE_QOS)
    trigger = probe.create_client(Trigger, '/camera/trigger')
    transfer = probe.create_client(SetBool, '/scancontrol/profile_transfer')
    spinning = Spinning(ros_context, (profiler, camera, robot, probe), robot)

    def call(client, request):
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(request)
        assert wait_for(future.done, 30.0)
        return future.result()

    def pose_readers():
        return robot.count_subscribers('/sim/tcp_pose_true')

    try:
        time.sleep(1.0)          # discovery: a reader would be matched by now
        assert pose_readers() == 0
        # no pose stream (the controller stopped): the trigger says so, no frame
        response = call(trigger, Trigger.Request())
        assert not response.success and 'no true TCP pose within 1 s' in response.message
        spinning.start_clock()
        response = call(trigger, Trigger.Request())
        assert response.success, response.message
        assert wait_for(lambda: images, 20.0)
        with robot.lock:
            assert (images[-1].header.stamp.sec, images[-1].header.stamp.nanosec) in robot.sent
        assert call(transfer, SetBool.Request(data=True)).success
        assert wait_for(lambda: pose_readers() == 1, 10.0)
        assert call(transfer, SetBool.Request(data=False)).success
        assert wait_for(lambda: pose_readers() == 0, 10.0)
    finally:
        spinning.close()


def test_welder_touch_input_switches_with_the_pose_not_the_state_timer(ros_context):
    """The touch input is published as the pose that switches it is processed, even
    while the node clock stands still (its state timer follows /clock steps)."""
    from weld_sim.welder_model import WelderModel

    scene = load_scene(SCENE)
    joint = scene.joint(1)
    def torch_at(z_mm):           # the paper's torch pose, z_mm above the marker origin
        return joint.qr_pose() @ Pose.from_kuka(0.0, 0.0, z_mm, 90.0, 80.0, 0.0)

    model = WelderModel(scene)
    above = torch_at(30.0)
    down = next(torch_at(z) for z in np.arange(30.0, -5.0, -0.25) if model.touching(torch_at(z)))
    welder = SimWelderNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('scene_file', value=str(SCENE)),
        Parameter('seed', value=3)])
    robot = FakeRobot(ros_context, above)
    probe = Node('probe', context=ros_context)
    states = []
    probe.create_subscription(WelderState, '/welder/state', states.append, STATE_QOS)
    sensing = probe.create_client(SetBool, '/welder/touch_sensing')
    spinning = Spinning(ros_context, (welder, robot, probe), robot)

    def switch(on):
        assert sensing.wait_for_service(timeout_sec=10.0)
        future = sensing.call_async(SetBool.Request(data=on))
        assert wait_for(future.done, 30.0)
        return future.result()

    def pose_readers():
        return robot.count_subscribers('/sim/tcp_pose_true')

    try:
        # no pose stream without touch sensing (or the arc), and no touch input
        time.sleep(1.0)              # discovery: a reader would be matched by now
        assert pose_readers() == 0
        spinning.start_clock()
        response = switch(True)
        assert response.success and response.message == 'touch sensing on: not touching'
        assert wait_for(lambda: pose_readers() == 1, 10.0)
        spinning.stop_clock()
        for _ in range(20):          # sim time runs: the timer publishes the state
            robot.step()
            time.sleep(0.05)
        assert wait_for(lambda: states and not states[-1].touching, 20.0)
        # the clock stands still from here: only true poses come
        stamp = seconds_to_stamp(robot.t + 0.004)
        robot.pose_pub.publish(pose_to_stamped(down, 'base', stamp))
        assert wait_for(lambda: states and states[-1].touching, 20.0)
        assert (states[-1].header.stamp.sec, states[-1].header.stamp.nanosec) == \
            (stamp.sec, stamp.nanosec)
        # switched off: the input goes dead at once, and the stream stops
        assert switch(False).success
        assert wait_for(lambda: not states[-1].touching, 20.0)
        assert wait_for(lambda: pose_readers() == 0, 10.0)
    finally:
        spinning.close()
