"""Stamped poses of a moving frame (the robot's TCP), and the pose at any stamp between them.

One buffer serves every node that tags a measurement with the robot pose at
its stamp: the laser profiler (profiles), the QR localiser (images) and the
simulated profiler (profiles rendered at exact sim-time instants).
"""

from __future__ import annotations

import bisect
import math

from weld_core.errors import WeldError
from weld_core.frames import Pose, slerp_quaternion


class PoseInterpolationError(WeldError, ValueError):
    """No pose is known at a stamp (empty buffer, or the stamp is outside its span)."""


class PoseBuffer:
    """Poses by stamp, interpolated linearly (position) and by slerp (rotation).

    Args:
        max_extrapolation_s: A stamp this far outside the buffered span takes
            the nearest pose (the frame is taken as standing there); further
            out it is an error, s.
        capacity: Poses kept, the oldest dropped first (None: all).
    """

    def __init__(self, max_extrapolation_s: float = 0.02, capacity: int | None = None) -> None:
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.capacity = None if capacity is None else int(capacity)
        self._stamps: list[float] = []
        self._poses: list[Pose] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_s: float, pose: Pose) -> None:
        """Record a pose at a stamp, s (out-of-order stamps are sorted in)."""
        stamp_s = float(stamp_s)
        if self._stamps and stamp_s < self._stamps[-1]:
            index = bisect.bisect_right(self._stamps, stamp_s)
            self._stamps.insert(index, stamp_s)
            self._poses.insert(index, pose)
        else:
            self._stamps.append(stamp_s)
            self._poses.append(pose)
        if self.capacity is not None and len(self._stamps) > self.capacity:
            del self._stamps[:len(self._stamps) - self.capacity]
            del self._poses[:len(self._poses) - self.capacity]

    @property
    def earliest_stamp_s(self) -> float:
        """Stamp of the oldest pose, s (inf when empty)."""
        return self._stamps[0] if self._stamps else math.inf

    @property
    def latest_stamp_s(self) -> float:
        """Stamp of the newest pose, s (-inf when empty)."""
        return self._stamps[-1] if self._stamps else -math.inf

    def clear(self) -> None:
        """Forget all poses."""
        self._stamps.clear()
        self._poses.clear()

    def discard_before(self, stamp_s: float) -> None:
        """Forget the poses older than the last one at or before ``stamp_s``.

        The pose just before the stamp stays, so that stamps from ``stamp_s``
        on still interpolate.
        """
        index = bisect.bisect_right(self._stamps, stamp_s) - 1
        if index > 0:
            del self._stamps[:index]
            del self._poses[:index]

    def at(self, stamp_s: float, tolerance_s: float | None = None) -> Pose:
        """The pose at a stamp.

        Args:
            stamp_s: The stamp, s.
            tolerance_s: Allowed distance outside the buffered span, s
                (None: ``max_extrapolation_s``).

        Raises:
            PoseInterpolationError: No poses, or the stamp is outside the span
                by more than the tolerance.
        """
        if not self._stamps:
            raise PoseInterpolationError('no robot pose received yet')
        tolerance = self.max_extrapolation_s if tolerance_s is None else tolerance_s
        t = self._stamps
        if stamp_s <= t[0] or stamp_s >= t[-1]:
            nearest = 0 if stamp_s <= t[0] else len(t) - 1
            if abs(stamp_s - t[nearest]) > tolerance:
                raise PoseInterpolationError(
                    f'stamp {stamp_s:.4f} s is outside the robot poses [{t[0]:.4f}, '
                    f'{t[-1]:.4f}] s by more than {tolerance:g} s')
            return self._poses[nearest]
        i = bisect.bisect_right(t, stamp_s)
        t0, t1 = t[i - 1], t[i]
        p0, p1 = self._poses[i - 1], self._poses[i]
        if t1 - t0 < 1e-12:
            return p1
        f = (stamp_s - t0) / (t1 - t0)
        return Pose((1.0 - f) * p0.position_mm + f * p1.position_mm,
                    slerp_quaternion(p0.quaternion_xyzw, p1.quaternion_xyzw, f))
