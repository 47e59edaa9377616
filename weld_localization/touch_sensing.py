"""Touch sensing with the welding wire (the paper's Algorithm 1) as a pure state machine.

The search works in the joint frame {W} relative to the start pose (the torch
above the marker origin): ``x_mm`` across the seam along X of {W} and ``z_mm``
along Z of {W} (the plate normal), both 0 at the start. The torch orientation
never changes. The loop:

1. step the wire down by ``step_down_mm`` until the touch input closes (as the
   paper writes it: the touch is read after each step, so the wire may be
   pushed up to a step into the plate and the touch height is quantised to a
   step), or, guarded (``TouchSearch(guarded=True)``), move down by up to
   ``max_descent_mm`` in one move that the robot's RSI loop stops in the cycle
   the touch input rises, the touch height then being the TCP of that cycle;
2. record the touched Z, retract by ``retract_mm`` (never drag the wire), move
   ``lateral_step_mm`` further in -X of {W} and probe again;
3. stop when two consecutive touches differ by more than the threshold
   (``threshold_tilted_mm`` if the plate's KUKA B in base exceeds
   ``tilt_limit_deg`` in magnitude, else ``threshold_mm``): the wire has dropped
   into the groove. A final retract lifts the wire off the groove.

Exceeding ``max_descent_mm`` in one probe, ``max_lateral_mm`` in total or
``max_touches`` ends the search with :class:`TouchSensingError`-style failure
(``status == 'failed'`` and a message).

The driver (a node, a test or the simulation) loops::

    search = TouchSearch(params, plate_b_deg)
    search.start(touching_now)
    while (move := search.next_move()) is not None:
        ...move the TCP to (move.x_mm, move.z_mm) in {W}...
        search.report(touching, measured_x_mm, measured_z_mm)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum
from typing import Any

from weld_core.config import dataclass_from_dict
from weld_core.errors import ConfigError

# a guarded probe that touched within this of where it began never left the work
_STILL_MM = 0.01


@dataclass(frozen=True)
class TouchSensingParameters:
    """Parameters of Algorithm 1 (paper defaults).

    Attributes:
        step_down_mm: Descent per probe step along -Z of {W}, mm.
        lateral_step_mm: Lateral move along -X of {W} after each touch, mm.
        retract_mm: Lift along +Z of {W} after a touch, before moving sideways, mm.
        threshold_mm: Touch-height difference that means "in the groove", mm.
        threshold_tilted_mm: The same for a plate tilted by more than ``tilt_limit_deg``, mm.
        tilt_limit_deg: |B| of the plate above which the tilted threshold applies, deg.
        max_descent_mm: Maximum descent of one probe below where it started, mm.
        max_lateral_mm: Maximum total lateral travel, mm.
        max_touches: Maximum number of touches before giving up.
        final_retract_mm: Lift after the groove is found, mm (0: leave the wire there).
    """

    step_down_mm: float = 3.0
    lateral_step_mm: float = 5.0
    retract_mm: float = 10.0
    threshold_mm: float = 2.0
    threshold_tilted_mm: float = 4.0
    tilt_limit_deg: float = 5.0
    max_descent_mm: float = 40.0
    max_lateral_mm: float = 60.0
    max_touches: int = 20
    final_retract_mm: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f'{f.name}={value!r} must be finite')
        positive = ('step_down_mm', 'lateral_step_mm', 'retract_mm', 'threshold_mm',
                    'threshold_tilted_mm', 'max_descent_mm', 'max_lateral_mm')
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ConfigError(f'{name}={getattr(self, name)!r} must be > 0')
        if self.retract_mm <= self.step_down_mm:
            raise ConfigError(f'retract_mm={self.retract_mm!r} must exceed step_down_mm='
                              f'{self.step_down_mm!r}, or the wire drags on the next move')
        if not 0.0 <= self.tilt_limit_deg < 90.0:
            raise ConfigError(f'tilt_limit_deg={self.tilt_limit_deg!r} must be in [0, 90)')
        if self.max_touches < 2:
            raise ConfigError(f'max_touches={self.max_touches!r} must be >= 2')
        if self.final_retract_mm < 0.0:
            raise ConfigError(f'final_retract_mm={self.final_retract_mm!r} must be >= 0')

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TouchSensingParameters:
        """Build from a dict of field names.

        Raises:
            ConfigError: An unknown key or an invalid value.
        """
        return dataclass_from_dict(cls, values, 'touch sensing')

    def threshold_for(self, plate_b_deg: float) -> float:
        """The touch-difference threshold for a plate with KUKA B (in base), mm."""
        return self.threshold_tilted_mm if abs(plate_b_deg) > self.tilt_limit_deg \
            else self.threshold_mm


class MoveKind(str, Enum):
    """Why the search asks for a move."""

    PROBE = 'probe'
    RETRACT = 'retract'
    LATERAL = 'lateral'
    FINAL_RETRACT = 'final_retract'


@dataclass(frozen=True)
class TouchMove:
    """One move the search asks for: a target in {W} relative to the start pose.

    Attributes:
        kind: Why the move is made.
        x_mm: Target along X of {W} from the start, mm.
        z_mm: Target along Z of {W} from the start, mm.
    """

    kind: MoveKind
    x_mm: float
    z_mm: float


class TouchSearch:
    """Algorithm 1 as a state machine; see the module docstring for the driving loop.

    Attributes:
        status: ``'idle'``, ``'running'``, ``'found'`` or ``'failed'``.
        message: Why it ended.
        touches_mm: ``(x_mm, z_mm)`` of every touch, {W} relative to the start.
    """

    def __init__(self, parameters: TouchSensingParameters = TouchSensingParameters(),
                 plate_b_deg: float = 0.0, guarded: bool = False) -> None:
        """Create a search.

        Args:
            parameters: Step sizes, thresholds and limits.
            plate_b_deg: KUKA B of the joint frame {W} in base, deg (selects the threshold).
            guarded: Each probe is one guarded move down by ``max_descent_mm``
                (stopped at the touch by the robot), not steps of ``step_down_mm``.
        """
        self.parameters = parameters
        self.guarded = bool(guarded)
        self._probe_mm = parameters.max_descent_mm if guarded else parameters.step_down_mm
        self.threshold_mm = parameters.threshold_for(plate_b_deg)
        self.status = 'idle'
        self.message = ''
        self.touches_mm: list[tuple[float, float]] = []
        self._pending: TouchMove | None = None
        self._x_mm = 0.0
        self._z_mm = 0.0
        self._probe_top_mm = 0.0

    # --- results --------------------------------------------------------------

    @property
    def touched_z_mm(self) -> list[float]:
        """Z of every touch in {W} relative to the start, mm."""
        return [z for _, z in self.touches_mm]

    @property
    def groove_point_mm(self) -> tuple[float, float] | None:
        """``(x_mm, z_mm)`` of the touch in the groove (the deeper of the last two), or None."""
        if self.status != 'found':
            return None
        return min(self.touches_mm[-2:], key=lambda p: p[1])

    # --- driving --------------------------------------------------------------

    def start(self, touching: bool) -> None:
        """Begin the search at the start pose.

        Args:
            touching: The touch input at the start pose; touching there is a failure
                (the wire is already on the plate, or the input is stuck).
        """
        if self.status != 'idle':
            raise RuntimeError('start() called twice')
        if touching:
            self._fail('the wire already touches at the start pose (too low, or the touch '
                       'input is stuck closed)')
            return
        self.status = 'running'
        self._pending = TouchMove(MoveKind.PROBE, 0.0, -self._probe_mm)

    def next_move(self) -> TouchMove | None:
        """The next move to make, or None once the search has ended."""
        return self._pending if self.status == 'running' else None

    def report(self, touching: bool, x_mm: float | None = None,
               z_mm: float | None = None) -> None:
        """Report the end of the move asked for by :meth:`next_move`.

        Args:
            touching: The welder's touch input after the move.
            x_mm: Measured TCP X in {W} relative to the start, mm (default: the target).
            z_mm: Measured TCP Z in {W} relative to the start, mm (default: the target).
        """
        move = self._pending
        if self.status != 'running' or move is None:
            raise RuntimeError(f'report() with no move pending (status {self.status})')
        self._x_mm = move.x_mm if x_mm is None else float(x_mm)
        self._z_mm = move.z_mm if z_mm is None else float(z_mm)
        p = self.parameters
        if move.kind is MoveKind.FINAL_RETRACT:
            if touching:
                self._fail('the wire still touches after the final retract')
                return
            self.status = 'found'
            self.message = (f'groove found after {len(self.touches_mm)} touches: touch heights '
                            f'differ by more than {self.threshold_mm:g} mm')
            self._pending = None
            return
        if move.kind in (MoveKind.RETRACT, MoveKind.LATERAL):
            if touching:
                self._fail(f'the wire still touches after the {move.kind.value} move '
                           f'(stuck or dragging)')
                return
            if move.kind is MoveKind.RETRACT:
                next_x = -p.lateral_step_mm * len(self.touches_mm)
                if abs(next_x) > p.max_lateral_mm + 1e-9:
                    self._fail(f'no groove within the maximum lateral travel of '
                               f'{p.max_lateral_mm:g} mm ({len(self.touches_mm)} touches)')
                    return
                self._pending = TouchMove(MoveKind.LATERAL, next_x, self._z_mm)
            else:
                self._probe_top_mm = self._z_mm
                self._pending = TouchMove(MoveKind.PROBE, self._x_mm,
                                          self._z_mm - self._probe_mm)
            return
        # a probe step
        descent = self._probe_top_mm - self._z_mm
        if not touching:
            if self.guarded or descent + p.step_down_mm > p.max_descent_mm + 1e-9:
                self._fail(f'no touch within the maximum descent of {p.max_descent_mm:g} mm '
                           f'at x = {self._x_mm:.1f} mm of the joint frame')
                return
            self._pending = TouchMove(MoveKind.PROBE, self._x_mm, self._z_mm - p.step_down_mm)
            return
        if self.guarded and descent < _STILL_MM:
            self._fail('the wire touched where the probe began (it rests on the work, or the '
                       'touch input is stuck closed)')
            return
        self.touches_mm.append((self._x_mm, self._z_mm))
        if len(self.touches_mm) > 1:
            step_mm = abs(self.touches_mm[-1][1] - self.touches_mm[-2][1])
            if step_mm > self.threshold_mm:
                lift = p.final_retract_mm
                if lift > 0.0:
                    self._pending = TouchMove(MoveKind.FINAL_RETRACT, self._x_mm,
                                              self._z_mm + lift)
                else:
                    self.status = 'found'
                    self.message = (f'groove found after {len(self.touches_mm)} touches')
                    self._pending = None
                return
        if len(self.touches_mm) >= p.max_touches:
            self._fail(f'no groove after {p.max_touches} touches')
            return
        self._pending = TouchMove(MoveKind.RETRACT, self._x_mm, self._z_mm + p.retract_mm)

    def _fail(self, message: str) -> None:
        self.status = 'failed'
        self.message = message
        self._pending = None
