"""The RSI bridge against the simulated controller over real UDP (one process, no ROS).

Acceptance of issue 7 at the loop level, in fast and real-time mode and in
relative and absolute correction mode: end pose within 0.01 mm / 0.01 deg,
cruise speed within 1 %, sensor corrections applied exactly once, weave width
within 2 %; faults: a 200 ms gap, a stalled "ROS side", out-of-limit commands.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest

from weld_core.frames import Pose, kuka_abc_to_matrix, rotation_angle_deg
from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.errors import MoveRejected
from weld_rsi_bridge.protocol import load_rsi_config
from weld_rsi_bridge.safety import SafetyLimits
from weld_rsi_bridge.trajectory import WeaveSpec
from weld_rsi_bridge.udp_server import SWITCH_INTERVAL_S, RsiServer
from weld_sim.rsi_robot import RsiRobot, RsiRobotLoop

from conftest import REPO_ROOT

START = (350.0, 200.0, 150.0, 0.0, 90.0, 0.0)


class Cell:
    """Bridge server + simulated controller, recording the true pose every cycle."""

    def __init__(self, mode: str, fast: bool, limits: SafetyLimits | None = None):
        config = load_rsi_config(REPO_ROOT / 'config' / 'rsi' / 'sim' /
                                 f'RSI_EthernetConfig_{mode}.xml')
        self.controller = RsiController(config, mode, 0.004, limits)
        self.server = RsiServer(config, self.controller, bind_ip='127.0.0.1', port=0,
                                robot_ip='127.0.0.1', ros_timeout_s=0.0)
        self.robot = RsiRobot(config, START, mode)
        self.samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.loop = RsiRobotLoop(self.robot, ('127.0.0.1', self.server.port), fast_mode=fast,
                                 bind_address=('127.0.0.1', 0), on_cycle=self._record)

    def _record(self, robot: RsiRobot) -> None:
        self.samples.append((robot.sim_time_s, robot.position_mm.copy(), robot.rotation.copy()))

    def __enter__(self) -> Cell:
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)      # as the node does
        self.server.start()
        self.loop.start()
        deadline = time.monotonic() + 5.0
        while self.controller.snapshot.cycles < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert self.controller.snapshot.cycles >= 3, 'no RSI exchange started'
        return self

    def __exit__(self, *exc) -> None:
        self.loop.stop()
        self.server.shutdown(send_stop=False)
        sys.setswitchinterval(self._switch)

    def move(self, target_frame, speed_mm_s=20.0, accel_mm_s2=500.0, weave=None, timeout_s=60.0):
        rotation = kuka_abc_to_matrix(*target_frame[3:])
        handle = self.controller.plan_move(rotation, np.array(target_frame[:3]), speed_mm_s,
                                           accel_mm_s2, weave)
        self.controller.submit(('move', handle))
        assert handle.done.wait(timeout_s), 'move did not finish'
        return handle

    def true_pose(self) -> Pose:
        return Pose(self.robot.position_mm.copy(), Pose.from_matrix(
            np.block([[self.robot.rotation, np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]])
        ).quaternion_xyzw)


def _errors(cell: Cell, target_frame) -> tuple[float, float]:
    target = Pose.from_kuka(*target_frame)
    truth = cell.true_pose()
    return truth.translation_error_mm(target), truth.rotation_error_deg(target)


@pytest.mark.parametrize('mode', ['relative', 'absolute'])
@pytest.mark.parametrize('fast', [True, False], ids=['fast', 'realtime'])
def test_move_ends_on_target_at_set_speed(mode, fast):
    target = (400.0, 150.0, 140.0, 5.0, 85.0, 3.0)     # 71.4 mm and ~6 deg
    speed = 50.0
    with Cell(mode, fast) as cell:
        handle = cell.move(target, speed_mm_s=speed, accel_mm_s2=500.0)
        assert handle.success, handle.message
        steps = np.linalg.norm(np.diff([s[1] for s in cell.samples], axis=0), axis=1)
        assert steps.max() <= speed * 0.004 * 1.001      # no catch-up jumps after late cycles
        time.sleep(0.05)
        position_error, rotation_error = _errors(cell, target)
        assert position_error < 0.01
        assert rotation_error < 0.01
        assert handle.position_error_mm < 0.01
        # Cruise speed from the true path: the middle third of the move.
        times = np.array([s[0] for s in cell.samples])
        positions = np.array([s[1] for s in cell.samples])
        step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        moving = np.nonzero(step > 1e-9)[0]
        first, last = moving[0], moving[-1]
        middle = slice(first + (last - first) // 3, last - (last - first) // 3)
        cruise = step[middle] / np.diff(times)[middle]
        assert abs(np.median(cruise) / speed - 1.0) < 0.01
        assert cell.robot.active and cell.robot.stop_reason == ''


@pytest.mark.parametrize('mode', ['relative', 'absolute'])
def test_sensor_corrections_applied_exactly_once(mode):
    target = (380.0, 200.0, 150.0, 0.0, 90.0, 0.0)
    corrections = [((0.5, -0.3, 0.2), (0.0, 0.0, 0.2)), ((-0.1, 0.4, 0.0), (0.1, 0.0, 0.0)),
                   ((0.25, 0.0, -0.6), (0.0, -0.15, 0.0))]
    with Cell(mode, fast=True) as cell:
        rotation = kuka_abc_to_matrix(*target[3:])
        handle = cell.controller.plan_move(rotation, np.array(target[:3]), 10.0, 200.0)
        cell.controller.submit(('move', handle))
        for translation, rotvec in corrections:
            time.sleep(0.05)
            cell.controller.submit(('correct', np.array(translation), np.array(rotvec)))
        assert handle.done.wait(60.0) and handle.success, handle.message
        time.sleep(0.3)         # let the slewed correction finish
        total_p = np.sum([c[0] for c in corrections], axis=0)
        from scipy.spatial.transform import Rotation
        total_r = np.eye(3)
        for _, rotvec in corrections:
            total_r = Rotation.from_rotvec(np.radians(rotvec)).as_matrix() @ total_r
        expected_p = np.array(target[:3]) + total_p
        expected_r = total_r @ rotation
        assert np.linalg.norm(cell.robot.position_mm - expected_p) < 0.01
        assert rotation_angle_deg(cell.robot.rotation.T @ expected_r) < 0.01
        assert np.allclose(cell.controller.snapshot.correction_mm, total_p, atol=1e-6)


@pytest.mark.parametrize('pattern', ['sine', 'triangle', 'trapezoid'])
def test_weave_width_and_end_on_target(pattern):
    target = (350.0, 260.0, 150.0, 0.0, 90.0, 0.0)      # travel along +Y; weave along X
    width = 4.0
    with Cell('relative', fast=True) as cell:
        handle = cell.move(target, speed_mm_s=10.0, accel_mm_s2=200.0,
                           weave=WeaveSpec(width, 2.0, pattern))
        assert handle.success, handle.message
        time.sleep(0.05)
        position_error, _ = _errors(cell, target)
        assert position_error < 0.01
        positions = np.array([s[1] for s in cell.samples])
        lateral = positions[:, 0] - 350.0
        along = positions[:, 1]
        cruise = (along > 210.0) & (along < 250.0)
        measured = lateral[cruise].max() - lateral[cruise].min()
        assert abs(measured / width - 1.0) < 0.02
        assert np.all(np.abs(positions[:, 2] - 150.0) < 1e-4)   # the weave stays in the plane


def test_gap_in_robot_packets_resumes_without_jump():
    target = (350.0, 260.0, 150.0, 0.0, 90.0, 0.0)
    with Cell('relative', fast=False) as cell:
        rotation = kuka_abc_to_matrix(*target[3:])
        handle = cell.controller.plan_move(rotation, np.array(target[:3]), 20.0, 500.0)
        cell.controller.submit(('move', handle))
        time.sleep(0.6)
        cell.loop.pause(0.2)
        time.sleep(0.3)
        assert cell.server.gaps >= 1
        assert handle.done.wait(30.0) and handle.success, handle.message
        positions = np.array([s[1] for s in cell.samples])
        steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        # No jump: the path waits for cycles the robot did not apply (late replies on
        # the VM, the gap), so no step is ever larger than a cruise step.
        assert steps.max() <= 20.0 * 0.004 * 1.001
        assert cell.robot.delay >= 40                  # the controller saw the gap as late cycles
        assert cell.robot.active
        position_error, _ = _errors(cell, target)
        assert position_error < 0.01


def test_out_of_limit_commands_refused_without_motion():
    limits = SafetyLimits(max_speed_mm_s=100.0, workspace_min_mm=(0.0, 0.0, 0.0),
                          workspace_max_mm=(500.0, 500.0, 400.0))
    with Cell('relative', fast=True, limits=limits) as cell:
        before = cell.robot.position_mm.copy()
        rotation = kuka_abc_to_matrix(0.0, 90.0, 0.0)
        with pytest.raises(MoveRejected, match='workspace'):
            cell.controller.plan_move(rotation, np.array([600.0, 200.0, 150.0]), 20.0, 500.0)
        with pytest.raises(MoveRejected, match='speed'):
            cell.controller.plan_move(rotation, np.array([360.0, 200.0, 150.0]), 150.0, 500.0)
        with pytest.raises(MoveRejected, match='weave width'):
            cell.controller.plan_move(rotation, np.array([360.0, 200.0, 150.0]), 10.0, 500.0,
                                      WeaveSpec(30.0, 1.0))
        time.sleep(0.1)
        assert np.array_equal(cell.robot.position_mm, before)
        # A sensor correction beyond the cumulative limit is refused too.
        cell.controller.submit(('correct', np.array([80.0, 0.0, 0.0]), np.zeros(3)))
        time.sleep(0.1)
        assert np.array_equal(cell.robot.position_mm, before)
        assert 'refused' in cell.controller.snapshot.fault


def test_stop_signal_ends_rsi_on_the_robot():
    with Cell('relative', fast=True) as cell:
        cell.controller.submit(('stop', 'test'))
        deadline = time.monotonic() + 2.0
        while cell.robot.active and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not cell.robot.active
        assert 'stop signal' in cell.robot.stop_reason
