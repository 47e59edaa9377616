"""The prepared-ahead reply and the RSI loop in its own process.

* A reply prepared ahead and spliced with the IPOC is byte for byte the reply
  the general path computes from the parsed datagram (a move with weave and
  sensor corrections, relative and absolute mode).
* The loop process answers while its parent (the ROS node's process) is
  stopped for 1 s: hold replies, no RSI timeout.
* When its parent dies (SIGKILL), the loop process answers with the RSI stop
  signal and exits: the robot is never left moving.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from weld_core.frames import kuka_abc_to_matrix
from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.protocol import (apply_correction, frame_to_rp, load_rsi_config,
                                      parse_datagram, rob_format, rp_to_frame)
from weld_rsi_bridge.trajectory import WeaveSpec

from conftest import REPO_ROOT, child_env

START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)


def config(mode: str):
    return load_rsi_config(REPO_ROOT / 'config' / 'rsi' / 'sim' / f'RSI_EthernetConfig_{mode}.xml')


def rob_bytes(fmt, ipoc: int, frame, start=START, delay: int = 0) -> bytes:
    values = []
    for key in fmt.keys:
        element, _, axis = key.partition('.')
        if element == 'RIst':
            values.append(frame['XYZABC'.index(axis)])
        elif element == 'RSol':
            values.append(start['XYZABC'.index(axis)])
        elif element == 'Delay':
            values.append(delay)
        else:
            values.append(0)
    return fmt.format(tuple(values), ipoc)


@pytest.mark.parametrize('mode', ['relative', 'absolute'])
def test_prepared_reply_equals_the_general_path(mode):
    cfg = config(mode)
    fmt = rob_format(cfg)
    general = RsiController(cfg, mode, 0.004)
    fast = RsiController(cfg, mode, 0.004)
    rotation, position = frame_to_rp(START)
    commands = {3: 'move', 40: 'correct', 90: 'correct2'}
    ipoc = 1000
    fast_count = 0
    for cycle in range(300):
        data = rob_bytes(fmt, ipoc, rp_to_frame(rotation, position))
        datagram = parse_datagram(data, 'Rob', ('RIst', 'RSol', 'Delay'))
        what = commands.get(cycle)
        if what == 'move':
            for c in (general, fast):
                handle = c.plan_move(kuka_abc_to_matrix(2.0, 88.0, 1.0),
                                     np.array([350.0, 215.0, 148.0]), 20.0, 400.0,
                                     WeaveSpec(2.0, 3.0, 'triangle'))
                c.submit(('move', handle))
        elif what is not None:
            for c in (general, fast):
                c.submit(('correct', np.array([0.2, -0.1, 0.05]), np.array([0.0, 0.1, 0.0])))
        expected = general.step(datagram)
        if fast.prepared_head is not None:
            fast.prepare()               # commands queued since: as the loop re-plans them
            reply = fast.prepared_head + str(ipoc).encode() + fast.format.tail
            fast.commit(ipoc, datagram.numbers('RIst', ('X', 'Y', 'Z', 'A', 'B', 'C')), 0.0)
            fast_count += 1
        else:
            reply = fast.step(datagram)
        assert reply == expected, f'cycle {cycle}'
        fast.prepare()
        # The robot applies the reply (an ideal servo), as the simulated controller does.
        korr = parse_datagram(expected, 'Sen').values
        correction = tuple(korr[f'RKorr.{a}'] for a in 'XYZABC')
        if mode == 'relative':
            rotation, position = apply_correction(rotation, position, correction)
        else:
            rotation, position = apply_correction(*frame_to_rp(START), correction)
        ipoc += 4
    assert fast_count == 299
    assert general.snapshot.cycles == fast.snapshot.cycles == 300
    assert np.allclose(general.snapshot.correction_mm, fast.snapshot.correction_mm)


PARENT = '''
import sys, time
sys.path.insert(0, {repo!r})
from weld_rsi_bridge.loop_process import RsiLoopProcess
from weld_rsi_bridge.protocol import load_rsi_config
from weld_rsi_bridge.safety import SafetyLimits
loop = RsiLoopProcess(load_rsi_config({config!r}), 'relative', 0.004, SafetyLimits(),
                      bind_ip='127.0.0.1', port=0, robot_ip='127.0.0.1', ros_timeout_s=30.0)
print(loop.port, loop.pid, flush=True)
while True:
    loop.heartbeat()
    time.sleep(0.1)
'''


class Robot:
    """A hand-written controller: a datagram every 4 ms, replies recorded."""

    def __init__(self, port: int):
        self.fmt = rob_format(config('relative'))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(0.004)
        self.port = port
        self.sent = 0
        self.replies: list[tuple[float, object]] = []
        self.late_in_row = self.max_late_in_row = 0
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        ipoc = 5000
        while not self._stop:
            ipoc += 4
            self.sock.sendto(rob_bytes(self.fmt, ipoc, START), ('127.0.0.1', self.port))
            self.sent += 1
            answered = False
            deadline = time.monotonic() + 0.004
            while time.monotonic() < deadline:
                try:
                    data, _ = self.sock.recvfrom(4096)
                except (TimeoutError, OSError):
                    break
                reply = parse_datagram(data, 'Sen')
                if reply.ipoc == ipoc:
                    answered = True
                    self.replies.append((time.monotonic(), reply))
            self.late_in_row = 0 if answered else self.late_in_row + 1
            self.max_late_in_row = max(self.max_late_in_row, self.late_in_row)
            remaining = deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)

    def wait_for_replies(self, count: int, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while len(self.replies) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(self.replies) >= count, 'the loop process never answered'

    def close(self):
        self._stop = True
        self.thread.join(timeout=2.0)
        self.sock.close()


@pytest.fixture
def parent():
    process = subprocess.Popen(
        [sys.executable, '-c', PARENT.format(repo=str(REPO_ROOT),
                                             config=str(REPO_ROOT / 'config' / 'rsi' / 'sim' /
                                                        'RSI_EthernetConfig_relative.xml'))],
        env=child_env(), stdout=subprocess.PIPE, text=True)
    port, child_pid = (int(v) for v in process.stdout.readline().split())
    yield process, port, child_pid
    for pid in (process.pid, child_pid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    process.wait(timeout=10)


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split()[2] != 'Z'
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_loop_process_answers_while_its_parent_is_stopped(parent):
    process, port, child_pid = parent
    robot = Robot(port)
    try:
        robot.wait_for_replies(50)
        before = len(robot.replies)
        os.kill(process.pid, signal.SIGSTOP)          # the ROS side frozen (GIL and all) for 1 s
        time.sleep(1.0)
        during = len(robot.replies) - before
        os.kill(process.pid, signal.SIGCONT)
        time.sleep(0.2)
        assert during > 100                           # it kept answering ...
        assert robot.max_late_in_row < 100            # ... and the robot never timed out
        assert all(r.values['Stop'] == 0.0 and r.values['RKorr.X'] == 0.0
                   for _, r in robot.replies[before:])   # hold replies, no stop
    finally:
        robot.close()


@pytest.mark.slow
def test_loop_process_sends_stop_and_exits_when_its_parent_dies(parent):
    process, port, child_pid = parent
    robot = Robot(port)
    try:
        robot.wait_for_replies(50)
        assert robot.replies[-1][1].values['Stop'] == 0.0
        killed_at = time.monotonic()
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
        deadline = time.monotonic() + 10
        while _alive(child_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child_pid), 'the loop process outlived its parent'
        after = [r for t, r in robot.replies if t > killed_at]
        assert after and after[-1].values['Stop'] == 1.0      # its last words: stop
        count = len(robot.replies)
        time.sleep(0.2)
        assert len(robot.replies) == count                     # and then silence
    finally:
        robot.close()


def test_every_state_reaches_a_node_that_stalls_in_order():
    # a node busy for 1.5 s (its link's reader stalled; the socket holds less than a
    # second of states): the states of every window since are delivered late and in
    # order, none left out (a pose left out would change what a scan interpolates)
    from weld_rsi_bridge.loop_process import RsiLoopProcess
    from weld_rsi_bridge.safety import SafetyLimits

    seen: list[int] = []
    stall = threading.Event()

    def on_state(link):
        if link.windowed:
            seen.append(link.snapshot.ipoc)
        if stall.is_set():
            stall.clear()
            time.sleep(1.5)

    loop = RsiLoopProcess(config('relative'), 'relative', 0.004, SafetyLimits(),
                          bind_ip='127.0.0.1', port=0, robot_ip='127.0.0.1', ros_timeout_s=0.0,
                          state_every=1, on_state=on_state)
    robot = Robot(loop.port)
    try:
        robot.wait_for_replies(50)
        stall.set()
        robot.wait_for_replies(len(robot.replies) + 600)     # 2.4 s more of cycles
        time.sleep(0.2)
        answered = [reply.ipoc for _, reply in robot.replies]
        window = [ipoc for ipoc in seen if answered[10] <= ipoc <= answered[-20]]
        # one state per answered cycle (state_every 1), in order, none dropped
        assert window == [ipoc for ipoc in answered if answered[10] <= ipoc <= answered[-20]]
        assert loop.dropped_states == 0
    finally:
        robot.close()
        loop.shutdown(send_stop=False)
