"""The robot side of KUKA RSI, simulated: what a KR C4 running RSI_MOVECORR does on the wire.

:class:`RsiRobot` is the controller logic (no sockets): each cycle it formats
``<Rob Type="KUKA">`` with the SEND elements of its RSI_EthernetConfig.xml
(RIst, RSol, AIPos, ASPos, Delay, Digout, the cell's inputs such as the
welder's, IPOC), takes at most one valid ``<Sen>`` reply for that cycle's
IPOC, and at the end of the cycle applies it:

* a reply that is missing, has a wrong IPOC, cannot be parsed, or comes after
  the next datagram went out is *late*: Delay D (late replies since RSI
  started) counts it and each RECEIVE field falls back to its last value when
  HOLDON=1, to 0 otherwise;
* ``Timeout`` late cycles in a row stop RSI (KSS29002, as the controller does);
* RKorr is applied with :func:`weld_rsi_bridge.protocol.apply_correction`:
  ``#RELATIVE`` as an increment to the current pose, ``#ABSOLUTE`` as the
  offset from the pose where RSI started (RSol);
* correction limits, as a POSCORR object enforces them: the total offset from
  the start (per axis, mm; rotation angle, deg) and the step in one cycle; a
  correction beyond them stops RSI (no motion);
* a non-zero ``Stop`` field ends RSI (an RSI STOP object).

RIst is the integrated truth (ideal servo: the corrected pose is reached in
the cycle it is commanded). RSol is the setpoint of the KRL interpolator,
which under RSI_MOVECORR stays at the start pose. AIPos/ASPos come from
:func:`inverse_kinematics` of a simple model of a KR3 R540.

:class:`RsiRobotLoop` runs it over UDP on its own thread: real time (a datagram
every cycle of wall clock, answered or not) or fast mode (the next datagram as
soon as the reply is in; a reply slower than the resend timeout has the same
datagram sent again, so sim time waits for a slow PC, and only a PC silent for
the link timeout costs late cycles).

Units: mm, deg, s; base frame.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import rotation_angle_deg, rotation_x, rotation_y, rotation_z
from weld_rsi_bridge.errors import MalformedDatagram
from weld_rsi_bridge.protocol import (CARTESIAN_AXES, JOINT_AXES, RsiConfig, apply_correction,
                                      frame_to_rp, parse_datagram, rob_format, rp_to_frame,
                                      sen_format)
from weld_rsi_bridge.udp_server import set_receive_timeout
from weld_sim.pacing import PaceGate

KSS29002 = 'KSS29002'
_PACE_WAIT_S = 0.05     # a waiting loop looks at its stop flag this often, s
_LONG_HOLD_S = 1.0      # a hold of sim time this long (wall s) is reported
_MAX_CREDIT_S = 0.05    # fast mode: wall time behind the cap that later cycles may make up, s


class SimRobotError(WeldError):
    """A configuration of the simulated controller is invalid."""


# --- kinematic model -------------------------------------------------------------


@dataclass(frozen=True)
class KinematicModel:
    """A simple model of a KUKA KR3 R540 (mm), for AIPos/ASPos only.

    The chain (KUKA joint signs: A1 about -Z, A2 and A3 about +Y, A4 about -X,
    A5 about +Y, A6 about -X; all zero = arm stretched forward along base X):
    ``Rz(-A1) T(a1, 0, d1) Ry(A2) T(a2, 0, 0) Ry(A3) T(d4, 0, a3) Rx(-A4) Ry(A5)
    Rx(-A6) T(d6, 0, 0)`` gives the flange; the TCP is ``tool_x_mm`` along the
    flange X axis (the torch and wire along flange X). Lengths are the
    datasheet's rounded values; cartesian motion never depends on them.

    Attributes:
        d1: A2 height above the base, mm.
        a1: A2 offset from A1, mm.
        a2: Upper arm, A2 to A3, mm.
        a3: A4 axis offset above A3, mm.
        d4: Forearm, A3 to the wrist centre, mm.
        d6: Wrist centre to flange, mm.
        tool_x_mm: Flange to TCP along flange X, mm.
    """

    d1: float = 345.0
    a1: float = 20.0
    a2: float = 260.0
    a3: float = 20.0
    d4: float = 260.0
    d6: float = 75.0
    tool_x_mm: float = 150.0


def forward_kinematics(model: KinematicModel, joints_deg: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """TCP (rotation, position mm) in base of joint angles A1..A6 (deg)."""
    a1, a2, a3, a4, a5, a6 = joints_deg
    r03 = rotation_z(-a1) @ rotation_y(a2 + a3)
    shoulder = rotation_z(-a1) @ np.array([model.a1, 0.0, model.d1])
    elbow = shoulder + rotation_z(-a1) @ rotation_y(a2) @ np.array([model.a2, 0.0, 0.0])
    wrist = elbow + r03 @ np.array([model.d4, 0.0, model.a3])
    r06 = r03 @ rotation_x(-a4) @ rotation_y(a5) @ rotation_x(-a6)
    tcp = wrist + r06 @ np.array([model.d6 + model.tool_x_mm, 0.0, 0.0])
    return r06, tcp


def inverse_kinematics(model: KinematicModel, rotation: np.ndarray,
                       position_mm: np.ndarray) -> tuple[float, ...] | None:
    """Joint angles A1..A6 (deg) of a TCP pose: elbow up, A5 >= 0; None when out of reach.

    Plain float arithmetic (it runs every cycle of the simulated controller).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    reach = model.d6 + model.tool_x_mm
    px, py, pz = (float(v) for v in position_mm)
    wx, wy, wz = px - reach * r00, py - reach * r10, pz - reach * r20    # wrist centre
    a1 = -math.atan2(wy, wx)
    r = math.hypot(wx, wy) - model.a1
    z = wz - model.d1
    l3 = math.hypot(model.a3, model.d4)
    phi = math.atan2(model.a3, model.d4)
    cos_gamma = (r * r + z * z - model.a2 ** 2 - l3 ** 2) / (2.0 * model.a2 * l3)
    if abs(cos_gamma) > 1.0:
        return None
    gamma = math.acos(cos_gamma)
    alpha = math.atan2(z, r) + math.atan2(l3 * math.sin(gamma), model.a2 + l3 * math.cos(gamma))
    a2 = -alpha
    a3 = gamma + phi
    # m = (Rz(-A1) Ry(A2 + A3))^T R, only the entries the wrist angles need.
    ct, st = math.cos(-a1), math.sin(-a1)
    cp, sp = math.cos(a2 + a3), math.sin(a2 + a3)
    # Columns of r03: (ct cp, st cp, -sp), (-st, ct, 0), (ct sp, st sp, cp).
    m00 = ct * cp * r00 + st * cp * r10 - sp * r20
    m01 = ct * cp * r01 + st * cp * r11 - sp * r21
    m02 = ct * cp * r02 + st * cp * r12 - sp * r22
    m10 = -st * r00 + ct * r10
    m11 = -st * r01 + ct * r11
    m20 = ct * sp * r00 + st * sp * r10 + cp * r20
    m21 = ct * sp * r01 + st * sp * r11 + cp * r21
    b = math.acos(max(-1.0, min(1.0, m00)))
    if abs(math.sin(b)) < 1e-9:
        a, c = 0.0, math.atan2(m21, m11)
    else:
        a, c = math.atan2(m10, -m20), math.atan2(m01, m02)
    return tuple(math.degrees(v) for v in (a1, a2, a3, -a, b, -c))


# --- the controller --------------------------------------------------------------


@dataclass(frozen=True)
class CorrectionLimits:
    """POSCORR-like limits of the simulated controller.

    Attributes:
        max_offset_mm: Largest total offset from the RSI start on each of X, Y, Z, mm.
        max_offset_deg: Largest total rotation from the RSI start, deg.
        max_step_mm: Largest translation in one cycle, mm.
        max_step_deg: Largest rotation in one cycle, deg.
    """

    max_offset_mm: float = 1000.0
    max_offset_deg: float = 90.0
    max_step_mm: float = 2.0
    max_step_deg: float = 1.0


class RsiRobot:
    """The simulated controller's RSI logic, one cycle at a time (see the module docstring)."""

    def __init__(self, config: RsiConfig, start_frame: tuple[float, ...], mode: str = 'relative',
                 cycle_s: float = 0.004, timeout_cycles: int = 100,
                 limits: CorrectionLimits | None = None, ipoc_start: int = 435413237,
                 stop_key: str = 'Stop', model: KinematicModel | None = None,
                 joints_every_n_cycles: int = 1, input_fields: tuple[str, ...] = (),
                 start_time_s: float = 0.0):
        """Set up the controller (RSI active, at ``start_frame``).

        Args:
            config: The RSI_EthernetConfig.xml (SEND: what to send; RECEIVE: HOLDON).
            start_frame: TCP pose where RSI starts (X, Y, Z mm, A, B, C deg).
            mode: ``relative`` or ``absolute`` (RSI_ON argument).
            cycle_s: 0.004 (#IPO_FAST) or 0.012 (#IPO).
            timeout_cycles: Late cycles in a row that stop RSI (RSI Timeout).
            limits: Correction limits.
            ipoc_start: First IPOC (it advances by the cycle in ms).
            stop_key: RECEIVE field that stops RSI when non-zero.
            model: Kinematic model for the joint values.
            joints_every_n_cycles: Update AIPos every N moving cycles (1: every cycle;
                more saves the inverse kinematics in fast mode; cartesian RIst is
                always exact).
            input_fields: SEND fields wired to the cell's I/O (the welder's
                inputs), written by :meth:`set_inputs`.
            start_time_s: Sim time of the first cycle, s.

        Raises:
            SimRobotError: Bad mode, cycle or timeout, or RECEIVE without RKorr.
        """
        if mode not in ('relative', 'absolute'):
            raise SimRobotError(f'correction mode {mode!r} must be relative or absolute')
        if not 0.001 <= cycle_s <= 0.1:
            raise SimRobotError(f'cycle {cycle_s} s must be within 0.001..0.1 s')
        if timeout_cycles < 1:
            raise SimRobotError(f'timeout {timeout_cycles} must be >= 1 cycle')
        self.config = config
        self.mode = mode
        self.cycle_s = float(cycle_s)
        self.cycle_ms = int(round(cycle_s * 1000))
        self.timeout_cycles = int(timeout_cycles)
        self.limits = limits or CorrectionLimits()
        self.model = model or KinematicModel()
        self.joints_every_n_cycles = max(1, int(joints_every_n_cycles))
        holdon = config.receive_holdon()
        self._korr_keys = [f'RKorr.{a}' for a in CARTESIAN_AXES]
        missing = [k for k in self._korr_keys if k not in holdon]
        if missing:
            raise SimRobotError(f'RECEIVE has no {", ".join(missing)}')
        self._holdon = holdon
        self._inputs: dict[str, int] = {k: 0 for k in input_fields}
        self._receive_elements = tuple(dict.fromkeys(k.split('.')[0] for k in holdon))
        self.stop_key = stop_key if stop_key in holdon else None
        # Fast reader of replies in exactly the layout the PC side formats from this config.
        sen = sen_format(config)
        self._sen_match = sen.matcher().fullmatch
        self._sen_groups = [(key, i + 1) for i, key in enumerate(sen.keys) if key in holdon]
        self._sen_ipoc_group = len(sen.keys) + 1
        self.ipoc = int(ipoc_start)
        self.start_time_s = float(start_time_s)
        self.sim_time_s = self.start_time_s
        self.cycles = 0
        self.moved = True            # whether the last cycle moved the TCP (the first: unknown)
        self._reply: dict | None = None
        self._last_fields: dict = {k: 0.0 for k in holdon}
        self.rotation, self.position_mm = frame_to_rp(start_frame)
        self.restart()

    def restart(self) -> None:
        """Start RSI again from the current pose (RSI_ON after a stop): Delay 0, no correction."""
        self.start_rotation, self.start_position_mm = self.rotation.copy(), self.position_mm.copy()
        self.start_frame = rp_to_frame(self.start_rotation, self.start_position_mm)
        self.start_joints = inverse_kinematics(self.model, self.start_rotation,
                                               self.start_position_mm) or (0.0,) * 6
        self.joints = self.start_joints
        self.frame = self.start_frame
        self.delay = 0
        self.late_in_row = 0
        self.active = True
        self.stop_reason = ''
        self.digital_outputs = 0
        self.out_of_reach = False
        self._last_fields = {k: 0.0 for k in self._holdon}
        self._last_absolute = (0.0,) * 6
        self._rotation_bound_deg = 0.0
        self._since_joints = 0
        self._reply = None
        self._build_datagram_format()

    # --- one cycle -------------------------------------------------------------

    def _build_datagram_format(self) -> None:
        """The <Rob> template with what stays constant while RSI runs written in once.

        RSol and ASPos (the interpolator's setpoint under RSI_MOVECORR) and the
        elements not simulated are fixed; RIst, AIPos, Delay and Digout stay
        slots. The datagram's head is re-formatted only when one of those changed.
        """
        base = rob_format(self.config)
        fixed = {}
        for key, (source, index) in zip(base.keys, self._plan_datagram()):
            if source == 'RSol':
                fixed[key] = self.start_frame[index]
            elif source == 'ASPos':
                fixed[key] = self.start_joints[index]
            elif source == 'zero':
                fixed[key] = 0
        self.format = base.with_fixed(fixed)
        self._dynamic = [plan for key, plan in zip(base.keys, self._plan_datagram())
                         if key not in fixed]
        self._head: bytes | None = None

    def _plan_datagram(self) -> list[tuple[str, int]]:
        plan = []
        for key in rob_format(self.config).keys:
            element, _, axis = key.partition('.')
            if key in self._inputs:
                plan.append(('input', key))
            elif element in ('RIst', 'RSol'):
                plan.append((element, CARTESIAN_AXES.index(axis)))
            elif element in ('AIPos', 'ASPos'):
                plan.append((element, JOINT_AXES.index(axis)))
            elif element == 'Delay':
                plan.append(('Delay', 0))
            elif element == 'Digout' and axis[1:].isdigit():
                plan.append(('Digout', int(axis[1:]) - 1))
            else:
                plan.append(('zero', 0))     # configured but not simulated (EIPos, MACur...)
        return plan

    def datagram(self) -> bytes:
        """The ``<Rob>`` datagram of the current cycle."""
        head = self._head
        if head is None:
            values = []
            for source, index in self._dynamic:
                if source == 'RIst':
                    values.append(self.frame[index])
                elif source == 'AIPos':
                    values.append(self.joints[index])
                elif source == 'Delay':
                    values.append(self.delay)
                elif source == 'Digout':
                    values.append((self.digital_outputs >> index) & 1)
                elif source == 'input':
                    values.append(self._inputs[index])
            head = self._head = self.format.format_head(tuple(values))
        return head + b'%d' % self.ipoc + self.format.tail

    def set_inputs(self, values: dict[str, int]) -> None:
        """The cell's inputs for the next datagrams (fields not wired to the cell are ignored)."""
        for key, value in values.items():
            if key in self._inputs and self._inputs[key] != value:
                self._inputs[key] = int(value)
                self._head = None

    @property
    def received(self) -> dict:
        """The RECEIVE fields applied in the last cycle (HOLDON applied on a late one)."""
        return self._last_fields

    def offer_reply(self, data: bytes) -> str:
        """Take a PC reply received during the current cycle.

        Returns:
            ``accepted``, ``stale`` (an earlier cycle's IPOC), ``wrong_ipoc`` (any
            other), ``malformed`` or ``duplicate`` (a second reply in the same
            cycle is ignored).
        """
        m = self._sen_match(data)
        if m is not None:
            # The layout this config implies, numbers checked by the pattern: no parser needed.
            ipoc = int(m.group(self._sen_ipoc_group))
            if ipoc != self.ipoc:
                return 'stale' if ipoc < self.ipoc else 'wrong_ipoc'
            if self._reply is not None:
                return 'duplicate'
            self._reply = {key: float(m.group(g)) for key, g in self._sen_groups}
            return 'accepted'
        try:
            datagram = parse_datagram(data, 'Sen', self._receive_elements)
            fields = {k: datagram.values[k] for k in self._holdon if k in datagram.values}
            for key in self._korr_keys:
                value = fields.get(key)
                if not isinstance(value, float) or not math.isfinite(value):
                    raise MalformedDatagram(f'{key} missing or not a number')
        except MalformedDatagram:
            return 'malformed'
        if datagram.type != self.config.sentype:
            return 'malformed'
        if datagram.ipoc != self.ipoc:
            return 'stale' if datagram.ipoc < self.ipoc else 'wrong_ipoc'
        if self._reply is not None:
            return 'duplicate'
        self._reply = fields
        return 'accepted'

    def end_cycle(self) -> None:
        """Close the cycle: apply the reply (or the late-cycle fallback), check limits, advance."""
        self.moved = False
        if self.active:
            reply = self._reply
            if reply is None:
                self.delay += 1
                self.late_in_row += 1
                self._head = None
                fields = {k: (self._last_fields[k] if self._holdon[k] else 0.0)
                          for k in self._holdon}
            else:
                self.late_in_row = 0
                fields = reply if len(reply) == len(self._holdon) else \
                    {k: float(reply.get(k, self._last_fields[k])) for k in self._holdon}
            self._last_fields = fields
            if self.late_in_row >= self.timeout_cycles:
                self._stop(f'{KSS29002}: {self.late_in_row} late RSI packets in a row '
                           f'(Timeout {self.timeout_cycles})')
            else:
                if self.stop_key is not None and fields.get(self.stop_key):
                    self._stop('stop signal received from the sensor')
                else:
                    dio = fields.get('DiO')
                    if isinstance(dio, float) and int(dio) != self.digital_outputs:
                        self.digital_outputs = int(dio)
                        self._head = None
                    self._apply(tuple(fields[k] for k in self._korr_keys))
        self._reply = None
        self.ipoc += self.cycle_ms
        self.cycles += 1
        # from the count, not a running sum: a sum's rounding grows with the sim time
        # before it, and a device's trigger would then fall on other cycles
        self.sim_time_s = self.start_time_s + self.cycles * self.cycle_s

    def _stop(self, reason: str) -> None:
        self.active = False
        self.stop_reason = reason

    def _apply(self, correction: tuple[float, ...]) -> None:
        lim = self.limits
        rotates = correction[3] != 0.0 or correction[4] != 0.0 or correction[5] != 0.0
        if self.mode == 'relative' and not rotates:
            self._translate(correction[0], correction[1], correction[2])
            return
        if self.mode == 'absolute':
            if correction == self._last_absolute:
                return                                     # holding: nothing moves
            new_r, new_p = apply_correction(self.start_rotation, self.start_position_mm, correction)
            step_deg = rotation_angle_deg(new_r @ self.rotation.T)
            offset_deg = rotation_angle_deg(new_r @ self.start_rotation.T) if rotates else 0.0
        else:
            new_r, new_p = apply_correction(self.rotation, self.position_mm, correction)
            step_deg = rotation_angle_deg(new_r @ self.rotation.T)
            # Sum of step angles bounds the total rotation: the exact angle only near the limit.
            self._rotation_bound_deg += step_deg
            offset_deg = rotation_angle_deg(new_r @ self.start_rotation.T) \
                if self._rotation_bound_deg > lim.max_offset_deg else 0.0
        dx, dy, dz = (new_p - self.position_mm).tolist()
        step_mm = math.sqrt(dx * dx + dy * dy + dz * dz)
        offset = new_p - self.start_position_mm
        if step_mm > lim.max_step_mm or step_deg > lim.max_step_deg:
            self._stop(f'correction limit: step {step_mm:.4f} mm / {step_deg:.4f} deg in one cycle '
                       f'(limits {lim.max_step_mm} mm / {lim.max_step_deg} deg)')
            return
        if max(abs(v) for v in offset.tolist()) > lim.max_offset_mm or offset_deg > lim.max_offset_deg:
            self._stop(f'correction limit: offset {np.round(offset, 3).tolist()} mm / '
                       f'{offset_deg:.3f} deg from the RSI start (limits {lim.max_offset_mm} mm / '
                       f'{lim.max_offset_deg} deg)')
            return
        if self.mode == 'absolute':
            self._last_absolute = correction
        self.frame = rp_to_frame(new_r, new_p)
        self._moved(new_r, new_p)

    def _translate(self, dx: float, dy: float, dz: float) -> None:
        """A relative correction without rotation, in plain floats (the common cycle)."""
        if dx == 0.0 and dy == 0.0 and dz == 0.0:
            return                                         # a zero increment holds
        lim = self.limits
        step_mm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if step_mm > lim.max_step_mm:
            self._stop(f'correction limit: step {step_mm:.4f} mm / 0.0000 deg in one cycle '
                       f'(limits {lim.max_step_mm} mm / {lim.max_step_deg} deg)')
            return
        x, y, z = self.frame[0] + dx, self.frame[1] + dy, self.frame[2] + dz
        sx, sy, sz = self.start_frame[:3]
        offset_deg = rotation_angle_deg(self.rotation @ self.start_rotation.T) \
            if self._rotation_bound_deg > lim.max_offset_deg else 0.0
        if max(abs(x - sx), abs(y - sy), abs(z - sz)) > lim.max_offset_mm or \
                offset_deg > lim.max_offset_deg:
            self._stop(f'correction limit: offset {[round(x - sx, 3), round(y - sy, 3), round(z - sz, 3)]}'
                       f' mm / {offset_deg:.3f} deg from the RSI start (limits '
                       f'{lim.max_offset_mm} mm / {lim.max_offset_deg} deg)')
            return
        self.frame = (x, y, z) + self.frame[3:]            # A, B, C unchanged
        self._moved(self.rotation, np.array((x, y, z)))

    def _moved(self, rotation: np.ndarray, position_mm: np.ndarray) -> None:
        self.rotation, self.position_mm = rotation, position_mm
        self.moved = True
        self._head = None
        self._since_joints += 1
        if self._since_joints >= self.joints_every_n_cycles:
            self._since_joints = 0
            joints = inverse_kinematics(self.model, rotation, position_mm)
            self.out_of_reach = joints is None
            if joints is not None:
                self.joints = joints


# --- the UDP loop ----------------------------------------------------------------


class RsiRobotLoop:
    """Runs an :class:`RsiRobot` over UDP on its own thread.

    Attributes:
        robot: The controller logic.
        replies, late_cycles, wrong_ipoc, malformed: Counters of what came back.
        resends: Fast mode: datagrams sent again because the PC's reply was slow.
        events: Messages for the node's log.
    """

    def __init__(self, robot: RsiRobot, pc_address: tuple[str, int], fast_mode: bool = False,
                 fast_reply_timeout_s: float = 0.05, max_real_time_factor: float = 0.0,
                 bind_address: tuple[str, int] = ('0.0.0.0', 0),
                 on_cycle: Callable[[RsiRobot], None] | None = None, rt_priority: int = 0,
                 pace: PaceGate | None = None, rest_real_time_factor: float = 0.0,
                 fast_link_timeout_s: float = 2.0,
                 on_sample: Callable[[RsiRobot], None] | None = None):
        """Open the socket (not yet running).

        Args:
            robot: The controller.
            pc_address: (IP_NUMBER, PORT) of the PC, from the config.
            fast_mode: Next datagram as soon as the reply is in (sim time runs free).
            fast_reply_timeout_s: Fast mode: wall time to wait for a reply before
                the datagram is sent again (same IPOC: sim time waits for the PC), s.
            max_real_time_factor: Fast mode: cap of sim time / wall time (0: none).
            rest_real_time_factor: Fast mode: cap of sim time / wall time while the TCP
                rests (0: the same as moving). At 1 the graph's latencies between
                motions (service calls, action round trips) take the sim time they
                take on a real cell, instead of that time times the speed-up.
            fast_link_timeout_s: Fast mode: wall time a cycle may go unanswered before
                it counts late (the PC is gone); the next ones then count late after
                the reply timeout each, up to the RSI timeout, s.
            bind_address: Local address of the controller's socket.
            on_cycle: Called on the loop thread once per cycle with the state the cycle's
                datagram reports, right after sending it (publishing overlaps the PC's
                reply), and once more when RSI stops.
            on_sample: Called on the loop thread once per cycle right before its
                datagram is built, with the state it reports: the cell's I/O is
                sampled at that instant, so the inputs it sets (:meth:`RsiRobot.set_inputs`)
                go out with the pose they were sampled at.
            rt_priority: SCHED_FIFO priority of the loop thread, 1..99, as the controller's
                RSI runs in real time (0: normal scheduling; where not permitted it runs
                normally and says so in :attr:`events`).
            pace: Fast mode: what sim time waits for (the samples' consumers)
                (:class:`weld_sim.pacing.PaceGate`); the loop blocks in its
                ``wait(sim_time_s, timeout_s)`` until the next cycle may run.
        """
        self.robot = robot
        self.pc_address = pc_address
        self.fast_mode = fast_mode
        self.fast_reply_timeout_s = float(fast_reply_timeout_s)
        self.max_real_time_factor = float(max_real_time_factor)
        self.rest_real_time_factor = float(rest_real_time_factor)
        self.fast_link_timeout_s = float(fast_link_timeout_s)
        self.on_cycle = on_cycle
        self.on_sample = on_sample
        self.rt_priority = int(rt_priority)
        self.pace = pace
        self.replies = 0
        self.late_cycles = 0
        self.resends = 0            # fast mode: datagrams sent again for a slow PC
        self._sensor_seen = False   # fast mode: no cycle runs before the first reply
        self.wrong_ipoc = 0
        self.malformed = 0
        self.events: list[str] = []
        self._pause_until = 0.0
        self._sampled_ipoc: int | None = None   # the IPOC on_cycle last saw
        self._io_ipoc: int | None = None        # the IPOC on_sample last saw
        self._rejected = False      # fast mode: this cycle got a wrong reply (not a stale one)
        self._lock = threading.Lock()      # guards restart() against a cycle in progress
        self._running = threading.Event()
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(bind_address)
        self._thread = threading.Thread(target=self._run, name='sim_rsi', daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        """Local (ip, port) the controller sends from."""
        return self._socket.getsockname()

    def start(self) -> None:
        """Start cycling."""
        self._running.set()
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop and close the socket."""
        self._running.clear()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._socket.close()

    def pause(self, seconds: float) -> None:
        """Lose every datagram for ``seconds`` of wall time (a network gap).

        The controller keeps cycling: each unanswered cycle counts late and
        falls back to HOLDON, as on a real cell whose cable is pulled.
        """
        self._pause_until = time.monotonic() + seconds

    def restart(self) -> None:
        """Restart RSI after a stop (like starting the RSI program again on the pendant)."""
        with self._lock:
            self.robot.restart()

    def _collect_fast(self) -> bool:
        """Fast mode: read the reply to this cycle's datagram; True if one was accepted.

        The socket blocks with the reply timeout set once as SO_RCVTIMEO, so the
        usual cycle is one recvfrom (a timeout in Python's socket is a poll and
        a non-blocking read, and switching modes an ioctl each: on this VM the
        syscalls were a good part of the cycle). Anything but the accepted reply
        falls back to the general reading until the deadline.
        """
        deadline = time.monotonic() + self.fast_reply_timeout_s
        try:
            data, _ = self._socket.recvfrom(65536)
        except OSError:                 # EAGAIN at SO_RCVTIMEO: no reply in time
            return False
        if self._take(data):
            return True
        accepted = self._collect(deadline, True)
        self._socket.settimeout(None)   # blocking again, with its SO_RCVTIMEO
        return accepted

    def _take(self, data: bytes) -> bool:
        """Offer one datagram to the controller and count it; True if accepted."""
        status = self.robot.offer_reply(data)
        if status == 'accepted':
            self.replies += 1
            return True
        if status in ('wrong_ipoc', 'stale'):
            self.wrong_ipoc += 1
        elif status == 'malformed':
            self.malformed += 1
        # the PC answered this cycle, wrongly: late, whatever the mode
        self._rejected = self._rejected or status in ('wrong_ipoc', 'malformed')
        return False

    def _collect(self, deadline: float, stop_on_reply: bool) -> bool:
        """Read replies until ``deadline`` (monotonic); True if one was accepted."""
        sock = self._socket
        accepted = False
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return accepted
            sock.settimeout(remaining)
            try:
                data, _ = sock.recvfrom(65536)
            except TimeoutError:
                return accepted
            except OSError:
                return accepted
            if self._take(data):
                accepted = True
                if stop_on_reply:
                    return True

    def _drain_stale(self) -> None:
        """Drop replies that arrived after their cycle ended (they are late)."""
        sock = self._socket
        if sock.gettimeout() is not None:
            sock.settimeout(0.0)    # a Python timeout polls for it before even a DONTWAIT read
        recvfrom = sock.recvfrom
        while True:
            try:
                data, _ = recvfrom(65536, socket.MSG_DONTWAIT)
            except OSError:             # BlockingIOError: nothing more queued
                return
            self.robot.offer_reply(data)       # never accepted: the IPOC has moved on
            self.wrong_ipoc += 1

    def _call_on_cycle(self) -> None:
        if self.on_cycle is not None and self.robot.ipoc != self._sampled_ipoc:
            self._sampled_ipoc = self.robot.ipoc      # once per cycle: a resend is no new one
            try:
                self.on_cycle(self.robot)
            except Exception as exc:  # noqa: BLE001 - publishing must not stop the controller
                self.events.append(f'on_cycle failed: {exc!r}')

    def _wait_for_pace(self, sim_time_s: float) -> None:
        """Hold the cycle at ``sim_time_s`` until every pacing source allows it.

        A hold longer than ``_LONG_HOLD_S`` of wall time is reported in
        :attr:`events` with the sources that held it (a real link would count
        it as lost packets; here it is a simulated sensor falling behind).
        """
        held_by = self.pace.behind(sim_time_s)
        start_s = time.monotonic()
        while self._running.is_set() and not self.pace.wait(sim_time_s, _PACE_WAIT_S):
            pass
        held_s = time.monotonic() - start_s
        if held_s > _LONG_HOLD_S:
            self.events.append(f'sim time held {held_s:.1f} s of wall time at '
                               f'{sim_time_s:.3f} s by {", ".join(held_by) or "a pacing source"}')

    def _run(self) -> None:
        if self.rt_priority > 0:
            try:       # this thread only (Linux schedules threads)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
                self.events.append(f'RSI thread at SCHED_FIFO priority {self.rt_priority}')
            except (OSError, AttributeError) as exc:
                self.events.append(f'SCHED_FIFO priority {self.rt_priority} not permitted ({exc}): '
                                   'normal scheduling')
        robot = self.robot
        if self.fast_mode:
            set_receive_timeout(self._socket, self.fast_reply_timeout_s)
        next_send = time.monotonic()
        wall_start = time.monotonic()
        wall_due = 0.0                  # fast mode: wall time the sim time so far may take, s
        stale_possible = True           # a reply may come after its cycle ended
        unanswered_since: float | None = None   # fast mode: the current cycle's first send
        link_lost = False               # fast mode: the PC left a cycle unanswered too long
        while self._running.is_set():
            if not robot.active:
                time.sleep(0.002)
                next_send = time.monotonic()
                wall_start, wall_due = time.monotonic(), 0.0
                continue
            with self._lock:
                if stale_possible:
                    self._drain_stale()
                if self.on_sample is not None and robot.ipoc != self._io_ipoc:
                    self._io_ipoc = robot.ipoc      # once per cycle: a resend is no new one
                    try:
                        self.on_sample(robot)
                    except Exception as exc:  # noqa: BLE001 - as on_cycle
                        self.events.append(f'on_sample failed: {exc!r}')
                # During a pause the datagram is lost on the way: the cycle runs, unanswered.
                if time.monotonic() >= self._pause_until:
                    try:
                        self._socket.sendto(robot.datagram(), self.pc_address)
                    except OSError as exc:
                        self.events.append(f'send failed: {exc}')
                # Publish the state this datagram reports while the PC works on its reply.
                self._call_on_cycle()
                if self.fast_mode:
                    self._rejected = False
                    accepted = self._collect_fast()
                    if not accepted and not self._sensor_seen:
                        # RSI is switched on once the PC side answers (as an operator
                        # starts the program after the PC): under load the bridge may
                        # start seconds after the robot, which must not count that late
                        continue        # the same datagram again, no cycle, no Delay
                    if accepted and not self._sensor_seen:
                        self._sensor_seen = True
                        self.events.append('fast mode: the sensor answered, RSI runs')
                    if accepted:
                        unanswered_since, link_lost = None, False
                    elif not link_lost and not self._rejected:
                        # a slow PC holds sim time (the cycle is sent again) rather than
                        # costing a late cycle: the load must not change what happens
                        now = time.monotonic()
                        unanswered_since = unanswered_since or now
                        if now - unanswered_since < self.fast_link_timeout_s:
                            self.resends += 1
                            continue
                        link_lost = True
                        self.events.append(f'fast mode: no reply for {now - unanswered_since:.1f}'
                                           ' s of wall time: cycles count late')
                    unanswered_since = None
                else:
                    next_send += robot.cycle_s
                    if next_send < time.monotonic() - robot.cycle_s:
                        next_send = time.monotonic()      # a stall of the VM: no burst to catch up
                    accepted = self._collect(next_send, False)
                # only a cycle without its reply leaves one to come late (a duplicate
                # of an accepted one is read as a wrong IPOC in the next cycle)
                stale_possible = not accepted or not self.fast_mode
                if not accepted:
                    self.late_cycles += 1
                was_active = robot.active
                robot.end_cycle()
                if was_active and not robot.active:
                    self.events.append(f'RSI stopped: {robot.stop_reason}')
                    self._call_on_cycle()           # the last state: no datagram follows
            if self.fast_mode and self.pace is not None:
                # sim time waits for the slowest simulated sensor (outside the lock:
                # a restart may come meanwhile)
                if not self.pace.wait(robot.sim_time_s, _PACE_WAIT_S):
                    self._wait_for_pace(robot.sim_time_s)
            if self.fast_mode:
                factor = self.max_real_time_factor
                if not robot.moved and self.rest_real_time_factor > 0:
                    factor = self.rest_real_time_factor if factor <= 0 else \
                        min(factor, self.rest_real_time_factor)
                if factor > 0:
                    elapsed = time.monotonic() - wall_start
                    # no credit for time spent slower than the cap: no burst after a hold
                    wall_due = max(wall_due, elapsed - _MAX_CREDIT_S) + robot.cycle_s / factor
                    if wall_due > elapsed:
                        time.sleep(wall_due - elapsed)
                else:
                    wall_due = time.monotonic() - wall_start
