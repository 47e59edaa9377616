"""Linear TCP moves for RSI: acceleration-cruise-deceleration profile, orientation slerp, weaving.

The linear controller of the reference paper: the path from the current pose
to the target is a straight line; the distance along it follows a trapezoidal
speed profile (triangular when the move is too short to reach cruise speed),
and the orientation is interpolated by slerp (closed form, Rodrigues) on the
same normalised profile, so position and orientation arrive together. The move
is sampled at the RSI cycle in vectorised chunks of a second as it runs, so
that planning is cheap for any length and each 4 ms cycle is an array lookup.
Cancelling switches to a deceleration at the move's acceleration from the
current speed.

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
from scipy.spatial.transform import Rotation

from weld_rsi_bridge.errors import MoveRejected

WEAVE_PATTERNS = ('sine', 'triangle', 'trapezoid')
_MIN_LENGTH_MM = 1e-9
# Poses computed at a time (1 s at 4 ms): a chunk costs ~0.1 ms, a cycle a lookup.
CHUNK_CYCLES = 256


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

    Call :meth:`step` once per RSI cycle (or :meth:`peek` then :meth:`advance`);
    it returns the next nominal pose. Poses are computed in chunks of
    :data:`CHUNK_CYCLES` cycles as the move reaches them (vectorised), so
    planning costs the same for any length and a cycle is an array lookup.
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
        relative = Rotation.from_matrix(self.start_rotation.T @ self.target_rotation).as_rotvec()
        self.angle_deg = math.degrees(float(np.linalg.norm(relative)))
        # Slerp between two orientations: start @ exp(f * log(start^T target)), in closed form.
        self._turn_axis = relative / np.linalg.norm(relative) if self.angle_deg > 0 else np.zeros(3)
        # One normalised parameter drives both: the longer of the two (in time) sets the pace.
        self.path_length_mm = max(self.length_mm, self.angle_deg * speed_mm_s / rotation_speed_deg_s)
        self.speed_mm_s = float(speed_mm_s)
        self.acceleration_mm_s2 = float(acceleration_mm_s2)
        self.weave = weave
        self._direction = delta / self.length_mm if self.length_mm > _MIN_LENGTH_MM else np.zeros(3)
        self._weave_axis = self._lateral_axis(weave) if weave is not None else None
        self.cancelled = False
        profile = SpeedProfile(self.path_length_mm, speed_mm_s, acceleration_mm_s2)
        self.peak_speed = profile.peak_speed_mm_s
        # The current segment: the planned profile, or after cancel() a deceleration.
        self._profile = profile
        self._stop: tuple[float, float] | None = None     # (s0 mm, v0 mm/s) of a deceleration
        self._s0 = 0.0
        self._t0 = 0.0
        self._n = max(1, math.ceil(profile.duration_s / self.cycle_s - 1e-9))
        self._index = 0
        self._chunk = (0, 0)                               # [first, end) cycle indices held
        self._cs = self._cv = self._ct = self._cpos = self._crot = self._coff = None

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

    # --- sampling -----------------------------------------------------------------

    def _sample_sv(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance (mm), speed (mm/s) and time since the move started (s) of cycle indices."""
        t = (indices + 1) * self.cycle_s
        if self._stop is None:
            s, v = self._profile.sample(t)
        else:
            s0, v0 = self._stop
            a = self.acceleration_mm_s2
            t = np.minimum(t, v0 / a)
            s = np.minimum(s0 + v0 * t - 0.5 * a * t ** 2, self.path_length_mm)
            v = np.maximum(v0 - a * t, 0.0)
        return self._s0 + s if self._stop is None else s, v, self._t0 + (indices + 1) * self.cycle_s

    def _rotations_at(self, f: np.ndarray) -> np.ndarray:
        """Slerp from start to target at fractions ``f`` (Rodrigues, vectorised): (n, 3, 3)."""
        if self.angle_deg <= 0:
            return np.broadcast_to(self.start_rotation, (len(f), 3, 3))
        theta = np.radians(self.angle_deg) * f
        k = self._turn_axis
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        turn = (np.eye(3) + np.sin(theta)[:, None, None] * kx
                + (1.0 - np.cos(theta))[:, None, None] * (kx @ kx))
        return self.start_rotation @ turn

    def _load(self, index: int) -> None:
        """Compute the chunk of poses that starts at ``index``."""
        end = min(self._n, index + CHUNK_CYCLES)
        indices = np.arange(index, end)
        s, v, t = self._sample_sv(indices)
        f = np.ones_like(s) if self.path_length_mm <= _MIN_LENGTH_MM else \
            np.minimum(1.0, s / self.path_length_mm)
        positions = self.start_position_mm + f[:, None] * (
            self.target_position_mm - self.start_position_mm)
        at_end = f >= 1.0
        positions[at_end] = self.target_position_mm
        if self.angle_deg > 0:
            rotations = np.array(self._rotations_at(f))
            rotations[at_end] = self.target_rotation
        else:
            rotations = None     # constant: peek() hands out start_rotation itself
        if self._weave_axis is not None and self.peak_speed > 0:
            shape = weave_shape(self.weave.pattern, self.weave.frequency_hz * t)
            amplitude = 0.5 * self.weave.width_mm * (v / self.peak_speed) * shape
            self._coff = amplitude[:, None] * self._weave_axis
        else:
            self._coff = None
        self._cs, self._cv, self._ct = s, v, t
        self._cpos, self._crot = positions, rotations
        self._chunk = (index, end)

    def _local(self, index: int) -> int:
        first, end = self._chunk
        if not first <= index < end:
            self._load(index)
            first = index
        return index - first

    @property
    def done(self) -> bool:
        """True when the last sample has been stepped."""
        return self._index >= self._n

    @property
    def distance_mm(self) -> float:
        """Normalised-path distance covered so far, mm."""
        if self._index <= 0:
            return self._s0 if self._stop is None else self._stop[0]
        return float(self._cs[self._local(self._index - 1)])

    @property
    def speed_now_mm_s(self) -> float:
        """Path speed at the last step, mm/s."""
        if self._index <= 0:
            return 0.0 if self._stop is None else self._stop[1]
        return float(self._cv[self._local(self._index - 1)])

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
        s0, v0 = self.distance_mm, self.speed_now_mm_s
        t0 = float(self._ct[self._local(self._index - 1)]) if self._index > 0 else self._t0
        self._stop = (s0, v0)
        self._t0 = t0
        self._n = max(1, math.ceil(v0 / self.acceleration_mm_s2 / self.cycle_s - 1e-9))
        self._index = 0
        self._chunk = (0, 0)

    def pose_at_distance(self, s_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (rotation, position mm) at path distance ``s_mm`` (no weave)."""
        f = 1.0 if self.path_length_mm <= _MIN_LENGTH_MM else min(1.0, s_mm / self.path_length_mm)
        if f >= 1.0:
            return self.target_rotation, self.target_position_mm
        rotation = np.array(self._rotations_at(np.array([f]))[0]) if self.angle_deg > 0 else \
            self.start_rotation
        return rotation, self.start_position_mm + f * (self.target_position_mm - self.start_position_mm)

    def peek(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The pose of the next cycle without advancing (see :meth:`step`)."""
        if self.done:
            rotation, position = self.pose_at_distance(self.distance_mm)
            return rotation, position, None
        i = self._local(self._index)
        rotation = self.start_rotation if self._crot is None else self._crot[i]
        return rotation, self._cpos[i], None if self._coff is None else self._coff[i]

    def advance(self) -> None:
        """Move on one cycle (after :meth:`peek`)."""
        if not self.done:
            self._index += 1

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Advance one RSI cycle.

        Returns:
            (rotation 3x3, nominal position mm, weave offset mm or None) in base;
            the commanded position is nominal + weave (+ sensor corrections).
        """
        pose = self.peek()
        self.advance()
        return pose
