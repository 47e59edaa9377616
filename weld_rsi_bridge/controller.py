"""The per-cycle RSI controller: one robot datagram in, one reply out.

Owned by the UDP thread (:mod:`weld_rsi_bridge.udp_server`); other threads talk
to it only through :meth:`RsiController.submit` (a lock-free deque drained at
the start of each cycle) and read :attr:`RsiController.snapshot` (an immutable
object replaced each cycle), so nothing the ROS side does can delay a reply.

Each cycle:

1. Path: the active :class:`~weld_rsi_bridge.trajectory.LinearMove` gives the
   nominal pose (or the nominal pose holds).
2. Sensor-adaptive input (the paper's SAIC): each correction received is added
   once to a cumulative target correction; the applied correction slews toward
   it at ``correction_rate`` and is added on top of the path, never to the
   profile itself, so the profile is not distorted.
3. Weave offset on top.
3a. Arc (a move that welds, :attr:`MoveHandle.arc`): the move's first cycle
   switches the welder's outputs on and holds the pose until the robot's
   datagram reports the arc established; then the path runs. An arc that does
   not establish within ``arc_start_timeout_s`` fails the move before it moves;
   one lost for ``arc_loss_s`` during the path stops it on a ramp. The cycle the
   path ends switches the arc off. Strike, weld and stop are thus counted in
   cycles of the robot's clock, never in the PC's latency.
3b. Touch (a guarded move, :attr:`MoveHandle.stop_on_touch`): the first cycle
   switches the welder's touch-sensing voltage on; from the next datagram on,
   the path stops in the cycle whose datagram reports the wire touching, and
   the contact is the TCP that datagram measured (the paper's sensor-adaptive
   input closed over the touch input, inside the loop).
4. Safety: the step from the last commanded pose is checked
   (:func:`~weld_rsi_bridge.safety.step_violation`); a violation holds and faults.
5. Reply: ``#ABSOLUTE``: the correction from the RSI start pose (``RSol``);
   ``#RELATIVE``: the increment from the last commanded pose, re-synchronised to
   ``RIst`` whenever the robot's Delay count shows a reply was not applied.

The trajectory advances once per new IPOC, not by wall clock: when robot
packets stop and resume, the path resumes where it was (no jump).

Prepared ahead: right after a reply goes out, :meth:`RsiController.prepare`
plans the next cycle (steps 1-5) and formats its reply up to the IPOC, so that
when the robot's next datagram is the expected one (new IPOC, Delay unchanged:
our last reply was applied) the loop only splices its IPOC in and sends, then
:meth:`RsiController.commit` applies the planned cycle. Any other datagram
(first one, duplicate IPOC, grown Delay, a gap, another RSol) goes through
:meth:`RsiController.step`, which discards the plan and does the same work
from the parsed datagram, re-synchronising first.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from weld_core.frames import rotation_angle_deg
from weld_rsi_bridge.errors import MalformedDatagram, MoveRejected
from weld_rsi_bridge.protocol import (CARTESIAN_AXES, Datagram, RsiConfig, correction_between,
                                      frame_to_rp, sen_format)
from weld_rsi_bridge.safety import SafetyLimits, check_move, step_violation
from weld_rsi_bridge.trajectory import LinearMove, WeaveSpec
from weld_rsi_bridge.welder_channels import (NO_INPUTS, NO_OUTPUTS, WelderChannels,
                                              WelderInputs, WelderOutputs)

MODES = ('relative', 'absolute')
# A resumed robot further than this from the last command has been moved by someone else.
_RESYNC_TOLERANCE_MM = 0.5
_RESYNC_TOLERANCE_DEG = 0.2


@dataclass
class MoveHandle:
    """A move handed to the RSI thread, and how it went (written by the RSI thread only).

    Attributes:
        move: The planned move.
        done: Set when the move finished, failed or was cancelled.
        success: True when it reached its target.
        message: Reason of a failure, or 'cancelled'.
        final_frame: Measured RIst (X, Y, Z mm, A, B, C deg) at the end.
        position_error_mm: Distance from the final measured pose to the commanded end pose, mm.
        orientation_error_deg: Angle from the final measured pose to the commanded end pose, deg.
        progress: 0..1 so far.
        remaining_mm: Straight-line distance left, mm.
        current_frame: Latest measured RIst.
        arc: The welder's outputs while the move welds (arc on and its set-points);
            None for a move without the arc.
        started_ipoc: IPOC of the cycle the path started (after the strike), None before.
        finished_ipoc: IPOC of the cycle the move ended (success or not), None before.
        started_wall_s, finished_wall_s: Wall clock (time.time) at those cycles, s.
        stop_on_touch: A guarded move: it ends in the cycle the wire touches.
        touched: A guarded move ended on the touch (its final frame is the contact).
    """

    move: LinearMove
    done: threading.Event = field(default_factory=threading.Event)
    success: bool = False
    message: str = ''
    final_frame: tuple[float, ...] | None = None
    position_error_mm: float = math.nan
    orientation_error_deg: float = math.nan
    progress: float = 0.0
    remaining_mm: float = 0.0
    current_frame: tuple[float, ...] | None = None
    arc: WelderOutputs | None = None
    started_ipoc: int | None = None
    finished_ipoc: int | None = None
    started_wall_s: float = math.nan
    finished_wall_s: float = math.nan
    # the arc's phase: None (not started), 'strike', 'weld' or 'ended'
    arc_phase: str | None = None
    arc_cycles: int = 0
    arc_fault: str = ''
    stop_on_touch: bool = False
    touched: bool = False
    # a guarded move's phase: None (not started), 'sense', 'guard'
    guard_phase: str | None = None


@dataclass(frozen=True)
class ControllerSnapshot:
    """State of the controller after a cycle (immutable; replaced every cycle).

    Attributes:
        ipoc: IPOC of the last robot datagram.
        robot_delay: The robot's Delay D (late-reply count reported by the controller).
        measured_frame: RIst (X, Y, Z mm, A, B, C deg), base.
        commanded_frame: The pose commanded this cycle.
        moving: A move is executing.
        stopped: The RSI stop signal is being sent.
        correction_mm: Cumulative sensor correction applied, translation (3,), mm, base.
        correction_rotvec_deg: Cumulative sensor correction applied, rotation vector (3,), deg, base.
        fault: Empty when healthy, else the latest fault.
        cycles: Cycles stepped (new IPOCs).
        duplicates: Datagrams with an IPOC already answered.
        resyncs: Times the commanded pose was re-synchronised to RIst.
        rejected_corrections: Sensor corrections refused (cumulative limit).
        welder_outputs: The welder's outputs in the last reply.
        welder_inputs: The welder's inputs in the last datagram.
    """

    ipoc: int = 0
    robot_delay: int = 0
    measured_frame: tuple[float, ...] | None = None
    commanded_frame: tuple[float, ...] | None = None
    moving: bool = False
    stopped: bool = False
    correction_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    correction_rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fault: str = ''
    cycles: int = 0
    duplicates: int = 0
    resyncs: int = 0
    rejected_corrections: int = 0
    welder_outputs: WelderOutputs = NO_OUTPUTS
    welder_inputs: WelderInputs = NO_INPUTS


class RsiController:
    """Turns each robot datagram into the reply (see the module docstring)."""

    def __init__(self, config: RsiConfig, mode: str = 'relative', cycle_s: float = 0.004,
                 limits: SafetyLimits | None = None, stop_key: str = 'Stop',
                 rotation_speed_deg_s: float = 60.0, welder: WelderChannels | None = None,
                 arc_start_timeout_s: float = 1.0, arc_loss_s: float = 0.02):
        """Set up the controller.

        Args:
            config: The RSI configuration (RECEIVE must contain RKorr.X..C).
            mode: ``relative`` (RSI_ON(#RELATIVE)) or ``absolute``.
            cycle_s: RSI cycle, s.
            limits: Safety limits (defaults if None).
            stop_key: RECEIVE field that carries the RSI stop signal (``Stop``);
                if the config has no such field, a stop only holds the robot.
            rotation_speed_deg_s: Highest orientation speed of moves, deg/s.
            welder: Where the welder's signals are in the datagrams (None: no
                welder, moves with the arc are refused).
            arc_start_timeout_s: Longest strike: the arc must be established
                this long after the outputs went on, s.
            arc_loss_s: An arc reported out for this long during a pass is lost, s.

        Raises:
            MoveRejected: Unknown mode.
            RsiConfigError: RECEIVE lacks the RKorr fields, or the welder's
                channels are not in the configuration.
        """
        from weld_rsi_bridge.errors import RsiConfigError
        if mode not in MODES:
            raise MoveRejected(f'correction mode {mode!r} is not one of {MODES}')
        self.mode = mode
        self.cycle_s = float(cycle_s)
        self._cycle_ms = max(1, int(round(cycle_s * 1000)))
        self.limits = limits or SafetyLimits()
        self.rotation_speed_deg_s = float(rotation_speed_deg_s)
        self.format = sen_format(config)
        keys = self.format.keys
        missing = [f'RKorr.{a}' for a in CARTESIAN_AXES if f'RKorr.{a}' not in keys]
        if missing:
            raise RsiConfigError(f'RECEIVE has no {", ".join(missing)}: the bridge corrects with RKorr')
        self._korr_index = [keys.index(f'RKorr.{a}') for a in CARTESIAN_AXES]
        self._stop_index = keys.index(stop_key) if stop_key in keys else None
        self._dio_index = keys.index('DiO') if 'DiO' in keys else None
        self.has_stop_signal = self._stop_index is not None
        self._template = [0] * len(keys)
        self._commands: collections.deque = collections.deque()
        # Handles as they finish (for a process that reports them); old ones fall off.
        self.finished: collections.deque[MoveHandle] = collections.deque(maxlen=64)
        self._snapshot_args: tuple | None = None
        self._snapshot_cache = ControllerSnapshot()
        self.digital_outputs = 0
        self.welder = welder
        if welder is not None:
            welder.check(config)
        self._welder_index = [(keys.index(k), k) for k in welder.output_fields] if welder else []
        self._arc_start_cycles = max(1, math.ceil(arc_start_timeout_s / self.cycle_s - 1e-9))
        self._arc_loss_cycles = max(1, math.ceil(arc_loss_s / self.cycle_s - 1e-9))
        self.arc_start_timeout_s = float(arc_start_timeout_s)
        self._reset_state()

    @property
    def last_ipoc(self) -> int | None:
        """IPOC of the latest robot datagram (None before the first)."""
        return self._last_ipoc

    @property
    def cycle_ms(self) -> int:
        """The RSI cycle, ms (the IPOC's step)."""
        return self._cycle_ms

    @property
    def welder_io(self) -> tuple[WelderOutputs, WelderInputs]:
        """The welder's outputs in the last reply and its inputs in the last datagram.

        As the snapshot has them (the last applied cycle), not as the next reply,
        already planned, will have them.
        """
        return self._applied_welder_io

    @property
    def path_start_ipoc(self) -> int | None:
        """IPOC of the first cycle of the running move's path (None: none runs, or it holds)."""
        handle = self._handle
        return handle.started_ipoc if handle is not None else None

    @property
    def input_fields(self) -> tuple[str, ...]:
        """SEND fields this controller reads besides RIst, RSol and Delay (the welder's inputs)."""
        return self.welder.input_fields if self.welder is not None else ()

    # --- thread-safe interface -------------------------------------------------

    def submit(self, command: tuple) -> None:
        """Queue a command for the next cycle (any thread; never blocks).

        Commands: ``('move', MoveHandle)``, ``('cancel', MoveHandle)``,
        ``('correct', translation_mm (3,), rotvec_deg (3,))``, ``('stop', reason)``,
        ``('reset',)``, ``('clear_correction',)``, ``('gap',)``, ``('limits', SafetyLimits)``,
        ``('welder', WelderOutputs)`` (outside a move; during a move only all outputs
        off is taken, and it stops a move that welds or touches).
        """
        self._commands.append(command)

    def plan_move(self, target_rotation: np.ndarray, target_position_mm: np.ndarray,
                  speed_mm_s: float, acceleration_mm_s2: float,
                  weave: WeaveSpec | None = None) -> MoveHandle:
        """Plan a move from the current nominal pose and check it against the limits.

        Call from the ROS side, then :meth:`submit` ``('move', handle)``.

        Raises:
            MoveRejected: No robot connection yet, RSI stopped, or a limit broken.
        """
        snap = self.snapshot
        nominal = self._nominal                 # (rotation, position), replaced as one tuple
        if nominal is None:
            raise MoveRejected('no robot datagram received yet: the start pose is unknown')
        if snap.stopped:
            raise MoveRejected('RSI stop is active: reset it first')
        start_r, start_p = nominal[0].copy(), nominal[1].copy()
        move = LinearMove(start_r, start_p, target_rotation, target_position_mm, speed_mm_s,
                          acceleration_mm_s2, self.cycle_s, self.rotation_speed_deg_s, weave)
        check_move(self.limits, move)
        return MoveHandle(move)

    # --- RSI thread ------------------------------------------------------------

    def _reset_state(self) -> None:
        self._initialised = False
        self._last_ipoc: int | None = None
        self._last_delay: float | None = None
        self._last_reply: bytes | None = None
        self._cmd_r = np.eye(3)
        self._cmd_p = np.zeros(3)
        self._nom_r = np.eye(3)
        self._nom_p = np.zeros(3)
        self._nominal: tuple[np.ndarray, np.ndarray] | None = None
        self._target_corr_r = np.eye(3)
        self._target_corr_p = np.zeros(3)
        self._corr_r = np.eye(3)
        self._corr_p = np.zeros(3)
        self._corr_pending = False
        self._corr_nonzero = False
        self._start_key: tuple[float, ...] | None = None
        self._start_r = np.eye(3)
        self._start_p = np.zeros(3)
        self._handle: MoveHandle | None = None
        self._finishing: MoveHandle | None = None
        self._stopped = False
        self._fault = ''
        self._gap = False
        self._cycles = 0
        self._duplicates = 0
        self._resyncs = 0
        self._rejected = 0
        self._last_measured: tuple[float, ...] | None = None
        self._prepared: tuple | None = None
        self._prepared_head: bytes | None = None
        self._welder_out = NO_OUTPUTS
        self._welder_in = NO_INPUTS
        self._welder_values: tuple = (None, [])
        self._applied_welder_io = (NO_OUTPUTS, NO_INPUTS)

    def _finish(self, handle: MoveHandle, success: bool, message: str,
                frame: tuple[float, ...] | None) -> None:
        handle.success = success
        handle.message = message
        handle.final_frame = frame
        handle.finished_ipoc = self._last_ipoc
        handle.finished_wall_s = time.time()
        if handle.arc_phase in ('strike', 'weld'):
            self._arc_off()
        if handle.guard_phase is not None:
            self._welder_out = dataclasses.replace(self._welder_out, touch_sense=False)
            handle.guard_phase = None
        handle.done.set()
        self.finished.append(handle)

    def _arc_off(self) -> None:
        self._welder_out = WelderOutputs(wire_feed_m_min=self._welder_out.wire_feed_m_min,
                                         current_a=self._welder_out.current_a,
                                         voltage_v=self._welder_out.voltage_v)

    def _abort_move(self, message: str, frame: tuple[float, ...] | None) -> None:
        if self._handle is not None:
            self._finish(self._handle, False, message, frame)
            self._handle = None

    def _drain(self, measured: tuple[float, ...]) -> None:
        while self._commands:
            command = self._commands.popleft()
            kind = command[0]
            if kind == 'move':
                handle: MoveHandle = command[1]
                if self._stopped:
                    self._finish(handle, False, 'RSI stop is active', measured)
                elif self._handle is not None or self._finishing is not None:
                    self._finish(handle, False, 'another move is executing', measured)
                elif not (np.allclose(handle.move.start_position_mm, self._nom_p, atol=1e-6)
                          and np.allclose(handle.move.start_rotation, self._nom_r, atol=1e-9)):
                    self._finish(handle, False, 'the nominal pose changed since the move was '
                                 'planned; plan it again', measured)
                elif (handle.arc is not None or handle.stop_on_touch) and self.welder is None:
                    self._finish(handle, False, 'this bridge has no welder channels '
                                 '(welder_io_file): it cannot '
                                 + ('weld' if handle.arc is not None else 'touch'), measured)
                elif handle.arc is None and (self._welder_out.arc_on or self._welder_out.wire_inch):
                    self._finish(handle, False, 'the arc or the wire feed is on outside a move '
                                 'that welds: switch it off first', measured)
                elif handle.stop_on_touch and not {'touch_sense', 'wire_touch'} <= (
                        set(self.welder.outputs) | set(self.welder.inputs)):
                    self._finish(handle, False, 'the welder channels have no touch_sense '
                                 'output or no wire_touch input: no guarded move', measured)
                else:
                    self._handle = handle
                    if handle.arc is not None:
                        handle.arc_phase = 'strike'
                        self._welder_out = handle.arc
                    elif handle.stop_on_touch:
                        handle.guard_phase = 'sense'
                        self._welder_out = dataclasses.replace(self._welder_out, arc_on=False,
                                                               touch_sense=True)
            elif kind == 'cancel':
                if self._handle is command[1]:
                    if self._handle.arc_phase in ('strike', 'weld'):
                        self._handle.arc_phase = 'ended'     # the arc goes off now, not
                        self._arc_off()                       # at the end of the ramp
                    self._handle.move.cancel()
            elif kind == 'correct':
                self._add_correction(np.asarray(command[1], float), np.asarray(command[2], float))
            elif kind == 'stop':
                self._stopped = True
                self._fault = f'stopped: {command[1]}'
                self._abort_move(f'stopped: {command[1]}', measured)
                # whoever switched them: a stopped cell has no arc, gas or wire
                self._welder_out = NO_OUTPUTS
            elif kind == 'reset':
                self._stopped = False
                self._fault = ''
            elif kind == 'clear_correction':
                if self._handle is None:
                    # Fold the applied correction into the nominal pose: no motion.
                    self._nom_r = self._corr_r @ self._nom_r
                    self._nom_p = self._nom_p + self._corr_p
                    self._target_corr_r = self._target_corr_r @ self._corr_r.T
                    self._target_corr_p = self._target_corr_p - self._corr_p
                    self._corr_r = np.eye(3)
                    self._corr_p = np.zeros(3)
                    self._corr_nonzero = self._corr_pending
            elif kind == 'gap':
                self._gap = True
            elif kind == 'limits':
                self.limits = command[1]
            elif kind == 'welder':
                self._set_welder(command[1])

    def _set_welder(self, outputs: WelderOutputs) -> None:
        handle = self._handle
        if handle is None:
            self._welder_out = outputs
            return
        # a move owns the outputs it switched; switching them all off stops it
        if outputs.arc_on or outputs.gas or outputs.wire_inch or outputs.touch_sense:
            return
        if handle.arc_phase in ('strike', 'weld'):
            handle.arc_fault = (f'arc switched off by command after {handle.move.distance_mm:.1f} '
                                'mm of the pass: motion stopped')
            handle.arc_phase = 'ended'
            handle.move.cancel()
        elif handle.guard_phase is not None:
            handle.arc_fault = 'touch sensing switched off by command: motion stopped'
            handle.guard_phase = None
            handle.move.cancel()
        self._welder_out = outputs

    def _add_correction(self, translation_mm: np.ndarray, rotvec_deg: np.ndarray) -> None:
        if not (np.all(np.isfinite(translation_mm)) and np.all(np.isfinite(rotvec_deg))):
            self._rejected += 1
            self._fault = 'sensor correction with non-finite values refused'
            return
        new_p = self._target_corr_p + translation_mm
        new_r = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix() @ self._target_corr_r
        if (np.linalg.norm(new_p) > self.limits.max_total_correction_mm
                or rotation_angle_deg(new_r) > self.limits.max_total_correction_deg):
            self._rejected += 1
            self._fault = (f'sensor correction refused: the cumulative correction would exceed '
                           f'{self.limits.max_total_correction_mm} mm / '
                           f'{self.limits.max_total_correction_deg} deg')
            return
        self._target_corr_p = new_p
        self._target_corr_r = new_r
        self._corr_pending = True

    def _slewed_correction(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The applied correction one cycle further toward the target: (rotation, mm, pending)."""
        step_mm = self.limits.correction_rate_mm_s * self.cycle_s
        diff = self._target_corr_p - self._corr_p
        distance = float(np.linalg.norm(diff))
        corr_p = self._target_corr_p.copy() if distance <= step_mm else \
            self._corr_p + diff * (step_mm / distance)
        step_deg = self.limits.correction_rate_deg_s * self.cycle_s
        relative = self._target_corr_r @ self._corr_r.T
        angle = rotation_angle_deg(relative)
        if angle <= step_deg:
            corr_r = self._target_corr_r.copy()
        else:
            rotvec = Rotation.from_matrix(relative).as_rotvec()
            corr_r = Rotation.from_rotvec(rotvec * (step_deg / angle)).as_matrix() @ self._corr_r
        return corr_r, corr_p, distance > step_mm or angle > step_deg

    def _initialise(self, measured: tuple[float, ...]) -> None:
        self._cmd_r, self._cmd_p = frame_to_rp(measured)
        self._nom_r, self._nom_p = self._cmd_r.copy(), self._cmd_p.copy()
        self._initialised = True

    def hold_reply(self, ipoc: int) -> bytes:
        """A reply that holds the robot where it is (zero increment / last absolute offset)."""
        if self.mode == 'absolute' and self._last_reply is not None and self._initialised:
            values = list(self._last_values)
        else:
            values = list(self._template)
        self._write_signals(values)
        return self.format.format(tuple(values), ipoc)

    def _write_signals(self, values: list) -> None:
        """The stop signal, the digital outputs and the welder's fields into reply values."""
        if self._stop_index is not None:
            values[self._stop_index] = int(self._stopped)
        if self._dio_index is not None:
            values[self._dio_index] = int(self.digital_outputs)
        if self._welder_index:
            state = (self._welder_out, int(self.digital_outputs))
            if self._welder_values[0] != state:     # encoded once per change, not per cycle
                encoded = self.welder.encode_outputs(state[0], {'DiO': state[1]})
                self._welder_values = (state, [(i, encoded[k]) for i, k in self._welder_index])
            for index, value in self._welder_values[1]:
                values[index] = value

    # --- the prepared-ahead fast path -------------------------------------------

    @property
    def prepared_head(self) -> bytes | None:
        """The reply to the next new datagram, up to ``<IPOC>`` (None: not prepared).

        Valid for a datagram with a new IPOC whose Delay (and RSol) are those of
        the last one: the robot applied our last reply and nothing needs
        re-synchronising. Send ``prepared_head + ipoc + format.tail``, then call
        :meth:`commit`; for any other datagram call :meth:`step`.
        """
        return self._prepared_head

    def prepare(self) -> None:
        """Plan the next cycle ahead of its datagram (right after a reply went out).

        Drains the queued commands and computes the next commanded pose and
        reply, without applying them: :meth:`commit` applies them when the
        datagram comes and the prepared reply was sent, :meth:`step` discards them.
        """
        if not self._initialised or self._last_measured is None:
            self._prepared_head = None
            return
        self._drain(self._last_measured)
        self._prepared = self._plan_cycle()
        self._prepared_head = self.format.format_head(tuple(self._prepared[0]))

    def commit(self, ipoc: int, measured: tuple[float, ...], delay: float | None) -> None:
        """The prepared reply answered the datagram ``ipoc`` (new IPOC, Delay and RSol unchanged).

        Args:
            ipoc: Its IPOC.
            measured: Its RIst (X, Y, Z mm, A, B, C deg).
            delay: Its Delay D, None when not sent.
        """
        self._last_ipoc = ipoc
        self._last_delay = delay
        self._gap = False
        self._cycles += 1
        self._complete_finishing(measured)
        self._apply_cycle(self._prepared, measured)
        self._last_reply = True
        self._prepared = None
        self._prepared_head = None
        self._last_measured = measured
        self._set_snapshot(ipoc, delay, measured)

    def mark_gap(self) -> None:
        """Robot datagrams stopped for longer than the watchdog: re-synchronise on the next one."""
        self._gap = True

    # --- one cycle --------------------------------------------------------------

    def step(self, datagram: Datagram) -> bytes:
        """Process one robot datagram and return the reply (the general path).

        Discards a prepared cycle (see :meth:`prepare`).

        Args:
            datagram: A parsed ``<Rob>`` datagram.

        Returns:
            The ``<Sen>`` reply bytes, IPOC echoed.

        Raises:
            MalformedDatagram: RIst missing or invalid (the caller counts it; no reply).
        """
        measured = datagram.numbers('RIst', CARTESIAN_AXES)
        if measured is None:
            raise MalformedDatagram('<Rob> has no RIst: the bridge needs DEF_RIst in SEND')
        delay = datagram.values.get('Delay.D')
        delay = delay if isinstance(delay, float) else None
        if datagram.ipoc == self._last_ipoc:
            # A repeated IPOC is not a new cycle: answer it, but do not advance.
            self._duplicates += 1
            self._set_snapshot(datagram.ipoc, delay, measured)
            return self.hold_reply(datagram.ipoc)
        self._prepared = None
        self._prepared_head = None
        previous_ipoc = self._last_ipoc
        self._last_ipoc = datagram.ipoc
        rsol = datagram.numbers('RSol', CARTESIAN_AXES)
        if not self._initialised:
            self._initialise(measured)
        else:
            unapplied = 0
            grew = delay is not None and self._last_delay is not None and delay > self._last_delay
            if grew:
                # Late cycles the robot counted, minus its datagrams we never saw (IPOC
                # gap): those are replies we sent that it did not apply.
                lost = max(0, round((datagram.ipoc - previous_ipoc) / self._cycle_ms) - 1) \
                    if previous_ipoc is not None else 0
                unapplied = max(0, int(delay - self._last_delay) - lost)
            if self._gap or grew:
                self._resync(measured, unapplied)
        self._gap = False
        self._last_delay = delay
        if self.welder is not None:
            self._welder_in = self.welder.decode_inputs(datagram.values)
        self._drain(measured)
        self._cycles += 1
        self._complete_finishing(measured)
        if self.mode == 'absolute':
            if rsol is not None and rsol != self._start_key:
                self._start_key = rsol
                self._start_r, self._start_p = frame_to_rp(rsol)
            elif rsol is None and self._start_key is None:
                self._start_key = measured
                self._start_r, self._start_p = frame_to_rp(measured)
        cycle = self._plan_cycle()
        self._apply_cycle(cycle, measured)
        reply = self.format.format(tuple(cycle[0]), datagram.ipoc)
        self._last_reply = reply
        self._last_measured = measured
        self._set_snapshot(datagram.ipoc, delay, measured)
        return reply

    def _plan_cycle(self) -> tuple:
        """The next commanded pose and its reply values from the current state; changes nothing.

        Returns:
            (values, want_r, want_p, nom_r, nom_p, corr_r, corr_p, corr_pending,
            slewed, advance, violation) for :meth:`_apply_cycle`.
        """
        handle = self._handle
        nom_r, nom_p = self._nom_r, self._nom_p
        corr_r, corr_p, corr_pending = self._corr_r, self._corr_p, self._corr_pending
        advance = slewed = False
        violation = None
        if self._stopped:
            want_r, want_p = self._cmd_r, self._cmd_p
        else:
            weave = None
            if handle is not None and not (
                    (handle.arc_phase == 'strike' and not self._welder_in.arc_established)
                    or handle.guard_phase == 'sense'
                    or (handle.guard_phase == 'guard' and self._welder_in.wire_touch)):
                nom_r, nom_p, weave = handle.move.peek()
                advance = True
            if corr_pending:
                corr_r, corr_p, corr_pending = self._slewed_correction()
                slewed = True
            want_r = corr_r @ nom_r if self._corr_nonzero or slewed else nom_r
            want_p = nom_p + corr_p
            if weave is not None:
                want_p = want_p + weave
            violation = step_violation(self.limits, self._cmd_r, self._cmd_p, want_r, want_p)
            if violation is not None:
                want_r, want_p = self._cmd_r, self._cmd_p
                nom_r, nom_p = self._nom_r, self._nom_p
                advance = False
        ref_r, ref_p = (self._start_r, self._start_p) if self.mode == 'absolute' else \
            (self._cmd_r, self._cmd_p)
        if want_r is ref_r:               # orientation held: only the translation to write
            dx, dy, dz = (want_p - ref_p).tolist()
            correction = (dx, dy, dz, 0.0, 0.0, 0.0)
        else:
            correction = correction_between(ref_r, ref_p, want_r, want_p)
        values = list(self._template)
        for index, value in zip(self._korr_index, correction):
            values[index] = value
        self._write_signals(values)
        return (values, want_r, want_p, nom_r, nom_p, corr_r, corr_p, corr_pending, slewed,
                advance, violation)

    def _apply_cycle(self, cycle: tuple, measured: tuple[float, ...]) -> None:
        """Make a planned cycle the current state (its reply has been sent)."""
        (values, want_r, want_p, nom_r, nom_p, corr_r, corr_p, corr_pending, slewed, advance,
         violation) = cycle
        handle = self._handle
        if violation is not None:
            self._fault = f'refused: {violation}'
            self._abort_move(self._fault, measured)
            handle = None
        elif handle is not None and handle.arc_phase is not None:
            handle = self._arc_cycle(handle, advance)
        elif handle is not None and handle.guard_phase is not None:
            handle = self._guard_cycle(handle, advance, measured)
        elif advance and handle is not None:
            self._advance(handle)
        self._nom_r, self._nom_p = nom_r, nom_p
        self._corr_r, self._corr_p, self._corr_pending = corr_r, corr_p, corr_pending
        if slewed:
            self._corr_nonzero = True
        if handle is not None:
            handle.progress = handle.move.progress
            handle.remaining_mm = handle.move.remaining_mm
            handle.current_frame = measured
            if handle.move.done:
                self._finishing = handle     # completed on the next datagram, from measured RIst
                self._handle = None
                if handle.arc_phase == 'weld':
                    handle.arc_phase = 'ended'   # the next reply switches the arc off
                    self._arc_off()
        self._nominal = (self._nom_r, self._nom_p)
        self._cmd_r, self._cmd_p = want_r, want_p
        self._last_values = values

    def _arc_cycle(self, handle: MoveHandle, advance: bool) -> MoveHandle | None:
        """One applied cycle of a move with the arc; returns the handle, None when it failed."""
        if handle.arc_phase == 'strike':
            if not advance:
                handle.arc_cycles += 1
                if handle.arc_cycles >= self._arc_start_cycles:
                    self._abort_move(f'arc not established within {self.arc_start_timeout_s:g} s '
                                     'of arc on: no motion', self._last_measured)
                    return None
                return handle
            handle.arc_phase = 'weld'
            handle.arc_cycles = 0
        elif handle.arc_phase == 'weld':
            if self._welder_in.arc_established:
                handle.arc_cycles = 0
            else:
                handle.arc_cycles += 1
                if handle.arc_cycles >= self._arc_loss_cycles:
                    done_mm = handle.move.distance_mm
                    handle.arc_fault = (f'arc lost after {done_mm:.1f} mm of the pass: '
                                        'motion stopped, arc off')
                    handle.arc_phase = 'ended'
                    self._arc_off()
                    handle.move.cancel()
        if advance:
            self._advance(handle)
        return handle

    def _advance(self, handle: MoveHandle) -> None:
        """The path one cycle on; its first cycle is the move's start."""
        if handle.started_ipoc is None:
            handle.started_ipoc = self._last_ipoc
            handle.started_wall_s = time.time()
        handle.move.advance()

    def _guard_cycle(self, handle: MoveHandle, advance: bool,
                     measured: tuple[float, ...]) -> MoveHandle | None:
        """One applied cycle of a guarded move; returns the handle, None when it touched."""
        if handle.guard_phase == 'sense':
            handle.guard_phase = 'guard'      # the next datagram's input is sensed
            return handle
        if self._welder_in.wire_touch:
            handle.touched = True
            handle.current_frame = measured
            self._handle = None
            self._finish(handle, True, 'touched', measured)
            return None
        if advance:
            self._advance(handle)
        return handle

    def _complete_finishing(self, measured: tuple[float, ...]) -> None:
        if self._finishing is not None:
            self._complete(self._finishing, measured)
            self._finishing = None

    def _resync(self, measured: tuple[float, ...], unapplied: int = 0) -> None:
        """Take RIst as the commanded pose after cycles the robot did not apply."""
        if unapplied:
            if self._handle is None and self._finishing is not None:
                self._handle, self._finishing = self._finishing, None     # not there yet
            if self._handle is not None:
                self._handle.move.rewind(unapplied)
        meas_r, meas_p = frame_to_rp(measured)
        off_mm = float(np.linalg.norm(meas_p - self._cmd_p))
        off_deg = rotation_angle_deg(self._cmd_r.T @ meas_r)
        slack = 1 + unapplied
        if off_mm > _RESYNC_TOLERANCE_MM + slack * self.limits.max_step_translation_mm or \
                off_deg > _RESYNC_TOLERANCE_DEG + slack * self.limits.max_step_rotation_deg:
            # The robot is not where we left it (RSI restarted, moved by hand): start from it.
            self._abort_move(f'robot pose jumped by {off_mm:.3f} mm / {off_deg:.3f} deg '
                             'while the link was down', measured)
            self._nom_r = self._corr_r.T @ meas_r
            self._nom_p = meas_p - self._corr_p
        self._cmd_r, self._cmd_p = meas_r, meas_p
        self._resyncs += 1

    def _complete(self, handle: MoveHandle, measured: tuple[float, ...]) -> None:
        meas_r, meas_p = frame_to_rp(measured)
        handle.position_error_mm = float(np.linalg.norm(meas_p - self._cmd_p))
        handle.orientation_error_deg = rotation_angle_deg(self._cmd_r.T @ meas_r)
        handle.progress = handle.move.progress
        handle.remaining_mm = handle.move.remaining_mm
        handle.current_frame = measured
        if handle.arc_fault:
            self._finish(handle, False, handle.arc_fault, measured)
        elif handle.move.cancelled:
            self._finish(handle, False, 'cancelled', measured)
        else:
            self._finish(handle, True, '', measured)

    @property
    def snapshot(self) -> ControllerSnapshot:
        """State after the last cycle (immutable; built when read, at most once per cycle)."""
        args = self._snapshot_args
        if args is not None:
            self._snapshot_cache = self._snapshot(*args)
            if self._snapshot_args is args:     # not replaced meanwhile by the loop's thread
                self._snapshot_args = None
        return self._snapshot_cache

    def _set_snapshot(self, ipoc: int, delay: float | None, measured: tuple[float, ...]) -> None:
        # Only the arguments now: building the snapshot is left to whoever reads it.
        self._applied_welder_io = (self._welder_out, self._welder_in)
        self._snapshot_args = (ipoc, delay, measured, self._corr_nonzero, self._corr_p,
                               self._corr_r, self._handle is not None or self._finishing is not None,
                               self._stopped, self._fault, self._cycles, self._duplicates,
                               self._resyncs, self._rejected, self._welder_out, self._welder_in)

    @staticmethod
    def _snapshot(ipoc, delay, measured, corr_nonzero, corr_p, corr_r, moving, stopped, fault,
                  cycles, duplicates, resyncs, rejected, welder_out,
                  welder_in) -> ControllerSnapshot:
        if corr_nonzero:
            correction_mm = tuple(corr_p.tolist())
            correction_rotvec_deg = tuple(np.degrees(Rotation.from_matrix(corr_r).as_rotvec()).tolist())
        else:
            correction_mm = correction_rotvec_deg = (0.0, 0.0, 0.0)
        return ControllerSnapshot(
            ipoc=ipoc, robot_delay=int(delay) if delay is not None else 0,
            measured_frame=measured, commanded_frame=None, moving=moving, stopped=stopped,
            correction_mm=correction_mm, correction_rotvec_deg=correction_rotvec_deg,
            fault=fault, cycles=cycles, duplicates=duplicates, resyncs=resyncs,
            rejected_corrections=rejected, welder_outputs=welder_out, welder_inputs=welder_in)
