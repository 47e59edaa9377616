"""Fault tests of the bridge's UDP loop with a hand-written robot client.

Malformed XML, truncated datagrams, a foreign source address, a burst of
duplicate IPOCs, and the stop signal on shutdown: counted, never crashing the
loop, and the real robot's next datagram is still answered correctly.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from weld_core.frames import kuka_abc_to_matrix
from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.protocol import load_rsi_config, parse_datagram, rob_format
from weld_rsi_bridge.udp_server import RsiServer

from conftest import REPO_ROOT, wait_for

CONFIG = load_rsi_config(REPO_ROOT / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml')
FORMAT = rob_format(CONFIG)
START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)


def rob(ipoc: int, frame=START, delay: int = 0) -> bytes:
    values = []
    for key in FORMAT.keys:
        element, _, axis = key.partition('.')
        if element in ('RIst', 'RSol'):
            values.append(frame['XYZABC'.index(axis)])
        elif element == 'Delay':
            values.append(delay)
        else:
            values.append(0)
    return FORMAT.format(tuple(values), ipoc)


@pytest.fixture
def bridge():
    controller = RsiController(CONFIG, 'relative', 0.004)
    server = RsiServer(CONFIG, controller, bind_ip='127.0.0.1', port=0, robot_ip='127.0.0.1',
                       ros_timeout_s=0.0)
    server.start()
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(('127.0.0.1', 0))
    robot.settimeout(1.0)
    yield server, robot
    robot.close()
    server.shutdown(send_stop=False)


def exchange(robot: socket.socket, server: RsiServer, data: bytes):
    robot.sendto(data, ('127.0.0.1', server.port))
    return parse_datagram(robot.recvfrom(4096)[0], 'Sen')


def settled_snapshot(server: RsiServer, ipoc: int):
    """The controller's snapshot once the cycle ``ipoc`` is committed.

    A reply from the prepared-ahead path goes out before the loop commits its
    cycle, so a snapshot read right after the reply may still be the last one's.
    """
    assert wait_for(lambda: server.controller.snapshot.ipoc == ipoc, 5.0), f'cycle {ipoc} not committed'
    return server.controller.snapshot


def expect_silence(robot: socket.socket, seconds: float = 0.1) -> None:
    robot.settimeout(seconds)
    with pytest.raises(TimeoutError):
        robot.recvfrom(4096)
    robot.settimeout(1.0)


def test_answers_with_echoed_ipoc_and_hold(bridge):
    server, robot = bridge
    reply = exchange(robot, server, rob(1000))
    assert reply.ipoc == 1000 and reply.type == 'ImFree'
    assert all(reply.values[f'RKorr.{a}'] == 0.0 for a in 'XYZABC')
    assert reply.values['Stop'] == 0.0
    assert server.robot_address == robot.getsockname()


@pytest.mark.parametrize('garbage', [
    b'<Rob Type="KUKA"><RIst X="350.0" Y="2',                  # truncated
    b'<Rob Type="KUKA"><RIst X="1" Y="2" Z="3" A="0" B="0" C="0"/><IPOC>5</IPOC>',   # no </Rob>
    b'<Rob Type="KUKA"><RIst X="abc" Y="2" Z="3" A="0" B="0" C="0"/><IPOC>5</IPOC></Rob>',
    b'<Rob Type="KUKA"><Delay D="0"/><IPOC>5</IPOC></Rob>',   # no RIst
    b'\x00\x01\x02 binary',
    b'<Sen Type="ImFree"><IPOC>5</IPOC></Sen>',               # wrong root
    b'',
])
def test_malformed_and_truncated_are_counted_not_answered(bridge, garbage):
    server, robot = bridge
    exchange(robot, server, rob(1000))
    robot.sendto(garbage, ('127.0.0.1', server.port))
    expect_silence(robot)
    assert server.malformed == 1
    reply = exchange(robot, server, rob(1004))              # the loop is alive and in step
    assert reply.ipoc == 1004
    assert settled_snapshot(server, 1004).cycles == 2


def test_foreign_source_address_ignored_and_counted(bridge):
    server, robot = bridge
    exchange(robot, server, rob(1000))
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(('127.0.0.2', 0))                           # another host on the loopback net
    intruder.settimeout(0.1)
    try:
        for ipoc in range(2000, 2040, 4):
            intruder.sendto(rob(ipoc, frame=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                            ('127.0.0.1', server.port))
        with pytest.raises(TimeoutError):
            intruder.recvfrom(4096)
    finally:
        intruder.close()
    assert server.foreign == 10
    reply = exchange(robot, server, rob(1004))
    assert reply.ipoc == 1004
    assert server.controller.snapshot.measured_frame == START


def test_burst_of_duplicate_ipocs_does_not_advance_the_path(bridge):
    server, robot = bridge
    controller = server.controller
    exchange(robot, server, rob(1000))
    time.sleep(0.05)
    handle = controller.plan_move(kuka_abc_to_matrix(0, 90, 0), np.array([360.0, 200.0, 150.0]),
                                  10.0, 100.0)
    controller.submit(('move', handle))
    first = exchange(robot, server, rob(1004))
    assert first.values['RKorr.X'] > 0.0
    cycles = settled_snapshot(server, 1004).cycles
    for _ in range(20):                                       # the same IPOC again and again
        duplicate = exchange(robot, server, rob(1004))
        assert duplicate.ipoc == 1004
        assert duplicate.values['RKorr.X'] == 0.0               # relative: a hold, not a second step
    assert controller.snapshot.duplicates == 20
    assert controller.snapshot.cycles == cycles
    following = exchange(robot, server, rob(1008, frame=(350.0 + first.values['RKorr.X'],) + START[1:]))
    assert following.values['RKorr.X'] > 0.0                # the move goes on from where it was


def test_shutdown_sends_the_stop_signal(bridge):
    server, robot = bridge
    exchange(robot, server, rob(1000))
    server.controller.submit(('stop', 'test'))
    # the loop answers from a reply prepared after the last cycle: a command submitted
    # after that preparation shows in the reply one cycle later (seen under load)
    for ipoc in (1004, 1008):
        reply = exchange(robot, server, rob(ipoc))
        if reply.values['Stop'] == 1.0:
            break
    assert reply.values['Stop'] == 1.0
    assert settled_snapshot(server, ipoc).stopped


def _robot_thread(robot: socket.socket, server: RsiServer, replies: list, stop: list) -> None:
    ipoc = 2000
    while not stop:
        ipoc += 4
        try:
            robot.sendto(rob(ipoc), ('127.0.0.1', server.port))
            replies.append(parse_datagram(robot.recvfrom(4096)[0], 'Sen'))
        except (TimeoutError, OSError):
            pass
        time.sleep(0.004)


def test_dying_ros_side_sends_the_stop_signal():
    """No heartbeat for ros_timeout_s (a hung or dead executor): the loop sends Stop."""
    controller = RsiController(CONFIG, 'relative', 0.004)
    server = RsiServer(CONFIG, controller, bind_ip='127.0.0.1', port=0, ros_timeout_s=0.3)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(('127.0.0.1', 0))
    robot.settimeout(0.5)
    server.start()
    replies, stop = [], []
    import threading
    thread = threading.Thread(target=_robot_thread, args=(robot, server, replies, stop))
    thread.start()
    try:
        time.sleep(0.1)
        server.heartbeat()
        time.sleep(0.1)
        assert replies and replies[-1].values['Stop'] == 0.0      # alive: no stop
        time.sleep(0.6)                                          # heartbeat silent > 0.3 s
        assert replies[-1].values['Stop'] == 1.0
        assert any('unresponsive' in e for e in server.events)
    finally:
        stop.append(True)
        thread.join()
        robot.close()
        server.shutdown(send_stop=False)


def test_shutdown_answers_with_stop_before_closing():
    controller = RsiController(CONFIG, 'relative', 0.004)
    server = RsiServer(CONFIG, controller, bind_ip='127.0.0.1', port=0, ros_timeout_s=0.0)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(('127.0.0.1', 0))
    robot.settimeout(0.5)
    server.start()
    replies, stop = [], []
    import threading
    thread = threading.Thread(target=_robot_thread, args=(robot, server, replies, stop))
    thread.start()
    try:
        time.sleep(0.1)
        server.shutdown(send_stop=True, linger_s=0.1)
        assert replies[-1].values['Stop'] == 1.0
    finally:
        stop.append(True)
        thread.join()
        robot.close()
