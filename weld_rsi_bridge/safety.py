"""Safety limits of the RSI bridge: what a move may ask for, what one cycle may do, and a watchdog.

Checked in two places: a move is refused before any motion when its target,
speed, acceleration or weave is out of limits (:func:`check_move`), and every
cycle the commanded step is checked against the per-cycle translation and
rotation limits and the workspace box (:func:`step_violation`); a violation
holds the robot and faults the move. The controller's own POSCORR limits
stay in force on top (and the simulated controller enforces its own).

Units: mm, deg, mm/s, mm/s^2, Hz, s; base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_rsi_bridge.errors import MoveRejected
from weld_rsi_bridge.trajectory import LinearMove


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the bridge.

    Attributes:
        max_step_translation_mm: Largest commanded translation in one cycle, mm.
        max_step_rotation_deg: Largest commanded rotation in one cycle, deg.
        workspace_min_mm: Lower corner of the allowed TCP box in base, mm.
        workspace_max_mm: Upper corner of the allowed TCP box in base, mm.
        max_speed_mm_s: Highest move speed accepted, mm/s.
        max_acceleration_mm_s2: Highest move acceleration accepted, mm/s^2.
        max_weave_width_mm: Widest weave accepted (peak to peak), mm.
        max_weave_frequency_hz: Fastest weave accepted, Hz.
        correction_rate_mm_s: Rate at which a sensor correction is applied, mm/s.
        correction_rate_deg_s: Rate at which a rotational sensor correction is applied, deg/s.
        max_total_correction_mm: Largest cumulative sensor correction, mm.
        max_total_correction_deg: Largest cumulative rotational sensor correction, deg.
    """

    max_step_translation_mm: float = 1.0
    max_step_rotation_deg: float = 0.5
    workspace_min_mm: tuple[float, float, float] = (-600.0, -600.0, -100.0)
    workspace_max_mm: tuple[float, float, float] = (600.0, 600.0, 700.0)
    max_speed_mm_s: float = 250.0
    max_acceleration_mm_s2: float = 2000.0
    max_weave_width_mm: float = 20.0
    max_weave_frequency_hz: float = 10.0
    correction_rate_mm_s: float = 20.0
    correction_rate_deg_s: float = 10.0
    max_total_correction_mm: float = 50.0
    max_total_correction_deg: float = 15.0

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min_mm, float), np.asarray(self.workspace_max_mm, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise MoveRejected(f'workspace box {self.workspace_min_mm}..{self.workspace_max_mm} '
                               'needs min < max on every axis')

    def in_workspace(self, position_mm: np.ndarray) -> bool:
        """True if the position (mm, base) is inside the workspace box."""
        p = np.asarray(position_mm, dtype=float)
        return bool(np.all(p >= self.workspace_min_mm) and np.all(p <= self.workspace_max_mm))


def check_move(limits: SafetyLimits, move: LinearMove) -> None:
    """Refuse a planned move that breaks a limit (before any motion).

    Args:
        limits: The limits.
        move: The planned move (start, target, speed, acceleration, weave).

    Raises:
        MoveRejected: With the limit broken and the values.
    """
    if move.speed_mm_s > limits.max_speed_mm_s:
        raise MoveRejected(f'speed {move.speed_mm_s:.1f} mm/s exceeds the limit '
                           f'{limits.max_speed_mm_s:.1f} mm/s')
    if move.acceleration_mm_s2 > limits.max_acceleration_mm_s2:
        raise MoveRejected(f'acceleration {move.acceleration_mm_s2:.1f} mm/s^2 exceeds the limit '
                           f'{limits.max_acceleration_mm_s2:.1f} mm/s^2')
    if not limits.in_workspace(move.target_position_mm):
        raise MoveRejected(f'target {np.round(move.target_position_mm, 3).tolist()} mm is outside '
                           f'the workspace box {list(limits.workspace_min_mm)}..'
                           f'{list(limits.workspace_max_mm)} mm')
    # Per-cycle step of the profile itself (the weave adds at most pi*w*f).
    weave_speed = 0.0
    if move.weave is not None:
        if move.weave.width_mm > limits.max_weave_width_mm:
            raise MoveRejected(f'weave width {move.weave.width_mm:.2f} mm exceeds the limit '
                               f'{limits.max_weave_width_mm:.2f} mm')
        if move.weave.frequency_hz > limits.max_weave_frequency_hz:
            raise MoveRejected(f'weave frequency {move.weave.frequency_hz:.2f} Hz exceeds the limit '
                               f'{limits.max_weave_frequency_hz:.2f} Hz')
        half = 0.5 * move.weave.width_mm * move._weave_axis
        for end in (move.start_position_mm, move.target_position_mm):
            for sign in (-1.0, 1.0):
                if not limits.in_workspace(end + sign * half):
                    raise MoveRejected('the weave leaves the workspace box near '
                                       f'{np.round(end, 1).tolist()} mm')
        weave_speed = math.pi * move.weave.width_mm * move.weave.frequency_hz * \
            (2.0 if move.weave.pattern != 'sine' else 1.0)
    step = (move.speed_mm_s + weave_speed) * move.cycle_s
    if step > limits.max_step_translation_mm:
        raise MoveRejected(f'speed {move.speed_mm_s:.1f} mm/s (+ weave) needs {step:.3f} mm per '
                           f'cycle, above the per-cycle limit {limits.max_step_translation_mm:.3f} mm')


def step_violation(limits: SafetyLimits, from_rotation: np.ndarray, from_position_mm: np.ndarray,
                   to_rotation: np.ndarray, to_position_mm: np.ndarray) -> str | None:
    """Check one commanded cycle step (runs every RSI cycle: plain float arithmetic).

    Args:
        limits: The limits.
        from_rotation: Previously commanded orientation (base).
        from_position_mm: Previously commanded position, mm.
        to_rotation: Orientation to command now.
        to_position_mm: Position to command now, mm.

    Returns:
        None when the step is allowed, else the reason.
    """
    x, y, z = to_position_mm.tolist()
    lo, hi = limits.workspace_min_mm, limits.workspace_max_mm
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
        return f'commanded position {[round(x, 3), round(y, 3), round(z, 3)]} mm leaves the workspace box'
    fx, fy, fz = from_position_mm.tolist()
    translation = math.sqrt((x - fx) ** 2 + (y - fy) ** 2 + (z - fz) ** 2)
    if translation > limits.max_step_translation_mm:
        return (f'step of {translation:.4f} mm in one cycle exceeds the limit '
                f'{limits.max_step_translation_mm:.4f} mm')
    if to_rotation is from_rotation:
        return None                       # orientation held (the common cycle)
    # Geodesic angle as rotation_angle_deg(from.T @ to): trace(from.T @ to) = sum(from * to).
    cos_angle = (float(np.vdot(from_rotation, to_rotation)) - 1.0) * 0.5
    rotation = math.degrees(math.acos(max(-1.0, min(1.0, cos_angle))))
    if rotation > limits.max_step_rotation_deg:
        return (f'rotation of {rotation:.4f} deg in one cycle exceeds the limit '
                f'{limits.max_step_rotation_deg:.4f} deg')
    return None


class Watchdog:
    """Time since the last event against a timeout (monotonic seconds given by the caller)."""

    def __init__(self, timeout_s: float):
        """Args: timeout_s: Time without an event after which :meth:`expired` is True, s."""
        self.timeout_s = float(timeout_s)
        self.last_s: float | None = None

    def feed(self, now_s: float) -> None:
        """Record an event at ``now_s``."""
        self.last_s = now_s

    def expired(self, now_s: float) -> bool:
        """True if an event was seen once and none since ``timeout_s``."""
        return self.last_s is not None and now_s - self.last_s > self.timeout_s

    def silence_s(self, now_s: float) -> float:
        """Seconds since the last event (inf before the first)."""
        return math.inf if self.last_s is None else now_s - self.last_s
