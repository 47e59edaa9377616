"""sim_cell as a real rclpy node, in fast mode, with a hand-written RSI PC over UDP.

A tiny PC client answers every ``<Rob>`` datagram of the simulated controller
with a zero-correction ``<Sen>`` echoing its IPOC (the TCP rests where RSI
started). The test checks what comes out over DDS: /clock, the scanCONTROL
driver's PointCloud2 (only with the profile transfer on, stamped on the
profile period), a triggered image with its CameraInfo, the welder on the
datagrams' I/O (the PC's reply switches it, the robot's datagram reports it), the
latched ground truth; that a reply the PC holds back holds sim time
instead of counting late; and the regression of the old four-node design: a
torch resting with the arc on deposits for the sim time that passes at
``rest_real_time_factor`` (1: wall pace), not for the wall latency times the
speed-up ``max_real_time_factor``.
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from conftest import REPO_ROOT, stop_spinning, wait_for
from weld_core.conversions import pointcloud2_to_profile, stamp_to_seconds
from weld_core.frames import Pose
from weld_core.qos import CLOCK_QOS, IMAGE_QOS, LATCHED_QOS, SENSOR_QOS
from weld_rsi_bridge.protocol import parse_datagram
from weld_rsi_bridge.welder_channels import WelderInputs, WelderOutputs, load_welder_channels
from weld_sim.calibration import config_dir, load_cell
from weld_sim.scene import load_scene
from weld_sim.sim_cell_node import SimCellNode
from weld_sim.welder_model import WelderModel, WelderSpec

pytestmark = pytest.mark.slow

SCENE = REPO_ROOT / 'config' / 'scenes' / 'short_joint.yaml'
CYCLE_S = 0.004
WIRE_FEED_M_S = 0.07663                  # the paper's wire feed, m/s
ARC = WelderOutputs(arc_on=True, gas=True, wire_feed_m_min=WIRE_FEED_M_S * 60.0,
                    current_a=144.0, voltage_v=21.9)
CHANNELS = load_welder_channels(REPO_ROOT / 'config' / 'cell' / 'welder_io.yaml')
_IPOC = re.compile(rb'<IPOC>(\d+)</IPOC>')


def sen(ipoc: int, outputs: WelderOutputs = WelderOutputs(), stop=0) -> bytes:
    """The PC's zero-correction reply in the layout of RSI_EthernetConfig_relative.xml."""
    values = CHANNELS.encode_outputs(outputs, {'DiO': 0})
    return (f'<Sen Type="ImFree"><RKorr X="0.0" Y="0.0" Z="0.0" A="0.0" B="0.0" C="0.0"/>'
            f'<DiO>{values["DiO"]}</DiO><Stop>{stop}</Stop><Weld WFS="{values["Weld.WFS"]}" '
            f'I="{values["Weld.I"]}" U="{values["Weld.U"]}"/><IPOC>{ipoc}</IPOC></Sen>').encode()


class PcClient:
    """Answers each <Rob> datagram at once with a zero correction (on a thread of its own).

    ``hold(seconds)`` leaves the datagrams of the next ``seconds`` of wall time
    unanswered (a PC busy for a while). ``outputs`` are the welder's outputs its
    replies carry; ``inputs`` logs (IPOC, welder inputs) of every datagram.
    """

    def __init__(self) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(('127.0.0.1', 0))
        self.socket.settimeout(0.1)
        self.port = self.socket.getsockname()[1]
        self.received = 0
        self.answered = 0
        self.ipocs_in_hold: list[int] = []     # the datagrams left unanswered
        self.outputs = WelderOutputs()
        self.inputs: list[tuple[int, WelderInputs]] = []
        self._silent_until = 0.0
        self._running = True
        self._thread = threading.Thread(target=self._run, name='pc_client', daemon=True)
        self._thread.start()

    def hold(self, seconds: float) -> float:
        """Answer nothing for ``seconds`` of wall time; returns when that ends (monotonic)."""
        self.ipocs_in_hold = []
        self._silent_until = time.monotonic() + seconds
        return self._silent_until

    def _run(self) -> None:
        while self._running:
            try:
                data, address = self.socket.recvfrom(65536)
            except OSError:             # timeout: look at the stop flag
                continue
            m = _IPOC.search(data)
            if m is None:
                continue
            self.received += 1
            ipoc = int(m.group(1))
            self.inputs.append((ipoc, CHANNELS.decode_inputs(parse_datagram(data).values)))
            if time.monotonic() < self._silent_until:
                self.ipocs_in_hold.append(ipoc)
                continue
            try:
                self.socket.sendto(sen(ipoc, self.outputs), address)
                self.answered += 1
            except OSError:
                pass

    def switch(self, outputs: WelderOutputs) -> int:
        """Reply with ``outputs`` from now on; returns an IPOC from which on they apply."""
        last = self.inputs[-1][0] if self.inputs else 0
        self.outputs = outputs
        return last + 2 * 4         # a reply to the latest may have gone out already

    def inputs_from(self, ipoc: int, timeout_s: float = 30.0) -> WelderInputs:
        """The welder's inputs of the first datagram at or after IPOC ``ipoc``."""
        assert wait_for(lambda: self.inputs and self.inputs[-1][0] >= ipoc, timeout_s)
        return next(inputs for at, inputs in list(self.inputs) if at >= ipoc)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5.0)
        self.socket.close()


class Cell:
    """sim_cell, a probe node subscribed to its outputs and the PC client, all spinning."""

    def __init__(self, context, start_pose, **params) -> None:
        self.pc = PcClient()
        overrides = {
            'scene_file': str(SCENE), 'seed': 7, 'use_sim_time': False, 'fast_mode': True,
            'pc_ip': '127.0.0.1', 'pc_port': self.pc.port,
            'start_pose': [float(v) for v in start_pose],
            'clock_every_n_cycles': 5,
        }
        overrides.update(params)
        self.node = None
        self.executors, self.threads, self.nodes = [], [], []
        try:
            self.node = SimCellNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in overrides.items()])
            self.probe = Node('probe', context=context)
            self.got = {'clock': [], 'cloud': [], 'image': [], 'info': [], 'truth': [],
                        'status': []}
            self.lock = threading.Lock()
            self._subscribe(Clock, '/clock', 'clock', CLOCK_QOS)
            self._subscribe(PointCloud2, '/scancontrol_pointcloud', 'cloud', SENSOR_QOS)
            self._subscribe(Image, '/camera/image_raw', 'image', IMAGE_QOS)
            self._subscribe(CameraInfo, '/camera/camera_info', 'info', IMAGE_QOS)
            self._subscribe(String, '/sim/ground_truth', 'truth', LATCHED_QOS)
            self._subscribe(String, '/sim/rsi_status', 'status', LATCHED_QOS)
            self.drop_arc = self.probe.create_client(Trigger, '/sim/drop_arc')
            self.transfer = self.probe.create_client(SetBool, '/scancontrol/profile_transfer')
            self.trigger = self.probe.create_client(Trigger, '/camera/trigger')
            # each node on an executor and thread of its own, as each runs in a process
            for node in (self.node, self.probe):
                executor = SingleThreadedExecutor(context=context)
                executor.add_node(node)
                thread = threading.Thread(target=executor.spin, daemon=True)
                thread.start()
                self.executors.append(executor)
                self.threads.append(thread)
                self.nodes.append(node)
        except BaseException:
            self.close()
            raise

    def _subscribe(self, msg_type, topic, key, qos) -> None:
        def on_message(msg):
            with self.lock:
                self.got[key].append((time.monotonic(), msg))
        self.probe.create_subscription(msg_type, topic, on_message, qos)

    def messages(self, key: str) -> list:
        with self.lock:
            return [msg for _, msg in self.got[key]]

    def timed(self, key: str) -> list:
        with self.lock:
            return list(self.got[key])

    def sim_time_s(self) -> float | None:
        """The latest /clock, s (None before the first)."""
        with self.lock:
            return stamp_to_seconds(self.got['clock'][-1][1].clock) if self.got['clock'] \
                else None

    def wait_sim_time(self, seconds: float, timeout_s: float = 60.0) -> None:
        """Wait until sim time advanced by ``seconds`` from the latest /clock."""
        assert wait_for(lambda: self.sim_time_s() is not None, timeout_s), \
            'no /clock: is the controller cycling?'
        start = self.sim_time_s()
        assert wait_for(lambda: self.sim_time_s() >= start + seconds, timeout_s), \
            (start, self.sim_time_s())

    def call(self, client, request, timeout_s: float = 30.0):
        assert client.wait_for_service(timeout_sec=timeout_s), client.srv_name
        future = client.call_async(request)
        assert wait_for(future.done, timeout_s), f'{client.srv_name}: no answer'
        return future.result()

    def rsi_status_after(self, sim_time_s: float, timeout_s: float = 30.0) -> dict:
        """The first /sim/rsi_status (JSON) reporting ``sim_time_s`` or later."""
        def latest():
            msgs = self.messages('status')
            return json.loads(msgs[-1].data) if msgs else None
        assert wait_for(lambda: (latest() or {}).get('sim_time_s', -1.0) >= sim_time_s,
                        timeout_s), latest()
        return latest()

    def truth(self) -> dict | None:
        msgs = self.messages('truth')
        return json.loads(msgs[-1].data) if msgs else None

    def close(self) -> None:
        for executor, thread in zip(self.executors, self.threads):
            executor.shutdown()
            thread.join(timeout=10.0)
        for node in self.nodes:
            node.destroy_node()
        if self.node is not None and self.node not in self.nodes:
            self.node.destroy_node()
        self.pc.close()


def tcp_over_groove(tip_height_mm: float, y_mm: float = 60.0) -> tuple[list[float], float]:
    """start_pose (X, Y, Z, A, B, C) with the torch down (A 0, B 90, C 0: tool X = -Z of base)
    over the middle of short_joint's groove; and the TRUE wire tip's height above the work."""
    scene = load_scene(SCENE)
    joint = scene.joints[0]
    truth = load_cell(config_dir() / 'cell' / 'sim_truth')
    point = joint.seam_pose.transform_points(np.array([[0.0, y_mm, tip_height_mm]]))[0]
    pose = Pose.from_kuka(*point, 0.0, 90.0, 0.0)
    model = WelderModel(scene, WelderSpec(wire_diameter_mm=truth.wire_diameter_mm,
                                          stickout_mm=truth.stickout_mm),
                        truth.wire_tip_offset_mm)
    distance, sequence = model.tip_distance_to_work_mm(pose)
    assert sequence == joint.sequence
    return [float(v) for v in point] + [0.0, 90.0, 0.0], distance


@pytest.fixture
def high_cell(ros_context):
    """The torch 60 mm above the groove: the arc cannot strike, the profiler sees the joint."""
    start, distance = tcp_over_groove(60.0)
    assert 50.0 < distance < 70.0
    cell = Cell(ros_context, start, **{'profiler.transfer_on_start': False,
                                        'profiler.rate_hz': 50.0,
                                        'camera.trigger_timeout_s': 60.0,
                                        'max_real_time_factor': 6.0,
                                        'rest_real_time_factor': 1.0})
    yield cell
    cell.close()


def test_clock_profiles_camera_welder_services_and_ground_truth(high_cell):
    cell = high_cell
    # /clock runs: the controller cycles against the PC client
    cell.wait_sim_time(0.5)
    assert cell.pc.answered > 0

    # the latched ground truth (a late subscriber gets it too)
    assert wait_for(lambda: cell.truth() is not None, 30.0)
    truth = cell.truth()
    assert truth['scene'] == 'short_joint'
    assert [j['sequence'] for j in truth['joints']] == [1]
    assert truth['fill'][0]['deposited_length_mm'] == 0.0
    late = Node('late_probe', context=cell.node.context)
    late_truth = []
    late.create_subscription(String, '/sim/ground_truth', late_truth.append, LATCHED_QOS)
    executor = SingleThreadedExecutor(context=cell.node.context)
    executor.add_node(late)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert wait_for(lambda: late_truth, 30.0)
        assert json.loads(late_truth[-1].data)['scene'] == 'short_joint'
    finally:
        stop_spinning(executor, spinner, (late,))

    # no profiles before the transfer is switched on (0.5 s of sim: 25 periods)
    cell.wait_sim_time(0.5)
    assert cell.messages('cloud') == []
    world = cell.node._world
    before_on_s = world.sim_time_s                # the world's latest cycle (in-process)
    response = cell.call(cell.transfer, SetBool.Request(data=True))
    assert response.success and 'started' in response.message
    assert wait_for(lambda: len(cell.messages('cloud')) >= 10, 60.0), len(cell.messages('cloud'))
    clouds = cell.messages('cloud')
    for cloud in clouds:
        assert cloud.header.frame_id == 'scancontrol'
        assert (cloud.height, cloud.width, cloud.point_step) == (1, 1280, 32)
        assert [f.name for f in cloud.fields][:3] == ['x', 'y', 'z']
        assert all(f.datatype == 7 for f in cloud.fields[:3])          # FLOAT32
    stamps = np.array([stamp_to_seconds(c.header.stamp) for c in clouds])
    assert np.allclose(stamps * 50.0, np.round(stamps * 50.0), atol=1e-6), stamps
    assert np.all(np.diff(stamps) > 0)
    assert stamps[0] > before_on_s
    x, z = pointcloud2_to_profile(clouds[-1])
    assert np.isfinite(z).sum() > 1000
    assert 190.0 <= np.nanmin(z) and np.nanmax(z) <= 455.0
    # switched off: no profile is taken after the switch
    assert cell.call(cell.transfer, SetBool.Request(data=False)).success
    after_off_s = world.sim_time_s
    cell.wait_sim_time(0.5)
    stamps = [stamp_to_seconds(c.header.stamp) for c in cell.messages('cloud')]
    assert max(stamps) <= after_off_s + 1e-9, (max(stamps), after_off_s)

    # a software trigger: answered once the frame is out; image and info share its stamp
    response = cell.call(cell.trigger, Trigger.Request(), 60.0)
    assert response.success, response.message

    def matched():
        infos = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in cell.messages('info')}
        return [m for m in cell.messages('image')
                if (m.header.stamp.sec, m.header.stamp.nanosec) in infos]
    assert wait_for(lambda: matched(), 60.0)
    image = matched()[-1]
    assert (image.width, image.height, image.encoding) == (2448, 2048, 'mono8')
    assert image.header.frame_id == 'camera'
    stamp_s = stamp_to_seconds(image.header.stamp)
    assert (stamp_s - 1.0) / CYCLE_S == pytest.approx(round((stamp_s - 1.0) / CYCLE_S), abs=1e-3)
    info = next(m for m in cell.messages('info') if m.header.stamp == image.header.stamp)
    nominal = load_cell(REPO_ROOT / 'config' / 'cell')
    np.testing.assert_allclose(np.array(info.k).reshape(3, 3), nominal.camera.camera_matrix)

    # the arc-on output 60 mm above the work strikes nothing: the datagrams go on
    # reporting no arc, the power source ready
    applied = cell.pc.switch(ARC)
    cell.wait_sim_time(0.2)
    inputs = cell.pc.inputs_from(applied)
    assert not inputs.arc_established and inputs.process_ready
    assert cell.pc.inputs[-1][1] == inputs and world.status().arc is None
    # the touch-sense output: the wire hangs in the air, the touch input stays off
    applied = cell.pc.switch(WelderOutputs(touch_sense=True))
    cell.wait_sim_time(0.2)
    assert not cell.pc.inputs_from(applied).wire_touch and world.status().touch_sensing
    cell.pc.switch(WelderOutputs())
    response = cell.call(cell.drop_arc, Trigger.Request())
    assert not response.success and response.message == 'no arc burns'


def test_a_reply_held_back_holds_sim_time_instead_of_counting_late(high_cell):
    cell = high_cell
    cell.wait_sim_time(0.3)
    # 0.8 s of wall time unanswered: less than fast_link_timeout_s (2 s)
    held_until = cell.pc.hold(0.8)
    assert wait_for(lambda: time.monotonic() > held_until + 0.05, 10.0)
    held = list(cell.pc.ipocs_in_hold)
    # the same cycle was sent again and again (every fast_reply_timeout_ms): one IPOC,
    # or two if a reply that came late before the hold had the previous one resent
    assert len(held) >= 3 and 1 <= len(set(held)) <= 2, held
    # sim time stood: no /clock beyond the held cycle (in fast mode IPOC = sim ms)
    held_s = max(held) / 1000.0
    clocks = [(wall, stamp_to_seconds(m.clock)) for wall, m in cell.timed('clock')]
    assert any(wall < held_until for wall, _ in clocks)
    assert all(t <= held_s + 1e-6 for wall, t in clocks if wall < held_until), \
        [t for wall, t in clocks if wall < held_until and t > held_s + 1e-6]
    cell.wait_sim_time(0.3)                                    # it goes on
    status = cell.rsi_status_after(cell.sim_time_s())
    # no cycle counted late, RSI still active
    assert status['active'] and status['delay'] == 0 and status['late_in_row'] == 0, status


def test_past_the_link_timeout_unanswered_cycles_count_late(ros_context):
    start, _ = tcp_over_groove(60.0)
    cell = Cell(ros_context, start, **{'fast_link_timeout_s': 0.2, 'timeout_cycles': 1000,
                                        'profiler.transfer_on_start': False})
    try:
        cell.wait_sim_time(0.3)
        held_until = cell.pc.hold(1.0)
        assert wait_for(lambda: time.monotonic() > held_until + 0.05, 10.0)
        # after 0.2 s the PC counts as gone: each reply timeout (50 ms) is a late cycle
        # and the next IPOC goes out
        held = cell.pc.ipocs_in_hold
        assert len(set(held)) >= 3, held
        cell.wait_sim_time(0.3)
        status = cell.rsi_status_after(cell.sim_time_s())
        assert status['active'] and status['delay'] >= 2 and status['late_in_row'] == 0, status
    finally:
        cell.close()


def test_a_resting_torch_with_the_arc_on_deposits_for_sim_time_at_wall_pace(ros_context):
    """The regression test of the old design (the welder on its own node deposited for
    the wall latency between arc on and arc off times the speed-up while the torch
    rested): at max_real_time_factor 6, rest_real_time_factor 1, 1 s of wall time with
    the arc on deposits about 1 s of wire, not 6."""
    scene = load_scene(SCENE)
    # the wire tip ~3.5 mm above the root face (the true tip is 1 mm off the TCP)
    start, distance = tcp_over_groove(scene.joints[0].groove.root_face_mm + 3.5)
    assert 0.0 < distance < 8.0, distance          # within the welder's arc start distance
    # no profiles: the less each cycle costs, the faster a cycle at 6 x could run (with
    # rest_real_time_factor 0 this test deposits 3-5 s of wire here, over the bound)
    cell = Cell(ros_context, start, **{'max_real_time_factor': 6.0,
                                        'rest_real_time_factor': 1.0,
                                        'profiler.transfer_on_start': False})
    try:
        cell.wait_sim_time(0.2)
        # resting, sim time runs at about wall pace (a factor 2-3 either way: a loaded VM)
        with cell.lock:
            wall0, clock0 = cell.got['clock'][-1]
        assert wait_for(lambda: cell.timed('clock')[-1][0] >= wall0 + 1.5, 60.0)
        wall1, clock1 = cell.timed('clock')[-1]
        pace = (stamp_to_seconds(clock1.clock) - stamp_to_seconds(clock0.clock)) / (wall1 - wall0)
        assert 0.3 < pace < 2.0, pace
        assert wait_for(lambda: cell.truth() is not None, 30.0)
        assert cell.truth()['fill'][0]['deposited_area_mm2_mean'] == 0.0

        # the PC's reply switches the arc on; the datagrams report it established
        wall_on = time.monotonic()
        applied = cell.pc.switch(ARC)
        assert wait_for(lambda: cell.pc.inputs[-1][1].arc_established, 30.0)
        time.sleep(1.0)                           # the arc burns, the torch rests
        # an injected fault puts it out; the arc-on output alone does not strike again
        response = cell.call(cell.drop_arc, Trigger.Request())
        wall_off = time.monotonic()
        assert response.success and response.message == 'arc dropped'
        burned_wall_s = wall_off - wall_on        # the wall time the arc burned at most
        assert wait_for(lambda: not cell.pc.inputs[-1][1].arc_established, 30.0)
        cell.wait_sim_time(0.1)
        assert not cell.pc.inputs[-1][1].arc_established
        cell.pc.switch(WelderOutputs())

        # the deposits after arc off
        assert wait_for(lambda: cell.truth()['fill'][0]['deposited_area_mm2_mean'] > 0.0, 30.0)
        truth = cell.truth()
        fill = truth['fill'][0]
        length = truth['joints'][0]['groove']['length_mm']
        volume = fill['deposited_area_mm2_mean'] * length
        world = cell.node._world
        spec = world.welder.spec
        rate = spec.wire_area_mm2 * WIRE_FEED_M_S * 1000.0 * spec.deposition_coefficient
        # the sim time the arc burned, from the datagrams' arc-established input (in fast
        # mode the IPOC is the sim time in ms)
        log = [(at, inputs.arc_established) for at, inputs in list(cell.pc.inputs)
               if at >= applied]
        on_ms = next(at for at, established in log if established)
        off_ms = next(at for at, established in log if at > on_ms and not established)
        burned_sim_s = (off_ms - on_ms) / 1000.0
        # the deposit is the wire melted over that sim time (the cycles that ran)
        assert volume == pytest.approx(rate * burned_sim_s, rel=0.05, abs=rate * 5 * CYCLE_S)
        # and that sim time passed at rest pace, not at 6 x the wall clock: at most
        # about 2 s of arc for the ~1 s it burned (the old design: ~6 s and more)
        bound_s = 2.0 * max(1.0, burned_wall_s)
        assert 0.0 < volume <= rate * bound_s, (volume, rate * bound_s, burned_wall_s)
        assert burned_sim_s <= bound_s, (burned_sim_s, burned_wall_s)
        # all of it went where the wire rests: one bin along the seam
        assert fill['deposited_length_mm'] == pytest.approx(1.0)
    finally:
        cell.close()
