"""The simulated controller's RSI side with a hand-written PC client over UDP.

Shows the exact XML it sends, IPOC handling, relative and absolute
corrections, Delay counting, HOLDON, the stop after Timeout (KSS29002), the
correction limits and the stop signal; plus the kinematic model.
"""

from __future__ import annotations

import re
import socket
import time

import numpy as np
import pytest

from weld_core.frames import kuka_abc_to_matrix
from weld_rsi_bridge.protocol import load_rsi_config, parse_datagram
from weld_sim.rsi_robot import (CorrectionLimits, KinematicModel, RsiRobot, RsiRobotLoop,
                                forward_kinematics, inverse_kinematics)

from conftest import REPO_ROOT

START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)


def config(mode: str):
    return load_rsi_config(REPO_ROOT / 'config' / 'rsi' / 'sim' / f'RSI_EthernetConfig_{mode}.xml')


def sen(ipoc: int, x=0.0, y=0.0, z=0.0, a=0.0, b=0.0, c=0.0, stop=0, sentype='ImFree') -> bytes:
    return (f'<Sen Type="{sentype}"><RKorr X="{x:.6f}" Y="{y:.6f}" Z="{z:.6f}" A="{a:.6f}" '
            f'B="{b:.6f}" C="{c:.6f}"/><DiO>5</DiO><Stop>{stop}</Stop><IPOC>{ipoc}</IPOC></Sen>'
            ).encode()


class Pc:
    """A PC that receives <Rob> and answers by hand.

    The controller runs in fast mode with a 0.3 s reply window, so that a test
    thread on a loaded machine always answers in time (a real-time controller
    would count a reply after 4 ms late); ``fast=False`` for the real-time one.
    """

    def __init__(self, mode: str, timeout_cycles: int = 100, limits=None, fast: bool = True):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(('127.0.0.1', 0))
        self.socket.settimeout(2.0)
        self.robot = RsiRobot(config(mode), START, mode, timeout_cycles=timeout_cycles,
                              limits=limits)
        self.loop = RsiRobotLoop(self.robot, self.socket.getsockname(), fast_mode=fast,
                                 fast_reply_timeout_s=0.3, bind_address=('127.0.0.1', 0))
        self.loop.start()

    def receive(self) -> tuple[bytes, object]:
        data, address = self.socket.recvfrom(4096)
        self.address = address
        return data, parse_datagram(data, 'Rob')

    def answer(self, data: bytes) -> None:
        self.socket.sendto(data, self.address)

    def close(self) -> None:
        self.loop.stop()
        self.socket.close()


@pytest.fixture
def pc_relative():
    pc = Pc('relative')
    yield pc
    pc.close()


@pytest.fixture
def pc_realtime():
    pc = Pc('relative', fast=False)
    yield pc
    pc.close()


def frame(datagram) -> np.ndarray:
    return np.array(datagram.numbers('RIst', ('X', 'Y', 'Z', 'A', 'B', 'C')))


def test_exact_rob_xml(pc_relative):
    data, datagram = pc_relative.receive()
    text = data.decode()
    assert re.fullmatch(
        r'<Rob Type="KUKA"><RIst X="350\.000000" Y="200\.000000" Z="150\.000000" A="-?0\.000000" '
        r'B="90\.000000" C="0\.000000"/><RSol X="350\.000000" Y="200\.000000" Z="150\.000000" '
        r'A="-?0\.000000" B="90\.000000" C="0\.000000"/><AIPos( A\d="-?\d+\.\d{6}"){6}/>'
        r'<ASPos( A\d="-?\d+\.\d{6}"){6}/><Delay D="\d+"/><Digout o1="0" o2="0" o3="0"/>'
        r'<Digin i1="0" i2="0" i3="0"/>'
        r'<IPOC>\d+</IPOC></Rob>', text), text
    assert '" />' not in text


def test_ipoc_advances_by_the_cycle_and_sends_unanswered(pc_realtime):
    ipocs = [pc_realtime.receive()[1].ipoc for _ in range(5)]      # never answered
    assert np.all(np.diff(ipocs) == 4)
    delays = [int(pc_realtime.receive()[1].values['Delay.D']) for _ in range(3)]
    assert delays[0] >= 5 and np.all(np.diff(delays) == 1)


def test_relative_corrections_integrate_and_delay_counts_late(pc_relative):
    pc = pc_relative
    _, d = pc.receive()
    delay0 = int(d.values['Delay.D'])
    for _ in range(10):
        pc.answer(sen(d.ipoc, x=0.1, z=-0.05, a=0.01))
        _, d = pc.receive()
    assert np.allclose(frame(d)[:3], [351.0, 200.0, 149.5], atol=1e-6)
    rotation = kuka_abc_to_matrix(*frame(d)[3:])
    assert np.allclose(rotation, kuka_abc_to_matrix(0.1, 0, 0) @ kuka_abc_to_matrix(*START[3:]),
                       atol=1e-6)
    assert int(d.values['Delay.D']) == delay0
    assert d.values['Digout.o1'] == 1.0 and d.values['Digout.o3'] == 1.0   # DiO 5 echoed
    # A wrong IPOC is late: no motion (HOLDON=0 on RKorr in relative mode), Delay + 1.
    pc.answer(sen(d.ipoc + 1, x=0.1))
    _, d2 = pc.receive()
    assert np.allclose(frame(d2), frame(d), atol=1e-9)
    assert int(d2.values['Delay.D']) == delay0 + 1
    # A reply with a foreign SENTYPE or garbage is invalid, also late.
    pc.answer(sen(d2.ipoc, x=0.1, sentype='Other'))
    _, d3 = pc.receive()
    assert np.allclose(frame(d3), frame(d2), atol=1e-9)
    assert int(d3.values['Delay.D']) == delay0 + 2


def test_absolute_corrections_are_offsets_from_the_start_with_holdon():
    pc = Pc('absolute')
    try:
        _, d = pc.receive()
        for _ in range(5):
            pc.answer(sen(d.ipoc, x=0.5, y=-0.25))
            _, d = pc.receive()
        assert np.allclose(frame(d)[:3], [350.5, 199.75, 150.0], atol=1e-6)   # not 5 x 0.5
        rsol = np.array(d.numbers('RSol', ('X', 'Y', 'Z', 'A', 'B', 'C')))
        assert np.allclose(rsol[:3], START[:3])
        # Late cycles with HOLDON=1: the last offset holds (no jump back to the start).
        for _ in range(3):
            _, d = pc.receive()
        assert np.allclose(frame(d)[:3], [350.5, 199.75, 150.0], atol=1e-6)
    finally:
        pc.close()


def test_stops_after_timeout_late_cycles_in_a_row():
    pc = Pc('relative', timeout_cycles=10)
    try:
        _, d = pc.receive()
        pc.answer(sen(d.ipoc))
        later_ipocs = set()
        pc.socket.settimeout(1.0)
        with pytest.raises(TimeoutError):
            while True:
                later_ipocs.add(pc.receive()[1].ipoc)
        assert not pc.robot.active
        assert pc.robot.stop_reason.startswith('KSS29002')
        assert pc.robot.late_in_row == 10 and pc.robot.delay == 10
        # Exactly Timeout unanswered cycles after the answered first one, then silence
        # (a first answer that came late on a loaded machine is taken on a resend)
        later_ipocs.discard(d.ipoc)
        assert len(later_ipocs) == 10 and pc.loop.replies == 1
        pc.loop.restart()
        pc.socket.settimeout(2.0)
        _, d = pc.receive()
        assert int(d.values['Delay.D']) == 0 and pc.robot.active
    finally:
        pc.close()


def test_fast_mode_waits_for_the_first_reply_before_counting_late():
    # the bridge of a loaded machine may come up seconds after the robot: in fast
    # mode no cycle runs (no Delay, no stop) until the PC side first answers
    pc = Pc('relative', timeout_cycles=3)
    try:
        _, first = pc.receive()
        time.sleep(1.5)                     # 5 reply windows of 0.3 s unanswered
        assert pc.robot.active and pc.robot.delay == 0
        pc.answer(sen(first.ipoc, x=0.1))
        _, d = pc.receive()
        while d.ipoc == first.ipoc:         # the first datagram, resent until answered
            _, d = pc.receive()
        assert d.ipoc == first.ipoc + 4 and int(d.values['Delay.D']) == 0
        assert np.allclose(frame(d)[:3], [350.1, 200.0, 150.0], atol=1e-6)
    finally:
        pc.close()


def test_fast_mode_holds_sim_time_for_a_slow_pc_instead_of_counting_late():
    # a PC that misses the reply window (a loaded machine) gets the same datagram again:
    # no late cycle, no Delay, the correction applied once, sim time held meanwhile
    pc = Pc('relative')
    try:
        _, d = pc.receive()
        pc.answer(sen(d.ipoc))
        _, d = pc.receive()
        while d.ipoc == pc.robot.ipoc - 4:      # resends of the first, answered cycle
            _, d = pc.receive()
        slow = d.ipoc
        sim_before = pc.robot.sim_time_s
        _, again = pc.receive()                 # not answered within 0.3 s: resent
        assert again.ipoc == slow and pc.robot.sim_time_s == sim_before
        pc.answer(sen(slow, x=0.1))
        _, d = pc.receive()
        while d.ipoc == slow:
            _, d = pc.receive()
        assert d.ipoc == slow + 4 and int(d.values['Delay.D']) == 0
        assert pc.loop.late_cycles == 0 and pc.robot.delay == 0
        assert np.allclose(frame(d)[:3], [350.1, 200.0, 150.0], atol=1e-6)
    finally:
        pc.close()


def test_correction_limits_stop_rsi_without_motion():
    pc = Pc('relative', limits=CorrectionLimits(max_offset_mm=1.0, max_step_mm=0.5))
    try:
        _, d = pc.receive()
        pc.answer(sen(d.ipoc, x=0.6))                       # above the per-cycle limit
        pc.socket.settimeout(1.0)
        with pytest.raises(TimeoutError):
            while True:
                pc.receive()
        assert not pc.robot.active and 'correction limit' in pc.robot.stop_reason
        assert np.allclose(pc.robot.position_mm, START[:3])
    finally:
        pc.close()


def test_stop_signal_ends_rsi(pc_relative):
    pc = pc_relative
    _, d = pc.receive()
    pc.answer(sen(d.ipoc, stop=1))
    pc.socket.settimeout(1.0)
    with pytest.raises(TimeoutError):
        while True:
            pc.receive()
    assert not pc.robot.active and 'stop signal' in pc.robot.stop_reason


@pytest.mark.parametrize('target', [START, (300.0, -150.0, 250.0, 30.0, 60.0, -20.0),
                                    (420.0, 50.0, 100.0, -45.0, 85.0, 10.0)])
def test_kinematic_model_round_trip(target):
    model = KinematicModel()
    rotation = kuka_abc_to_matrix(*target[3:])
    joints = inverse_kinematics(model, rotation, np.array(target[:3]))
    assert joints is not None
    r, p = forward_kinematics(model, joints)
    assert np.allclose(p, target[:3], atol=1e-6) and np.allclose(r, rotation, atol=1e-9)
    assert inverse_kinematics(model, rotation, np.array([2000.0, 0.0, 0.0])) is None


def test_sim_time_is_the_cycle_count_not_a_running_sum():
    # a running sum of 4 ms steps drifts from the count (by ~1e-11 s after 160 s):
    # the cycle's sim time is the same whatever came before it
    config = load_rsi_config(REPO_ROOT / 'config' / 'rsi' / 'sim' /
                             'RSI_EthernetConfig_relative.xml')
    robot = RsiRobot(config, (350.0, 200.0, 150.0, 0.0, 90.0, 0.0), start_time_s=1.0)
    assert robot.sim_time_s == 1.0
    for _ in range(40025):
        robot.end_cycle()
    assert robot.sim_time_s == 1.0 + 40025 * 0.004
