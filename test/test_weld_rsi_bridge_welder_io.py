"""welder_io over rsi_bridge: the welder's interface served over the robot's I/O.

The bridge node and welder_io run in this process; the simulated controller
answers the bridge over real UDP with a power source on its I/O (sampled as
each datagram goes out). Checked: an arc switched on through
``/welder/set_arc`` is answered once the robot reports it established, with
the set-points in the datagrams and in ``/welder/state``; one that never
establishes is refused after ``arc_start_timeout_s`` of the robot's clock and
switched off again; touch sensing answers with the touch input read with the
voltage on; while a move executes only arc off is taken, and it stops a move
that welds with the arc off and the reason in the move's result.
"""

from __future__ import annotations

import sys
import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool

from test_weld_rsi_bridge_node import Spinner, wait_for
from test_weld_rsi_bridge_welder import CHANNELS_FILE, CONFIG_FILE, PowerSource
from weld_core.action_client import ThreadSafeActionClient
from weld_core.conversions import pose_to_stamped
from weld_core.frames import Pose
from weld_core.qos import STATE_QOS
from weld_interfaces.action import MoveLinear
from weld_interfaces.msg import WelderState
from weld_interfaces.srv import SetArc
from weld_rsi_bridge.protocol import load_rsi_config
from weld_rsi_bridge.rsi_bridge_node import RsiBridgeNode
from weld_rsi_bridge.welder_channels import WelderOutputs, load_welder_channels
from weld_rsi_bridge.welder_io_node import WelderIoNode
from weld_sim.rsi_robot import RsiRobot, RsiRobotLoop

START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)
WIRE_FEED_M_S = 0.08


class Operator(Node):
    """The welder's interface as the sequencer and touch sensing use it."""

    def __init__(self, context):
        super().__init__('welder_io_test_client', context=context)
        self.arc = self.create_client(SetArc, '/welder/set_arc')
        self.touch = self.create_client(SetBool, '/welder/touch_sensing')
        self.move = ThreadSafeActionClient(self, MoveLinear, '/rsi/move_linear')
        self.states: list[WelderState] = []
        self.create_subscription(WelderState, '/welder/state', self.states.append, STATE_QOS)

    def set_arc(self, on: bool) -> SetArc.Response:
        assert self.arc.wait_for_service(timeout_sec=10.0)
        return wait_for(self.arc.call_async(SetArc.Request(
            arc_on=on, wire_feed_speed=WIRE_FEED_M_S if on else 0.0, current=144.0,
            voltage=21.9)))

    def set_touch(self, on: bool) -> SetBool.Response:
        assert self.touch.wait_for_service(timeout_sec=10.0)
        return wait_for(self.touch.call_async(SetBool.Request(data=on)))

    def send_weld(self, frame):
        goal = MoveLinear.Goal(target=pose_to_stamped(Pose.from_kuka(*frame), 'base',
                                                      self.get_clock().now().to_msg()),
                               speed=0.02, acceleration=0.5, arc_on=True,
                               wire_feed_speed=WIRE_FEED_M_S, current=144.0, voltage=21.9)
        assert self.move.wait_for_server(timeout_sec=10.0)
        handle = wait_for(self.move.send_goal_async(goal))
        assert handle.accepted
        return handle


@pytest.fixture
def cell(ros_context):
    """Bridge, welder_io and an operator, with a power source on the simulated robot's I/O."""
    channels = load_welder_channels(CHANNELS_FILE)
    made = []

    def make(power: PowerSource):
        bridge = RsiBridgeNode(context=ros_context, parameter_overrides=[
            Parameter('rsi_config', value=str(CONFIG_FILE)), Parameter('port', value=0),
            Parameter('bind_ip', value='127.0.0.1'), Parameter('robot_ip', value='127.0.0.1'),
            Parameter('welder_io_file', value=str(CHANNELS_FILE)),
            Parameter('stamp_from_ipoc', value=True), Parameter('pose_publish_every_n', value=10),
            Parameter('rt_priority', value=0)])
        welder = WelderIoNode(context=ros_context, parameter_overrides=[
            Parameter('arc_start_timeout_s', value=0.2)])
        operator = Operator(ros_context)
        robot = RsiRobot(load_rsi_config(CONFIG_FILE), START, 'relative',
                         input_fields=channels.input_fields)
        loop = RsiRobotLoop(robot, ('127.0.0.1', bridge.server.port),
                            bind_address=('127.0.0.1', 0), on_sample=power.on_sample)
        spinner = Spinner(ros_context, [bridge, welder, operator])
        loop.start()
        made.append((spinner, loop, (operator, welder, bridge)))
        deadline = time.monotonic() + 10.0
        while not operator.states and time.monotonic() < deadline:
            time.sleep(0.02)
        assert operator.states, 'no /welder/state from the bridge\'s I/O'
        return operator, robot

    yield make, channels
    for spinner, loop, nodes in made:
        loop.stop()
        spinner.stop()
        for node in nodes:
            node.destroy_node()


def _outputs(power: PowerSource, predicate) -> WelderOutputs:
    """The power source's outputs once they satisfy ``predicate``: the answer comes once
    a reply carried them, the power source has them with the datagram after it."""
    deadline = time.monotonic() + 2.0
    while not predicate(power.log[-1][1]) and time.monotonic() < deadline:
        time.sleep(0.005)
    return power.log[-1][1]


def test_arc_on_answers_once_established_and_arc_off_once_sent(cell):
    make, channels = cell
    power = PowerSource(channels, strike_cycles=3)
    operator, _ = make(power)
    response = operator.set_arc(True)
    assert response.success, response.message
    assert response.message == 'arc on: 80.0 mm/s, 144 A, 21.9 V'
    # the datagrams carried the outputs with the set-points (wire feed in m/min)
    assert _outputs(power, lambda o: o.arc_on) == WelderOutputs(
        arc_on=True, gas=True, wire_feed_m_min=WIRE_FEED_M_S * 60.0, current_a=144.0,
        voltage_v=21.9)
    deadline = time.monotonic() + 5.0
    while not operator.states[-1].arc_on and time.monotonic() < deadline:
        time.sleep(0.02)
    state = operator.states[-1]
    assert state.arc_on and state.wire_feed_speed == pytest.approx(WIRE_FEED_M_S)
    assert state.current == 144.0 and state.voltage == pytest.approx(21.9)
    # touch sensing off leaves the arc alone (it is the arc's own request)
    response = operator.set_touch(False)
    assert response.success and response.message == 'touch sensing off'
    assert _outputs(power, lambda o: True).arc_on
    response = operator.set_arc(False)
    assert response.success and response.message == 'arc off'
    off = _outputs(power, lambda o: not o.arc_on)
    assert not off.arc_on and not off.gas


def test_an_arc_that_does_not_establish_is_refused_and_switched_off(cell):
    make, channels = cell
    power = PowerSource(channels, strike_cycles=10**6)
    operator, _ = make(power)
    response = operator.set_arc(True)
    assert not response.success
    assert response.message == 'arc not established within 0.2 s of arc on: arc off'
    assert not _outputs(power, lambda o: not o.arc_on).arc_on
    # it waited the robot's clock: 0.2 s of 4 ms cycles with the arc on, not a wall time
    on = [entry[0] for entry in power.log if entry[1].arc_on]
    assert 0.2 <= (on[-1] - on[0]) / 1000.0 < 0.3


@pytest.mark.parametrize('plate_z_mm, expected', [(160.0, 'touching'), (100.0, 'not touching')])
def test_touch_sensing_answers_with_the_input_read_with_the_voltage_on(cell, plate_z_mm,
                                                                       expected):
    make, channels = cell
    power = PowerSource(channels, plate_z_mm=plate_z_mm)
    operator, _ = make(power)
    response = operator.set_touch(True)
    assert response.success and response.message == f'touch sensing on: {expected}'
    assert _outputs(power, lambda o: o.touch_sense).touch_sense
    deadline = time.monotonic() + 5.0
    while operator.states[-1].touching != (expected == 'touching') and \
            time.monotonic() < deadline:
        time.sleep(0.02)
    assert operator.states[-1].touching == (expected == 'touching')
    response = operator.set_touch(False)
    assert response.success and response.message == 'touch sensing off'
    assert not _outputs(power, lambda o: not o.touch_sense).touch_sense


def test_during_a_weld_only_arc_off_is_taken_and_it_stops_the_pass(cell):
    make, channels = cell
    power = PowerSource(channels, strike_cycles=2)
    operator, robot = make(power)
    handle = operator.send_weld((350.0, 300.0, 150.0, 0.0, 90.0, 0.0))   # 100 mm at 20 mm/s
    deadline = time.monotonic() + 10.0
    while robot.position_mm[1] < START[1] + 10.0 and time.monotonic() < deadline:
        time.sleep(0.02)
    refused = operator.set_touch(True)
    assert not refused.success and 'the arc is on' in refused.message
    response = operator.set_arc(False)
    assert response.success, response.message
    result = wait_for(handle.get_result_async(), 30.0).result
    assert not result.success
    assert result.message.startswith('arc switched off by command after ')
    assert result.message.endswith(' mm of the pass: motion stopped')
    assert not _outputs(power, lambda o: not o.arc_on).arc_on
    # stopped on a ramp well short of the target
    assert robot.position_mm[1] < 280.0
    position = robot.position_mm.copy()
    time.sleep(0.2)
    assert (robot.position_mm == position).all()


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-v']))
