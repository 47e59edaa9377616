"""Single-sided V-groove butt joint: the one geometric model of the project.

The simulator renders it, the feature extractor fits it and the planner fills
it. Cross-section coordinates, in mm, of the seam frame {S}:

* ``x`` across the seam, 0 at the middle of the root gap, +x toward the right
  (second) plate;
* ``z`` up, 0 at the back (bottom) surface of the left plate, so the top
  surface of the left plate is at ``z = thickness_mm``;
* ``y`` along the seam, 0 at the start of the joint.

The left plate's wall is a root face (vertical, ``z`` in ``[0, root_face]``)
then a bevel at half the groove angle from vertical up to the top surface. The
right plate mirrors it, raised by ``misalignment_mm`` (high-low). The plates
rest on a flat backing at ``z = 0``, which is what a profiler sees through the
root gap. ``thickness_mm`` is the plate thickness (top surface to back surface);
the bevel height is ``thickness_mm - root_face_mm``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from weld_core.errors import GeometryError


@dataclass(frozen=True)
class VGroove:
    """Geometry of a single-sided V-groove butt joint.

    Attributes:
        thickness_mm: Plate thickness, top surface to back surface, mm.
        groove_angle_deg: Included angle between the two bevels, degrees.
        root_gap_mm: Root gap at the seam start, mm.
        root_face_mm: Root face (land) height, mm.
        length_mm: Joint length along the seam, mm.
        root_gap_end_mm: Root gap at the seam end for a linear taper, mm;
            ``None`` for a constant gap.
        misalignment_mm: High-low: the right plate is raised by this much, mm.
    """

    thickness_mm: float
    groove_angle_deg: float
    root_gap_mm: float
    root_face_mm: float
    length_mm: float = 300.0
    root_gap_end_mm: float | None = None
    misalignment_mm: float = 0.0

    def __post_init__(self) -> None:
        checks = (
            ('thickness_mm', self.thickness_mm > 0.0, 'must be > 0'),
            ('groove_angle_deg', 0.0 < self.groove_angle_deg < 180.0, 'must be in (0, 180)'),
            ('root_gap_mm', self.root_gap_mm >= 0.0, 'must be >= 0'),
            ('root_face_mm', 0.0 <= self.root_face_mm < self.thickness_mm,
             'must be in [0, thickness_mm)'),
            ('length_mm', self.length_mm > 0.0, 'must be > 0'),
            ('root_gap_end_mm', self.root_gap_end_mm is None or self.root_gap_end_mm >= 0.0,
             'must be >= 0'),
            ('misalignment_mm', abs(self.misalignment_mm) < self.thickness_mm,
             'must be smaller than thickness_mm'),
        )
        for name, ok, rule in checks:
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise GeometryError(f'{name}={value!r} must be finite')
            if not ok:
                raise GeometryError(f'{name}={value!r} {rule}')

    # --- derived quantities -------------------------------------------------

    @property
    def bevel_height_mm(self) -> float:
        """Height of the bevel (thickness minus root face), mm."""
        return self.thickness_mm - self.root_face_mm

    @property
    def bevel_slope(self) -> float:
        """Horizontal run of a bevel per mm of height: tan(groove_angle / 2)."""
        return math.tan(math.radians(self.groove_angle_deg) / 2.0)

    @property
    def is_symmetric(self) -> bool:
        """True without high-low misalignment."""
        return self.misalignment_mm == 0.0

    def root_gap_at(self, y_mm: float) -> float:
        """Root gap at a position along the seam (linear taper), mm.

        Args:
            y_mm: Position along the seam, mm (clamped to the joint).
        """
        if self.root_gap_end_mm is None:
            return self.root_gap_mm
        fraction = min(max(y_mm / self.length_mm, 0.0), 1.0)
        return self.root_gap_mm + fraction * (self.root_gap_end_mm - self.root_gap_mm)

    def at(self, y_mm: float) -> VGroove:
        """The constant cross-section at a position along the seam.

        Args:
            y_mm: Position along the seam, mm.
        """
        return replace(self, root_gap_mm=self.root_gap_at(y_mm), root_gap_end_mm=None)

    def top_width_mm(self) -> float:
        """Width of the groove opening at the left plate's top surface, mm."""
        return self.width_at_height_mm(self.thickness_mm)

    def wall_x_mm(self, z_mm: np.ndarray | float, side: int) -> np.ndarray | float:
        """Lateral position of a groove wall at a height.

        Args:
            z_mm: Height(s) above the back surface, mm.
            side: -1 for the left wall, +1 for the right wall.

        Returns:
            x of the wall, mm; below the plate's back surface the root-face
            line is continued.
        """
        if side not in (-1, 1):
            raise GeometryError(f'side={side!r} must be -1 or +1')
        base_z = self.misalignment_mm if side > 0 else 0.0
        rise = np.maximum(np.asarray(z_mm, dtype=float) - base_z - self.root_face_mm, 0.0)
        x = side * (self.root_gap_mm / 2.0 + rise * self.bevel_slope)
        return float(x) if np.ndim(x) == 0 else x

    def width_at_height_mm(self, z_mm: float) -> float:
        """Width between the two walls at a height above the back surface, mm.

        Args:
            z_mm: Height above the back surface, mm, in ``[0, thickness_mm]``.

        Raises:
            GeometryError: The height is outside the plates.
        """
        if not 0.0 <= z_mm <= self.thickness_mm + max(self.misalignment_mm, 0.0) + 1e-9:
            raise GeometryError(f'z_mm={z_mm!r} is outside the groove [0, {self.thickness_mm}]')
        return float(self.wall_x_mm(z_mm, +1) - self.wall_x_mm(z_mm, -1))

    # --- areas ---------------------------------------------------------------

    def area_mm2(self, height_mm: float | None = None) -> float:
        """Open cross-section area between the backing and a level, mm^2.

        Closed form for a symmetric groove, ``gap*h + (h - root_face)^2 * tan(a/2)``;
        the polygon integral with high-low misalignment.

        Args:
            height_mm: Level above the back surface, mm; default the top
                surface of the lower plate.
        """
        top = self.lower_top_mm()
        h = top if height_mm is None else float(height_mm)
        if not 0.0 <= h <= top + 1e-9:
            raise GeometryError(f'height_mm={h!r} is outside [0, {top}]')
        if self.is_symmetric:
            rise = max(h - self.root_face_mm, 0.0)
            return self.root_gap_mm * h + rise * rise * self.bevel_slope
        return polygon_area_mm2(self.groove_polygon(h))

    def lower_top_mm(self) -> float:
        """Height of the lower of the two top surfaces, mm."""
        return self.thickness_mm + min(self.misalignment_mm, 0.0)

    def fill_height_for_area_mm(self, area_mm2: float) -> float:
        """Fill level whose open area below it equals a deposited area.

        Args:
            area_mm2: Deposited area, mm^2, in ``[0, area_mm2()]``.

        Returns:
            Height above the back surface, mm.
        """
        total = self.area_mm2()
        if not 0.0 <= area_mm2 <= total + 1e-9:
            raise GeometryError(f'area_mm2={area_mm2!r} is outside [0, {total:.3f}]')
        if self.is_symmetric:
            gap, face, slope = self.root_gap_mm, self.root_face_mm, self.bevel_slope
            if gap * face >= area_mm2:
                return area_mm2 / gap if gap > 0 else face
            # solve slope*r^2 + gap*r - (area - gap*face) = 0 for the rise r
            rest = area_mm2 - gap * face
            rise = (-gap + math.sqrt(gap * gap + 4.0 * slope * rest)) / (2.0 * slope)
            return face + rise
        low, high = 0.0, self.lower_top_mm()
        for _ in range(60):
            mid = 0.5 * (low + high)
            if self.area_mm2(mid) < area_mm2:
                low = mid
            else:
                high = mid
        return 0.5 * (low + high)

    def groove_polygon(self, height_mm: float) -> np.ndarray:
        """Closed polygon of the open groove below a level, counter-clockwise.

        Args:
            height_mm: Level above the back surface, mm.

        Returns:
            (N, 2) array of x, z vertices in mm.
        """
        h = float(height_mm)
        corners_z = [0.0, self.root_face_mm, self.misalignment_mm,
                     self.misalignment_mm + self.root_face_mm, h]
        z_levels = sorted({z for z in corners_z if 0.0 <= z <= h})
        right = [(self.wall_x_mm(z, +1), z) for z in z_levels]
        left = [(self.wall_x_mm(z, -1), z) for z in reversed(z_levels)]
        return np.array(right + left, dtype=float)

    # --- the visible surface ---------------------------------------------------

    def cross_section_polyline(self, plate_width_mm: float,
                               fill_height_mm: float | None = None) -> np.ndarray:
        """Top surface of the joint from the left plate's outer edge to the right's.

        The polyline runs over the left top surface, the left bevel and root
        face, the backing seen through the gap, and the right root face, bevel
        and top surface. With a fill level, the part below it is replaced by a
        flat fill surface between the walls.

        Args:
            plate_width_mm: Width of each plate from the seam middle, mm.
            fill_height_mm: Optional fill level above the back surface, mm.

        Returns:
            (N, 2) array of x, z vertices in mm, x non-decreasing.
        """
        half_top = max(self.top_width_mm() / 2.0,
                       float(self.wall_x_mm(self.thickness_mm + self.misalignment_mm, +1)))
        if plate_width_mm <= half_top:
            raise GeometryError(
                f'plate_width_mm={plate_width_mm!r} must exceed the half opening {half_top:.2f}')
        t, face, m = self.thickness_mm, self.root_face_mm, self.misalignment_mm
        g = self.root_gap_mm / 2.0
        left = [(-plate_width_mm, t), (self.wall_x_mm(t, -1), t), (-g, face), (-g, 0.0)]
        right = [(g, 0.0), (g, m + face), (self.wall_x_mm(t + m, +1), t + m),
                 (plate_width_mm, t + m)]
        if fill_height_mm is None or fill_height_mm <= 0.0:
            return np.array(left + right, dtype=float)
        h = float(fill_height_mm)
        if h > self.lower_top_mm() + 1e-9:
            raise GeometryError(f'fill_height_mm={h!r} is above the top surface '
                                f'{self.lower_top_mm():.3f}')
        kept_left = [p for p in left if p[1] > h]
        kept_right = [p for p in right if p[1] > h]
        fill = [(self.wall_x_mm(h, -1), h), (self.wall_x_mm(h, +1), h)]
        return np.array(kept_left + fill + kept_right, dtype=float)


def polygon_area_mm2(vertices_mm: np.ndarray) -> float:
    """Area of a simple polygon (shoelace formula), mm^2.

    Args:
        vertices_mm: (N, 2) vertices, either orientation.
    """
    v = np.asarray(vertices_mm, dtype=float)
    x, z = v[:, 0], v[:, 1]
    return float(abs(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1))) / 2.0)


def area_below_level_mm2(polyline_mm: np.ndarray, level_mm: float) -> float:
    """Integral of ``max(level - z(x), 0) dx`` along a polyline with x non-decreasing.

    Vertical segments add nothing; segments crossing the level are split
    exactly. For a joint's cross-section polyline and the top-surface level this
    is the open groove area.

    Args:
        polyline_mm: (N, 2) x, z vertices in mm.
        level_mm: Level z, mm.
    """
    p = np.asarray(polyline_mm, dtype=float)
    total = 0.0
    for (x0, z0), (x1, z1) in zip(p[:-1], p[1:]):
        dx = x1 - x0
        if dx <= 0.0:
            continue
        d0, d1 = level_mm - z0, level_mm - z1
        if d0 >= 0.0 and d1 >= 0.0:
            total += 0.5 * (d0 + d1) * dx
        elif d0 > 0.0 or d1 > 0.0:
            positive = max(d0, d1)
            total += 0.5 * positive * dx * positive / (abs(d0) + abs(d1))
    return total
