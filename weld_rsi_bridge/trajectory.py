"""Linear TCP moves for RSI: acceleration-cruise-deceleration profile, orientation slerp, weaving.

The linear controller of the reference paper: the path from the current pose
to the target is a straight line; the distance along it follows a trapezoidal
speed profile (triangular when the move is too short to reach cruise speed),
and the orientation is interpolated with scipy's Slerp on the same normalised
profile, so position and orientation arrive together. The move is sampled at
the RSI cycle up front (vectorised), so that each 4 ms cycle is an array
lookup. Cancelling switches to a deceleration at the move's acceleration from
the current speed.

Weaving is a lateral offset across the travel direction: peak-to-peak
``width_mm``, ``frequency_hz``, pattern ``sine``, ``triangle`` or
``trapezoid`` (a triangle clipped at 2/3 of its amplitude and rescaled: the
torch dwells a third of each period at each edge). Its amplitude follows the
speed profile (v / v_cruise), so it is full during cruise and zero at both
ends: a move with weaving still ends exactly on its target.

Units: mm, deg, mm/s, mm/s^2, s; poses in the robot base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from weld_core.frames import rotation_angle_deg
from weld_rsi_bridge.errors import MoveRejected

WEAVE_PATTERNS = ('sine', 'triangle', 'trapezoid')
_MIN_LENGTH_MM = 1e-9


@dataclass(frozen=True)
class WeaveSpec:
    """Weaving of a move.

    Attributes:
        width_mm: Peak-to-peak lateral amplitude, mm (> 0).
        frequency_hz: Oscillation frequency, Hz (> 0).
        pattern: ``sine``, ``triangle`` or ``trapezoid``.
        axis: Lateral direction in base (3,), or None: perpendicular to the
            travel direction in the base XY plane. A given axis is made
            perpendicular to the travel direction (its component along travel
            is removed).
    """

    width_mm: float
    frequency_hz: float
    pattern: str = 'sine'
    axis: tuple[float, float, float] | None = None


def weave_shape(pattern: str, phase_cycles: np.ndarray) -> np.ndarray:
    """Normalised weave offset in [-1, 1] at the given phase (in periods, 0 = centre, rising).

    Args:
        pattern: ``sine``, ``triangle`` or ``trapezoid``.
        phase_cycles: Phase in periods (frequency x time).

    Raises:
        MoveRejected: Unknown pattern.
    """
    x = 2.0 * np.pi * np.asarray(phase_cycles, dtype=float)
    if pattern == 'sine':
        return np.sin(x)
    triangle = (2.0 / np.pi) * np.arcsin(np.clip(np.sin(x), -1.0, 1.0))
    if pattern == 'triangle':
        return triangle
    if pattern == 'trapezoid':
        return np.clip(1.5 * triangle, -1.0, 1.0)
    raise MoveRejected(f'weave pattern {pattern!r} is not one of {WEAVE_PATTERNS}')


@dataclass(frozen=True)
class SpeedProfile:
    """Distance along a path against time: accelerate, cruise, decelerate.

    Attributes:
        length_mm: Path length, mm (>= 0).
        speed_mm_s: Cruise speed, mm/s (> 0).
        acceleration_mm_s2: Acceleration and deceleration, mm/s^2 (> 0).
    """

    length_mm: float
    speed_mm_s: float
    acceleration_mm_s2: float

    @property
    def peak_speed_mm_s(self) -> float:
        """Highest speed reached: the cruise speed, or less on a short move."""
        return min(self.speed_mm_s, math.sqrt(self.acceleration_mm_s2 * self.length_mm))

    @property
    def duration_s(self) -> float:
        """Time from start to stop, s."""
        v = self.peak_speed_mm_s
        if v <= 0.0:
            return 0.0
        t_acc = v / self.acceleration_mm_s2
        return 2.0 * t_acc + (self.length_mm - v * t_acc) / v

    def sample(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (mm) and speed (mm/s) at the given times (clamped to [0, duration])."""
        t = np.clip(np.asarray(times_s, dtype=float), 0.0, self.duration_s)
        v, a, total = self.peak_speed_mm_s, self.acceleration_mm_s2, self.duration_s
        if v <= 0.0:
            return np.full_like(t, self.length_mm), np.zeros_like(t)
        t_acc = v / a
        d_acc = 0.5 * a * t_acc ** 2
        s = np.where(t < t_acc, 0.5 * a * t ** 2,
                     np.where(t < total - t_acc, d_acc + v * (t - t_acc),
                              self.length_mm - 0.5 * a * (total - t) ** 2))
        speed = np.where(t < t_acc, a * t, np.where(t < total - t_acc, v, a * (total - t)))
        return np.minimum(s, self.length_mm), np.maximum(speed, 0.0)


class LinearMove:
    """A linear move sampled at the RSI cycle.

    Call :meth:`step` once per RSI cycle; it returns the next nominal pose.
    Not thread-safe: one owner (the RSI loop) steps it.
    """

    def __init__(self, start_rotation: np.ndarray, start_position_mm: np.ndarray,
                 target_rotation: np.ndarray, target_position_mm: np.ndarray,
                 speed_mm_s: float, acceleration_mm_s2: float, cycle_s: float,
                 rotation_speed_deg_s: float = 60.0, weave: WeaveSpec | None = None):
        """Plan the move.

        Args:
            start_rotation: Start orientation (3x3, base).
            start_position_mm: Start position (3,), mm, base.
            target_rotation: Target orientation (3x3, base).
            target_position_mm: Target position (3,), mm, base.
            speed_mm_s: Cruise speed of the TCP, mm/s.
            acceleration_mm_s2: Acceleration and deceleration, mm/s^2.
            cycle_s: RSI cycle, s (0.004 or 0.012).
            rotation_speed_deg_s: Highest orientation speed; a move that turns
                more than this allows is slowed down as a whole.
            weave: Optional weaving.

        Raises:
            MoveRejected: Non-positive speed/acceleration, or a weave that cannot be made.
        """
        if not (speed_mm_s > 0 and math.isfinite(speed_mm_s)):
            raise MoveRejected(f'speed {speed_mm_s} mm/s must be > 0')
        if not (acceleration_mm_s2 > 0 and math.isfinite(acceleration_mm_s2)):
            raise MoveRejected(f'acceleration {acceleration_mm_s2} mm/s^2 must be > 0')
        self.cycle_s = float(cycle_s)
        self.start_position_mm = np.asarray(start_position_mm, dtype=float).copy()
        self.target_position_mm = np.asarray(target_position_mm, dtype=float).copy()
        self.start_rotation = np.asarray(start_rotation, dtype=float).copy()
        self.target_rotation = np.asarray(target_rotation, dtype=float).copy()
        delta = self.target_position_mm - self.start_position_mm
        self.length_mm = float(np.linalg.norm(delta))
        self.angle_deg = rotation_angle_deg(self.start_rotation.T @ self.target_rotation)
        # One normalised parameter drives both: the longer of the two (in time) sets the pace.
        self.path_length_mm = max(self.length_mm, self.angle_deg * speed_mm_s / rotation_speed_deg_s)
        self.speed_mm_s = float(speed_mm_s)
        self.acceleration_mm_s2 = float(acceleration_mm_s2)
        self.weave = weave
        self._direction = delta / self.length_mm if self.length_mm > _MIN_LENGTH_MM else np.zeros(3)
        self._weave_axis = self._lateral_axis(weave) if weave is not None else None
        self._slerp = Slerp([0.0, 1.0], Rotation.from_matrix(
            np.stack([self.start_rotation, self.target_rotation])))
        self._index = 0
        self.cancelled = False
        profile = SpeedProfile(self.path_length_mm, speed_mm_s, acceleration_mm_s2)
        self.peak_speed = profile.peak_speed_mm_s
        self._plan(profile, 0.0, 0.0)

    def _lateral_axis(self, weave: WeaveSpec) -> np.ndarray:
        if not (weave.width_mm > 0 and weave.frequency_hz > 0):
            raise MoveRejected(f'weave width {weave.width_mm} mm and frequency '
                               f'{weave.frequency_hz} Hz must both be > 0')
        weave_shape(weave.pattern, np.zeros(1))      # validates the pattern
        if self.length_mm <= _MIN_LENGTH_MM:
            raise MoveRejected('weaving needs a move with a travel direction (start == target)')
        if weave.axis is None or np.linalg.norm(weave.axis) < 1e-9:
            axis = np.cross([0.0, 0.0, 1.0], self._direction)
            if np.linalg.norm(axis) < 1e-6:
                raise MoveRejected('travel is vertical: give a weave axis (no default lateral '
                                   'direction in the base XY plane)')
        else:
            axis = np.asarray(weave.axis, dtype=float)
            axis = axis - np.dot(axis, self._direction) * self._direction
            if np.linalg.norm(axis) < 1e-6:
                raise MoveRejected('the weave axis is parallel to the travel direction')
        return axis / np.linalg.norm(axis)

    def _plan(self, profile: SpeedProfile, s0_mm: float, t0_s: float) -> None:
        """Sample ``s0 + profile`` from the current index on (profile offsets in distance)."""
        n = max(1, math.ceil(profile.duration_s / self.cycle_s - 1e-9))
        t = np.arange(1, n + 1) * self.cycle_s
        s, v = profile.sample(t)
        self._set_samples(s0_mm + s, v, t0_s + t)

    def _set_samples(self, s: np.ndarray, v: np.ndarray, t: np.ndarray) -> None:
        """Precompute every cycle's pose (vectorised Slerp): a cycle is then a lookup."""
        self._s, self._v, self._t = s, v, t
        if self.path_length_mm <= _MIN_LENGTH_MM:
            f = np.ones_like(s)
        else:
            f = np.minimum(1.0, s / self.path_length_mm)
        self._positions = self.start_position_mm + f[:, None] * (
            self.target_position_mm - self.start_position_mm)
        if self.angle_deg > 0:
            self._rotations = self._slerp(f).as_matrix()
        else:
            self._rotations = np.broadcast_to(self.start_rotation, (len(s), 3, 3))
        end = f >= 1.0
        self._positions[end] = self.target_position_mm
        if self.angle_deg > 0:
            self._rotations[end] = self.target_rotation
        if self._weave_axis is not None and self.peak_speed > 0:
            shape = weave_shape(self.weave.pattern, self.weave.frequency_hz * t)
            amplitude = 0.5 * self.weave.width_mm * (v / self.peak_speed) * shape
            self._offsets = amplitude[:, None] * self._weave_axis
        else:
            self._offsets = None
        self._index = 0

    def _stop_profile(self, s0_mm: float, v0_mm_s: float) -> tuple[np.ndarray, np.ndarray, int]:
        a = self.acceleration_mm_s2
        n = max(1, math.ceil(v0_mm_s / a / self.cycle_s - 1e-9))
        t = np.minimum(np.arange(1, n + 1) * self.cycle_s, v0_mm_s / a)
        s = np.minimum(s0_mm + v0_mm_s * t - 0.5 * a * t ** 2, self.path_length_mm)
        return s, np.maximum(v0_mm_s - a * t, 0.0), n

    @property
    def done(self) -> bool:
        """True when the last sample has been stepped."""
        return self._index >= len(self._s)

    @property
    def distance_mm(self) -> float:
        """Normalised-path distance covered so far, mm."""
        return float(self._s[self._index - 1]) if self._index > 0 else 0.0

    @property
    def speed_now_mm_s(self) -> float:
        """Path speed at the last step, mm/s."""
        return float(self._v[self._index - 1]) if self._index > 0 else 0.0

    @property
    def progress(self) -> float:
        """Fraction of the path covered, 0..1."""
        if self.path_length_mm <= _MIN_LENGTH_MM:
            return 1.0 if self.done else 0.0
        return min(1.0, self.distance_mm / self.path_length_mm)

    @property
    def remaining_mm(self) -> float:
        """Remaining straight-line distance to the target position, mm."""
        return self.length_mm * (1.0 - self.progress)

    def rewind(self, cycles: int) -> int:
        """Step back ``cycles`` samples (cycles the robot did not apply); returns how many.

        The path waits for the robot instead of jumping ahead after late replies.
        """
        n = max(0, min(int(cycles), self._index))
        self._index -= n
        return n

    def cancel(self) -> None:
        """Decelerate to a stop from the current speed at the move's acceleration."""
        if self.cancelled or self.done:
            self.cancelled = True
            return
        self.cancelled = True
        s, v, _ = self._stop_profile(self.distance_mm, self.speed_now_mm_s)
        t0 = float(self._t[self._index - 1]) if self._index > 0 else 0.0
        self._set_samples(s, v, t0 + np.arange(1, len(s) + 1) * self.cycle_s)

    def pose_at_distance(self, s_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (rotation, position mm) at path distance ``s_mm`` (no weave)."""
        f = 1.0 if self.path_length_mm <= _MIN_LENGTH_MM else min(1.0, s_mm / self.path_length_mm)
        if f >= 1.0:
            return self.target_rotation, self.target_position_mm
        rotation = self._slerp([f]).as_matrix()[0] if self.angle_deg > 0 else self.start_rotation
        return rotation, self.start_position_mm + f * (self.target_position_mm - self.start_position_mm)

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Advance one RSI cycle.

        Returns:
            (rotation 3x3, nominal position mm, weave offset mm or None) in base;
            the commanded position is nominal + weave (+ sensor corrections).
        """
        if self.done:
            rotation, position = self.pose_at_distance(self.distance_mm)
            return rotation, position, None
        i = self._index
        self._index += 1
        offset = None if self._offsets is None else self._offsets[i]
        return self._rotations[i], self._positions[i], offset
