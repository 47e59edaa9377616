"""The welder over the RSI channels: the channel map, the arc in the RSI loop, the world's I/O.

Checked: the channel file's validation (each refusal names the signal and the
field); encoding and decoding both ends (bits of a shared word, active low);
over real UDP between the bridge's loop and the simulated controller, a move
that welds switches the arc on in the reply, holds its pose until the
robot's datagram reports the arc established, runs its path, and switches the
arc off in the cycle the path ends, all counted in the robot's cycles (the
same hold for a slow and a fast power source's strike, whatever the PC's
latency); an arc that never establishes fails the move without motion; one
lost mid-pass stops the path on a ramp with the arc off; a bridge without the
channels refuses to weld. The simulated cell's world strikes and stops the
arc and switches touch sensing from the outputs it is sent, and reports
arc established and wire touch as the inputs.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

from conftest import REPO_ROOT
from test_weld_rsi_bridge_loop import START, Cell
from weld_core.frames import kuka_abc_to_matrix
from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.errors import RsiConfigError
from weld_rsi_bridge.protocol import load_rsi_config, parse_rsi_config
from weld_rsi_bridge.udp_server import RsiServer
from weld_rsi_bridge.welder_channels import (WelderInputs, WelderOutputs, load_welder_channels,
                                             parse_welder_channels)
from weld_sim.rsi_robot import RsiRobot, RsiRobotLoop

CHANNELS_FILE = REPO_ROOT / 'config' / 'cell' / 'welder_io.yaml'
CONFIG_FILE = REPO_ROOT / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml'
ARC = WelderOutputs(arc_on=True, gas=True, wire_feed_m_min=4.6, current_a=144.0, voltage_v=21.9)


@pytest.fixture(scope='module')
def channels():
    return load_welder_channels(CHANNELS_FILE)


# --- the channel map ------------------------------------------------------------------


def test_the_shipped_map_fits_every_shipped_rsi_configuration(channels):
    for path in sorted((REPO_ROOT / 'config' / 'rsi').glob('*/*.xml')):
        channels.check(load_rsi_config(path))


def _map(**changes):
    data = yaml.safe_load(CHANNELS_FILE.read_text())
    for dotted, value in changes.items():
        section, _, name = dotted.partition('__')
        if value is None:
            data[section].pop(name)
        else:
            data[section][name] = value
    return data


@pytest.mark.parametrize('changes, message', [
    ({'outputs__arc_on': None}, 'outputs.arc_on is required'),
    ({'inputs__arc_established': None}, 'inputs.arc_established is required'),
    ({'outputs__arc_strike': {'field': 'DiO', 'bit': 5}}, "unknown signals ['arc_strike']"),
    ({'outputs__gas': {'field': 'DiO', 'bit': 0}}, 'gas and arc_on share DiO bit 0'),
    ({'outputs__gas': {'field': 'DiO'}}, 'gas and arc_on share DiO'),
    ({'outputs__gas': {'field': 'DiO', 'bit': 40}}, 'outputs.gas: bit 40 is not 0..31'),
    ({'inputs__wire_touch': {'field': 'Digin.i3', 'active': 'sideways'}},
     "inputs.wire_touch: active 'sideways' is not high or low"),
    ({'inputs__wire_touch': {'channel': 'Digin.i3'}}, 'inputs.wire_touch: give {field:'),
])
def test_a_bad_channel_file_is_refused_naming_the_signal(changes, message):
    with pytest.raises(RsiConfigError) as error:
        parse_welder_channels(_map(**changes))
    assert message in str(error.value)


def test_a_map_the_rsi_configuration_does_not_carry_is_refused(channels):
    text = CONFIG_FILE.read_text().replace('<ELEMENT TAG="Digin.i1" TYPE="BOOL" INDX="4" />', '')
    with pytest.raises(RsiConfigError, match="welder input 'arc_established': SEND has no "
                                             "'Digin.i1'"):
        channels.check(parse_rsi_config(text))
    text = CONFIG_FILE.read_text().replace('TAG="Weld.WFS" TYPE="DOUBLE"', 'TAG="Weld.WFS" '
                                                                           'TYPE="LONG"')
    with pytest.raises(RsiConfigError, match="set-point 'wire_feed_m_min': RECEIVE has no "
                                             "DOUBLE field 'Weld.WFS'"):
        channels.check(parse_rsi_config(text))
    with pytest.raises(RsiConfigError, match='welder channel file .*nowhere.yaml'):
        load_welder_channels('/nowhere.yaml')


def test_outputs_and_inputs_round_trip_keeping_the_other_bits_of_a_word():
    channels = parse_welder_channels(_map(
        outputs__touch_sense={'field': 'DiO', 'bit': 3, 'active': 'low'},
        inputs__process_ready={'field': 'Digin.i2', 'active': 'low'}))
    values = channels.encode_outputs(ARC, {'DiO': 0b1000000})
    # arc on (bit 0), gas (bit 1), touch sense off but active low (bit 3 set), bit 6 kept
    assert values['DiO'] == 0b1001011
    assert values['Weld.WFS'] == 4.6 and values['Weld.I'] == 144.0
    assert channels.decode_outputs(values) == ARC
    inputs = WelderInputs(arc_established=True, process_ready=True, wire_touch=False)
    encoded = channels.encode_inputs(inputs)
    assert encoded == {'Digin.i1': 1, 'Digin.i2': 0, 'Digin.i3': 0}
    assert channels.decode_inputs(encoded) == inputs
    # a field the datagram lacks reads as 0: an active-low input is then on
    assert channels.decode_inputs({}).process_ready


# --- the arc in the RSI loop, over real UDP ---------------------------------------------


class PowerSource:
    """The robot's side of the welder, sampled as each datagram goes out (as sim_cell does).

    It follows the outputs of the reply applied last; the arc is established
    ``strike_cycles`` after arc on (1: in the cycle it is switched on) and goes
    out ``drop_after_cycles`` after it; the wire touches with the touch-sensing
    voltage on and the TCP at or below ``plate_z_mm``.
    """

    def __init__(self, channels, strike_cycles: int = 3, drop_after_cycles: int | None = None,
                 plate_z_mm: float = -1e9):
        self.channels = channels
        self.strike_cycles = strike_cycles
        self.drop_after_cycles = drop_after_cycles
        self.plate_z_mm = plate_z_mm
        self.burning = 0            # cycles the arc has been on (0: off)
        # (IPOC, outputs, TCP, inputs) of every datagram
        self.log: list[tuple[int, WelderOutputs, np.ndarray, WelderInputs]] = []

    def on_sample(self, robot: RsiRobot) -> None:
        outputs = self.channels.decode_outputs(robot.received)
        self.burning = self.burning + 1 if outputs.arc_on else 0
        established = self.strike_cycles <= self.burning and (
            self.drop_after_cycles is None or self.burning < self.drop_after_cycles)
        touching = outputs.touch_sense and robot.position_mm[2] <= self.plate_z_mm
        inputs = WelderInputs(arc_established=established, process_ready=True,
                              wire_touch=touching)
        self.log.append((robot.ipoc, outputs, robot.position_mm.copy(), inputs))
        robot.set_inputs(self.channels.encode_inputs(inputs))


class WeldingCell(Cell):
    """The bridge's loop and the simulated controller, with a power source on the robot's I/O."""

    def __init__(self, channels, power: PowerSource, welder=True, fast: bool = True,
                 arc_start_timeout_s: float = 0.2):
        config = load_rsi_config(CONFIG_FILE)
        self.controller = RsiController(config, 'relative', 0.004,
                                        welder=channels if welder else None,
                                        arc_start_timeout_s=arc_start_timeout_s)
        self.server = RsiServer(config, self.controller, bind_ip='127.0.0.1', port=0,
                                robot_ip='127.0.0.1', ros_timeout_s=0.0)
        self.robot = RsiRobot(config, START, 'relative', input_fields=channels.input_fields)
        self.power = power
        self.loop = RsiRobotLoop(self.robot, ('127.0.0.1', self.server.port), fast_mode=fast,
                                 bind_address=('127.0.0.1', 0), on_sample=power.on_sample)

    def weld(self, target_frame, speed_mm_s=20.0, arc=ARC, timeout_s=30.0, touch=False):
        handle = self.controller.plan_move(kuka_abc_to_matrix(*target_frame[3:]),
                                           np.array(target_frame[:3]), speed_mm_s, 500.0)
        handle.arc = None if touch else arc
        handle.stop_on_touch = touch
        self.controller.submit(('move', handle))
        assert handle.done.wait(timeout_s), 'move did not finish'
        time.sleep(0.05)            # the cycles after its end
        return handle

    def weld_under_way(self):
        """A 100 mm weld at 20 mm/s, sent and a tenth of it done (its handle)."""
        handle = self.controller.plan_move(kuka_abc_to_matrix(0.0, 90.0, 0.0),
                                           np.array([350.0, 300.0, 150.0]), 20.0, 500.0)
        handle.arc = ARC
        self.controller.submit(('move', handle))
        deadline = time.monotonic() + 10.0
        while handle.progress < 0.1 and time.monotonic() < deadline:
            time.sleep(0.01)
        return handle


def _cycles(log, first_ipoc, last_ipoc):
    return [entry for entry in log if first_ipoc <= entry[0] <= last_ipoc]


@pytest.mark.parametrize('strike_cycles', [1, 5])
def test_a_weld_strikes_holds_until_established_and_ends_the_arc_with_the_path(
        channels, strike_cycles):
    # fast mode: a slow reply holds the cycle instead of making it late, so the
    # cycles counted below are exact however loaded the machine is
    target = (350.0, 230.0, 150.0, 0.0, 90.0, 0.0)         # 30 mm at 20 mm/s
    power = PowerSource(channels, strike_cycles=strike_cycles)
    with WeldingCell(channels, power) as cell:
        handle = cell.weld(target)
        assert handle.success, handle.message
        log = power.log
    on = [i for i, (_, outputs, _, _) in enumerate(log) if outputs.arc_on]
    assert on, 'the arc was never switched on'
    first_on, last_on = on[0], on[-1]
    assert on == list(range(first_on, last_on + 1))          # one unbroken arc
    assert log[first_on][1] == ARC                            # the set-points came with it
    moved = [i for i in range(1, len(log)) if not np.array_equal(log[i][2], log[i - 1][2])]
    # (each entry: a datagram as it goes out, the outputs of the reply applied last,
    # the TCP and the inputs it carries)
    # the pose held while the arc was struck: the reply to the datagram that reports
    # the arc established carries the path's first step
    assert moved[0] == first_on + strike_cycles
    assert handle.started_ipoc == log[moved[0]][0] - 4
    # the reply after the path's last step switches the arc off: no stationary arc
    assert moved[-1] == last_on
    assert handle.finished_ipoc == log[last_on][0]
    assert np.allclose(log[-1][2], target[:3], atol=0.01)
    assert not log[-1][1].arc_on and log[-1][1].wire_feed_m_min == 4.6


def test_an_arc_that_never_establishes_fails_the_move_without_motion(channels):
    power = PowerSource(channels, strike_cycles=10**6)
    with WeldingCell(channels, power, arc_start_timeout_s=0.2) as cell:
        handle = cell.weld((350.0, 230.0, 150.0, 0.0, 90.0, 0.0))
        log = power.log
    assert not handle.success
    assert handle.message == 'arc not established within 0.2 s of arc on: no motion'
    assert handle.started_ipoc is None
    assert all(np.allclose(p, START[:3]) for _, _, p, _ in log)
    on = [outputs.arc_on for _, outputs, _, _ in log]
    assert sum(on) == 50                                       # 0.2 s of 4 ms cycles, then off
    assert not on[-1]


def test_an_arc_lost_mid_pass_stops_the_path_on_a_ramp_with_the_arc_off(channels):
    power = PowerSource(channels, strike_cycles=2, drop_after_cycles=200)
    with WeldingCell(channels, power) as cell:
        handle = cell.weld((350.0, 300.0, 150.0, 0.0, 90.0, 0.0))   # 100 mm: lost on the way
        log = power.log
    assert not handle.success
    assert handle.message.startswith('arc lost after ')
    assert handle.message.endswith(' mm of the pass: motion stopped, arc off')
    done_mm = float(handle.message.split('after ')[1].split(' mm')[0])
    # out 200 cycles after arc on, lost 5 cycles (arc_loss_s) later: ~200 cycles of path
    # at 20 mm/s less the 0.4 mm the ramp up cost
    assert 15.0 < done_mm < 16.5
    assert not log[-1][1].arc_on
    end = log[-1][2]
    # stopped on a ramp (0.4 mm at 500 mm/s^2), far from the target
    assert done_mm + 0.2 < end[1] - START[1] < done_mm + 0.6


def test_a_bridge_without_the_welder_channels_refuses_to_weld(channels):
    power = PowerSource(channels)
    with WeldingCell(channels, power, welder=False) as cell:
        handle = cell.weld((350.0, 230.0, 150.0, 0.0, 90.0, 0.0))
    assert not handle.success
    assert 'no welder channels' in handle.message
    assert not any(outputs.arc_on for _, outputs, _, _ in power.log)


def test_outside_a_weld_the_outputs_are_set_by_command_and_a_weld_owns_them(channels):
    power = PowerSource(channels)
    with WeldingCell(channels, power) as cell:
        cell.controller.submit(('welder', WelderOutputs(gas=True, wire_feed_m_min=2.0)))
        time.sleep(0.1)
        assert power.log[-1][1] == WelderOutputs(gas=True, wire_feed_m_min=2.0)
        handle = cell.weld((350.0, 210.0, 150.0, 0.0, 90.0, 0.0))
        assert handle.success, handle.message
        during = [outputs for _, outputs, _, _ in power.log if outputs.arc_on]
        assert during and all(outputs == ARC for outputs in during)
    # after the weld: arc and gas off, the set-points left as they were
    assert power.log[-1][1] == WelderOutputs(wire_feed_m_min=4.6, current_a=144.0, voltage_v=21.9)


# --- touch sensing as a guarded move ---------------------------------------------------

PLATE_Z_MM = 123.4567


@pytest.mark.parametrize('speed_mm_s', [5.0, 10.0, 20.0])
def test_a_guarded_move_stops_in_the_cycle_the_wire_touches(channels, speed_mm_s):
    power = PowerSource(channels, plate_z_mm=PLATE_Z_MM)
    with WeldingCell(channels, power) as cell:
        handle = cell.weld((350.0, 200.0, 100.0, 0.0, 90.0, 0.0), speed_mm_s=speed_mm_s,
                           touch=True)
        log = power.log
    assert handle.success and handle.touched, handle.message
    contact_z = handle.final_frame[2]
    # the first datagram at or below the plate stopped it: past the surface by less
    # than one cycle's travel, and the robot stays there
    assert PLATE_Z_MM - speed_mm_s * 0.004 < contact_z <= PLATE_Z_MM
    touching = [i for i, entry in enumerate(log) if entry[3].wire_touch]
    first = touching[0]
    assert log[first][2][2] == pytest.approx(contact_z, abs=1e-9)
    assert all(np.allclose(entry[2], log[first][2]) for entry in log[first:])
    # the sensing voltage was on for the move only (the reply to the touching datagram,
    # planned before it was read, still has it on)
    sensing = [i for i, entry in enumerate(log) if entry[1].touch_sense]
    assert sensing == list(range(sensing[0], first + 2))
    assert not log[-1][1].touch_sense


def test_a_guarded_move_that_meets_nothing_ends_at_its_target_untouched(channels):
    power = PowerSource(channels, plate_z_mm=50.0)
    with WeldingCell(channels, power) as cell:
        handle = cell.weld((350.0, 200.0, 140.0, 0.0, 90.0, 0.0), touch=True)
        log = power.log
    assert handle.success and not handle.touched
    assert np.allclose(log[-1][2], (350.0, 200.0, 140.0), atol=0.01)
    assert not log[-1][1].touch_sense


def test_a_guarded_move_already_touching_does_not_move(channels):
    power = PowerSource(channels, plate_z_mm=200.0)      # the start is below the "plate"
    with WeldingCell(channels, power) as cell:
        handle = cell.weld((350.0, 200.0, 100.0, 0.0, 90.0, 0.0), touch=True)
        log = power.log
    assert handle.success and handle.touched
    assert all(np.allclose(entry[2], START[:3]) for entry in log)


def test_a_cancelled_weld_takes_the_arc_off_at_once_and_stops_on_a_ramp(channels):
    power = PowerSource(channels, strike_cycles=2)
    with WeldingCell(channels, power, fast=False) as cell:
        handle = cell.weld_under_way()
        cell.controller.submit(('cancel', handle))
        assert handle.done.wait(10.0)
        time.sleep(0.05)
        log = power.log
    assert not handle.success and handle.message == 'cancelled'
    off = next(i for i in range(len(log)) if i and log[i - 1][1].arc_on and not log[i][1].arc_on)
    moved = [i for i in range(1, len(log)) if not np.array_equal(log[i][2], log[i - 1][2])]
    # the arc went off while the ramp was still moving the torch (0.4 mm at 500 mm/s^2)
    assert off < moved[-1]
    assert not any(entry[1].arc_on for entry in log[off:])


def test_during_a_weld_only_all_off_is_taken_and_it_stops_the_pass(channels):
    power = PowerSource(channels, strike_cycles=2)
    with WeldingCell(channels, power, fast=False) as cell:
        handle = cell.weld_under_way()
        # the snapshot reports the outputs of the last reply and the inputs read
        snapshot = cell.controller.snapshot
        assert snapshot.welder_outputs == ARC and snapshot.welder_inputs.arc_established
        # anything but all off is ignored while the move owns the outputs
        cell.controller.submit(('welder', WelderOutputs(touch_sense=True)))
        time.sleep(0.05)
        assert not handle.done.is_set() and power.log[-1][1] == ARC
        cell.controller.submit(('welder', WelderOutputs()))
        assert handle.done.wait(10.0)
        time.sleep(0.05)
        log = power.log
    assert not handle.success
    assert handle.message.startswith('arc switched off by command after ')
    assert handle.message.endswith(' mm of the pass: motion stopped')
    assert log[-1][1] == WelderOutputs()
    # stopped on a ramp, far short of the target
    assert log[-1][2][1] < 290.0


def test_an_rsi_stop_switches_every_output_off_and_a_plain_move_with_the_arc_on_is_refused(
        channels):
    power = PowerSource(channels, strike_cycles=2)
    with WeldingCell(channels, power) as cell:
        cell.controller.submit(('welder', ARC))           # the arc on outside a move
        time.sleep(0.05)
        handle = cell.controller.plan_move(kuka_abc_to_matrix(0.0, 90.0, 0.0),
                                           np.array([350.0, 210.0, 150.0]), 20.0, 500.0)
        cell.controller.submit(('move', handle))
        assert handle.done.wait(5.0)
        assert not handle.success and 'switch it off first' in handle.message
        assert all(np.allclose(entry[2], START[:3]) for entry in power.log)
        cell.controller.submit(('stop', 'test'))
        time.sleep(0.05)
        # the reply with the stop signal carries every output off (the robot ends RSI
        # with it: no datagram after it)
        assert not cell.robot.active
        assert channels.decode_outputs(cell.robot.received) == WelderOutputs()


def test_the_bridge_refuses_arc_on_without_gas_or_wire_feed():
    from types import SimpleNamespace

    from weld_rsi_bridge.conversions import welder_outputs_from_request
    from weld_rsi_bridge.errors import LimitError

    def request(**fields):
        values = dict(arc_on=False, gas=False, wire_inch=False, touch_sense=False,
                      wire_feed_speed=0.0, current=0.0, voltage=0.0)
        values.update(fields)
        return SimpleNamespace(**values)

    outputs = welder_outputs_from_request(request(arc_on=True, gas=True, wire_feed_speed=0.08,
                                                  current=144.0, voltage=21.9))
    assert outputs.wire_feed_m_min == pytest.approx(4.8) and outputs.arc_on
    for bad in (dict(arc_on=True, gas=True), dict(arc_on=True, wire_feed_speed=0.08),
                dict(wire_feed_speed=-1.0), dict(current=float('nan'))):
        with pytest.raises(LimitError):
            welder_outputs_from_request(request(**bad))
