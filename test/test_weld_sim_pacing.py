"""The fast-mode lockstep: PaceGate, AnsweredStream, and the controller loop waiting on it.

sim_cell holds sim time for its samples' consumers: the profiles' (within a lead of the
oldest profile not answered) and the camera's rendering; the gate takes any number of them.
"""
import socket
import threading
import time

import pytest

from weld_rsi_bridge.protocol import parse_datagram
from weld_sim.pacing import AnsweredStream, PaceGate
from weld_sim.rsi_robot import RsiRobot, RsiRobotLoop

from test_weld_sim_robot_udp import START, config, sen


def test_a_cycle_runs_only_within_every_horizon():
    gate = PaceGate(timeout_s=5.0)
    assert gate.allows(100.0, wall_s=0.0)            # nobody paces: free running
    gate.update('profile consumer', 10.0, wall_s=0.0)
    gate.update('another consumer', 12.0, wall_s=0.0)
    assert gate.sources == ('another consumer', 'profile consumer')
    assert gate.allows(10.0, wall_s=1.0)
    assert not gate.allows(10.004, wall_s=1.0)       # the profile consumer is behind
    gate.update('profile consumer', 20.0, wall_s=1.0)
    assert gate.allows(11.0, wall_s=1.0)
    assert not gate.allows(12.5, wall_s=1.0)         # now the other one is
    gate.update('another consumer', 0.0, wall_s=1.0)   # its transfer stopped: released
    assert gate.sources == ('profile consumer',)
    assert gate.allows(19.9, wall_s=1.0)
    assert gate.dropped == []


def test_a_silent_source_is_dropped_after_the_timeout():
    gate = PaceGate(timeout_s=2.0)
    gate.update('profile consumer', 10.0, wall_s=0.0)
    assert not gate.allows(11.0, wall_s=1.9)
    assert gate.allows(11.0, wall_s=2.1)             # it crashed: the sim goes on
    assert gate.dropped == ['profile consumer'] and gate.sources == ()
    gate.update('profile consumer', 12.0, wall_s=3.0)    # and it joins again
    assert not gate.allows(12.5, wall_s=3.0)


def test_the_timeout_must_be_positive():
    with pytest.raises(ValueError, match='timeout'):
        PaceGate(timeout_s=0.0)


def paced_loop(robot: RsiRobot, gate: PaceGate):
    """A started fast-mode controller loop on the gate, and the PC's socket it sends to."""
    pc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pc.bind(('127.0.0.1', 0))
    pc.settimeout(0.5)
    loop = RsiRobotLoop(robot, pc.getsockname(), fast_mode=True, fast_reply_timeout_s=0.3,
                        bind_address=('127.0.0.1', 0), pace=gate)
    loop.start()
    return loop, pc


def test_the_fast_mode_controller_waits_at_the_horizon():
    gate = PaceGate(timeout_s=60.0)
    robot = RsiRobot(config('relative'), START, 'relative')
    start_s = robot.sim_time_s
    gate.update('sensor', start_s + 0.021, wall_s=time.monotonic())   # five cycles of 4 ms on
    loop, pc = paced_loop(robot, gate)
    answered = []
    try:
        for _ in range(20):
            try:
                data, address = pc.recvfrom(4096)
            except TimeoutError:
                break                      # the controller waits: no datagram comes
            ipoc = parse_datagram(data, 'Rob').ipoc
            answered.append(ipoc)
            pc.sendto(sen(ipoc), address)
        assert len(answered) == 6          # cycles at sim times start .. start + 20 ms
        assert robot.sim_time_s == pytest.approx(start_s + 0.024)
        gate.update('sensor', start_s + 1.0, wall_s=time.monotonic())
        data, _ = pc.recvfrom(4096)        # released: it cycles again
        assert parse_datagram(data, 'Rob').ipoc == answered[-1] + 4
    finally:
        loop.stop()
        pc.close()


def test_a_waiting_controller_wakes_at_the_update():
    gate = PaceGate(timeout_s=60.0)
    gate.update('sensor', 1.0, wall_s=time.monotonic())
    assert gate.wait(0.5, timeout_s=0.0)                # within the horizon: at once
    assert not gate.wait(2.0, timeout_s=0.05)           # behind: the wait times out
    released = threading.Timer(0.05, gate.update, ('sensor', 3.0, time.monotonic()))
    released.start()
    try:
        assert gate.wait(2.0, timeout_s=30.0)           # woken by the new horizon
    finally:
        released.join()


def test_a_waiting_controller_wakes_when_the_silent_source_is_dropped():
    gate = PaceGate(timeout_s=0.1)
    gate.update('sensor', 1.0, wall_s=time.monotonic())
    assert gate.wait(2.0, timeout_s=30.0)               # no update: dropped after 0.1 s
    assert gate.dropped == ['sensor']


def test_the_sources_behind_a_cycle_are_named():
    gate = PaceGate(timeout_s=60.0)
    gate.update('profile consumer', 10.0, wall_s=time.monotonic())
    gate.update('second consumer', 12.0, wall_s=time.monotonic())
    assert gate.behind(9.0) == ()
    assert gate.behind(11.0) == ('profile consumer',)
    assert gate.behind(13.0) == ('profile consumer', 'second consumer')


def test_a_long_hold_is_reported_with_the_source_that_held_it():
    gate = PaceGate(timeout_s=60.0)
    robot = RsiRobot(config('relative'), START, 'relative')
    gate.update('sensor', robot.sim_time_s + 0.009, wall_s=time.monotonic())   # two cycles on
    loop, pc = paced_loop(robot, gate)
    try:
        for _ in range(3):
            data, address = pc.recvfrom(4096)
            pc.sendto(sen(parse_datagram(data, 'Rob').ipoc), address)
        time.sleep(1.5)                    # held at the horizon for longer than 1 s
        assert not any('held' in e for e in loop.events)
        gate.update('sensor', robot.sim_time_s + 1.0, wall_s=time.monotonic())
        data, _ = pc.recvfrom(4096)        # released
        held = [e for e in loop.events if 'held' in e]
        assert len(held) == 1 and held[0].startswith('sim time held ') \
            and held[0].endswith('by sensor'), loop.events
    finally:
        loop.stop()
        pc.close()


def test_an_answered_stream_holds_sim_time_within_its_lead_of_the_oldest_open_sample():
    gate = PaceGate(timeout_s=100.0)
    stream = AnsweredStream(gate, 'profile consumer', lead_s=1.0, max_open=50)
    period = 0.04
    stream.published(10.0, period)
    assert gate.allows(11.0, wall_s=time.monotonic())
    assert not gate.allows(11.01, wall_s=time.monotonic())
    stream.published(10.04, period)              # the oldest open sample still holds it
    assert not gate.allows(11.01, wall_s=time.monotonic())
    stream.answered(10.0, period)                # the next one is the oldest open now
    assert gate.allows(11.04, wall_s=time.monotonic())
    assert not gate.allows(11.05, wall_s=time.monotonic())
    stream.answered(10.04, period)               # everything answered: nothing holds it
    assert gate.sources == () and gate.allows(1e6, wall_s=time.monotonic())
    stream.answered(10.08, period)               # an answer for nothing open changes nothing
    assert gate.sources == ()


def test_an_answered_stream_keeps_at_most_max_open_samples_in_flight():
    # 100 Hz profiles into a queue of 100: a 1 s lead would fill it; 50 periods bound it
    gate = PaceGate(timeout_s=100.0)
    stream = AnsweredStream(gate, 'profile consumer', lead_s=1.0, max_open=50)
    stream.published(10.0, 0.01)
    assert gate.allows(10.5, wall_s=time.monotonic())
    assert not gate.allows(10.51, wall_s=time.monotonic())
    stream.release()
    assert gate.sources == ()
    with pytest.raises(ValueError, match='lead_s'):
        AnsweredStream(gate, 'x', lead_s=0.0)
