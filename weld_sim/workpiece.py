"""The solid workpiece of a joint as the sensors see it: bare groove plus deposited metal.

Everything is in the joint's seam frame {S}, mm (see :mod:`weld_sim.scene`). The
solid is a height field over the footprint ``x in [-plate_width, plate_width]``,
``y in [0, length]``: the plates and groove walls of the
:class:`~weld_core.groove.VGroove` (gap taper evaluated at y), the backing seen
through the gap at z = 0, the backing plate down to ``-backing_thickness``, and
the deposit grid on top. Vertical root faces and plate edges are exact in the
cross-section segments used for ray casting.

:class:`DepositGrid` is the one representation of deposited weld metal: the top
height of the deposit in bins of ``dx_mm`` across and ``dy_mm`` along the seam
(NaN where nothing was deposited) and the deposited area per y bin. The welder
writes it (:mod:`weld_sim.welder_model`), the profiler and the ground truth read
it; between processes it travels as bytes (:meth:`DepositGrid.to_payload`).
"""

from __future__ import annotations

import base64
import zlib
from dataclasses import dataclass

import numpy as np

from weld_core.groove import VGroove
from weld_sim.errors import DepositStateError
from weld_sim.scene import Joint


@dataclass
class DepositGrid:
    """Deposited metal of one joint (mutable state).

    Attributes:
        sequence: Joint sequence number.
        x0_mm: x of the first bin centre in {S}, mm.
        dx_mm: Bin width across the seam, mm.
        dy_mm: Bin length along the seam, mm.
        top_mm: (ny, nx) top height of the deposit in {S}, mm; NaN where none.
        area_mm2: (ny,) deposited cross-section area per y bin, mm^2.
        revision: Incremented on every change (for publishing).
    """

    sequence: int
    x0_mm: float
    dx_mm: float
    dy_mm: float
    top_mm: np.ndarray
    area_mm2: np.ndarray
    revision: int = 0

    @classmethod
    def for_joint(cls, joint: Joint, dx_mm: float = 0.25, dy_mm: float = 1.0,
                  margin_mm: float = 12.0) -> DepositGrid:
        """An empty grid covering the groove opening plus a margin on each side.

        Args:
            joint: The joint.
            dx_mm: Bin width across, mm.
            dy_mm: Bin length along, mm.
            margin_mm: Extra width beyond the widest top opening on each side, mm.
        """
        g = joint.groove
        gap = max(g.root_gap_mm, g.root_gap_end_mm or 0.0)
        half = gap / 2.0 + (g.thickness_mm + abs(g.misalignment_mm)) * g.bevel_slope + margin_mm
        half = min(half, joint.plate_width_mm)
        nx = int(np.ceil(2.0 * half / dx_mm))
        ny = max(1, int(np.ceil(g.length_mm / dy_mm)))
        return cls(joint.sequence, -half + dx_mm / 2.0, dx_mm, g.length_mm / ny,
                   np.full((ny, nx), np.nan), np.zeros(ny))

    @property
    def x_mm(self) -> np.ndarray:
        """Bin centres across the seam, mm."""
        return self.x0_mm + self.dx_mm * np.arange(self.top_mm.shape[1])

    @property
    def y_mm(self) -> np.ndarray:
        """Bin centres along the seam, mm."""
        return self.dy_mm * (np.arange(self.top_mm.shape[0]) + 0.5)

    def y_index(self, y_mm: np.ndarray | float) -> np.ndarray:
        """Index of the y bin holding a position along the seam (clamped)."""
        return np.clip((np.asarray(y_mm) / self.dy_mm).astype(int), 0, self.top_mm.shape[0] - 1)

    def is_empty(self) -> bool:
        """True when nothing has been deposited."""
        return not np.any(self.area_mm2 > 0.0)

    # --- transport ------------------------------------------------------------

    def to_payload(self) -> dict:
        """JSON-ready dict with the grid compressed (zlib, base64)."""
        return {'sequence': self.sequence, 'x0_mm': self.x0_mm, 'dx_mm': self.dx_mm,
                'dy_mm': self.dy_mm, 'shape': list(self.top_mm.shape),
                'revision': self.revision,
                'top_mm': base64.b64encode(zlib.compress(
                    self.top_mm.astype('<f4').tobytes(), 6)).decode('ascii'),
                'area_mm2': base64.b64encode(zlib.compress(
                    self.area_mm2.astype('<f8').tobytes(), 6)).decode('ascii')}

    @classmethod
    def from_payload(cls, data: dict) -> DepositGrid:
        """Inverse of :meth:`to_payload`.

        Raises:
            DepositStateError: Missing fields or inconsistent sizes.
        """
        try:
            ny, nx = (int(v) for v in data['shape'])
            top = np.frombuffer(zlib.decompress(base64.b64decode(data['top_mm'])), dtype='<f4')
            area = np.frombuffer(zlib.decompress(base64.b64decode(data['area_mm2'])),
                                 dtype='<f8')
            if top.size != ny * nx or area.size != ny:
                raise ValueError(f'grid of {top.size} / {area.size} values, shape {ny}x{nx}')
            return cls(int(data['sequence']), float(data['x0_mm']), float(data['dx_mm']),
                       float(data['dy_mm']), top.reshape(ny, nx).astype(float),
                       area.astype(float).copy(), int(data.get('revision', 0)))
        except (KeyError, TypeError, ValueError, zlib.error) as exc:
            raise DepositStateError(f'invalid deposit state: {exc}') from exc


def wall_height_mm(joint: Joint, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    """Top of the bare solid (plates, walls, backing in the gap) in {S}, mm.

    Args:
        joint: The joint.
        x_mm: Positions across the seam, mm (any shape, broadcast with y).
        y_mm: Positions along the seam, mm.

    Returns:
        Heights, mm; NaN outside the footprint.
    """
    g: VGroove = joint.groove
    x = np.asarray(x_mm, dtype=float)
    y = np.asarray(y_mm, dtype=float)
    if g.root_gap_end_mm is None:
        gap = np.full(np.broadcast(x, y).shape, g.root_gap_mm)
    else:
        frac = np.clip(y / g.length_mm, 0.0, 1.0)
        gap = g.root_gap_mm + frac * (g.root_gap_end_mm - g.root_gap_mm)
    half = gap / 2.0
    slope = g.bevel_slope
    t, face, m = g.thickness_mm, g.root_face_mm, g.misalignment_mm
    left = np.minimum(t, face + (-half - x) / slope)
    right = np.minimum(t + m, m + face + (x - half) / slope)
    h = np.where(x <= -half, left, np.where(x >= half, right, 0.0))
    outside = (np.abs(x) > joint.plate_width_mm) | (y < 0.0) | (y > g.length_mm)
    return np.where(outside, np.nan, h)


def surface_height_mm(joint: Joint, deposit: DepositGrid | None, x_mm: np.ndarray,
                      y_mm: np.ndarray) -> np.ndarray:
    """Top of the solid including deposited metal in {S}, mm (NaN outside the footprint).

    Args:
        joint: The joint.
        deposit: Its deposit grid, or None for the bare joint.
        x_mm: Positions across the seam, mm.
        y_mm: Positions along the seam, mm.
    """
    x, y = np.broadcast_arrays(np.asarray(x_mm, dtype=float), np.asarray(y_mm, dtype=float))
    h = wall_height_mm(joint, x, y)
    if deposit is None or deposit.is_empty():
        return h
    # between two bin centres of which one holds metal above the wall, the surface
    # is the straight line between their tops (as cross_section_segments draws it)
    nx = deposit.top_mm.shape[1]
    pos = (x - deposit.x0_mm) / deposit.dx_mm
    i0 = np.floor(pos).astype(int)
    inside = (i0 >= 0) & (i0 < nx - 1) & ~np.isnan(h)
    if not np.any(inside):
        return h
    xi, yi, i0i = x[inside], y[inside], i0[inside]
    rows = deposit.y_index(yi)
    centre0 = deposit.x0_mm + i0i * deposit.dx_mm
    centre1 = centre0 + deposit.dx_mm
    w0, w1 = wall_height_mm(joint, centre0, yi), wall_height_mm(joint, centre1, yi)
    t0, t1 = deposit.top_mm[rows, i0i], deposit.top_mm[rows, i0i + 1]
    a0 = np.isfinite(t0) & (t0 > w0 + 1e-9)
    a1 = np.isfinite(t1) & (t1 > w1 + 1e-9)
    frac = (xi - centre0) / deposit.dx_mm
    lerp = np.where(a0, t0, w0) * (1.0 - frac) + np.where(a1, t1, w1) * frac
    out = h.copy()
    out[inside] = np.where(a0 | a1, np.fmax(lerp, h[inside]), h[inside])
    return out


def inside_solid(joint: Joint, deposit: DepositGrid | None, points_s_mm: np.ndarray,
                 tolerance_mm: float = 0.0) -> np.ndarray:
    """Which points (in {S}) are in or on the workpiece (plates, backing, deposit).

    Args:
        joint: The joint.
        deposit: Its deposit grid or None.
        points_s_mm: (N, 3) points in {S}, mm.
        tolerance_mm: A point this close above the surface counts as on it, mm.
    """
    p = np.asarray(points_s_mm, dtype=float).reshape(-1, 3)
    h = surface_height_mm(joint, deposit, p[:, 0], p[:, 1])
    return np.isfinite(h) & (p[:, 2] <= h + tolerance_mm) & \
        (p[:, 2] >= -joint.backing_thickness_mm - tolerance_mm)


def cross_section_segments(joint: Joint, deposit: DepositGrid | None,
                           y_mm: float) -> np.ndarray:
    """The visible outline of the workpiece at one position along the seam, as segments.

    The bare outline runs up the left plate's outer edge, over its top surface,
    down the bevel and root face, across the backing in the gap and back up
    the right side; deposit bins that stand above the walls add their top
    surface and end drops.

    Args:
        joint: The joint.
        deposit: Its deposit grid or None.
        y_mm: Position along the seam, mm (clamped to the joint).

    Returns:
        (S, 2, 2) segments, each ``[[x0, z0], [x1, z1]]`` in {S}, mm.
    """
    g = joint.groove
    y = float(np.clip(y_mm, 0.0, g.length_mm))
    w, bt = joint.plate_width_mm, joint.backing_thickness_mm
    outline = g.at(y).cross_section_polyline(w)
    outline = np.vstack([[-w, -bt], outline, [w, -bt]])
    segments = [np.stack([outline[:-1], outline[1:]], axis=1)]
    if deposit is not None and not deposit.is_empty():
        row = deposit.top_mm[int(deposit.y_index(y))]
        x = deposit.x_mm
        walls = wall_height_mm(joint, x, np.full_like(x, y))
        above = np.isfinite(row) & (row > walls + 1e-9)
        if np.any(above):
            z = np.where(above, row, walls)
            # the deposit run(s) plus one wall bin either side, as one polyline per run
            near = above.copy()
            near[:-1] |= above[1:]
            near[1:] |= above[:-1]
            idx = np.flatnonzero(near)
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            for run in runs:
                px, pz = x[run], z[run]
                if px.size < 2:
                    continue
                # drop interior vertices on straight stretches (flat levels, bevels): exact
                bend = np.ones(px.size, dtype=bool)
                bend[1:-1] = np.abs(pz[2:] - 2.0 * pz[1:-1] + pz[:-2]) > 1e-9
                pts = np.stack([px[bend], pz[bend]], axis=1)
                segments.append(np.stack([pts[:-1], pts[1:]], axis=1))
    return np.concatenate(segments, axis=0)
