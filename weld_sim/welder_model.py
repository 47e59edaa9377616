"""The welder: wire-touch input, arc on/off checks and bead deposition into the groove.

Deposition, the simulator's own model (it shares nothing with the planner's
bead model but the wire's volume balance, so that a wrong planner assumption
shows as a wrong fill): while the arc is on, the wire melts at
``pi d^2 / 4 * wire_feed`` mm^3/s; times the deposition coefficient (the
paper's a_H = 1.03) that volume goes into the groove where the TCP is. Along
the seam it is spread over the bins the TCP crossed in the step (all into the
current bin when the torch stands still), so a steady pass leaves a bead of
cross-section ``area = pi d^2 / 4 * wire_feed / travel_speed * a_H``. Across
the seam the melt wets the local surface (groove walls, backing and the beads
below) as a pool with a level free surface: a water-level fill of the
``bead_width_mm`` window around the arc (the pool's width under the arc). A
pool taller than ``max_bead_height_mm`` on ground that does not hold it spreads
sideways until the groove walls do: that height is a gravity puddle's,
``2 l_c sin(theta / 2)`` (de Gennes, Brochard-Wyart and Quere, *Capillarity
and Wetting Phenomena*, 2004, ch. 2), with the capillary length of molten
steel ``l_c = sqrt(gamma / (rho g))`` of about 5 mm (gamma ~1.8 N/m, rho ~7000
kg/m^3) and a contact angle of about 35 deg: 3 mm. So weaving widens a bead
(the TCP itself weaves), the root gap and the groove's corners fill first, and
a layer ends flat between the walls.

Touch: the welding wire is a segment from the contact tip to the wire tip
(``stickout_mm`` along +X of the true tool frame); it touches when any point of
it is in or on a surface (plates, backing, beads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_core.frames import Pose
from weld_sim.errors import ArcRefusedError
from weld_sim.scene import Scene
from weld_sim.workpiece import DepositGrid, inside_solid, surface_height_mm, wall_height_mm

PAPER_DEPOSITION_COEFFICIENT = 1.03
_DISC = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)   # the arc's reach: 8 directions


@dataclass(frozen=True)
class WelderSpec:
    """Welder and wire settings.

    Attributes:
        wire_diameter_mm: Wire diameter, mm (paper 1.2).
        stickout_mm: Contact tip to wire tip, mm.
        deposition_coefficient: Deposited / melted volume (paper a_H 1.03).
        bead_width_mm: Natural width of a bead without weaving, mm.
        max_bead_height_mm: Tallest bead surface tension holds on open ground;
            a taller pool spreads sideways until walls contain it, mm.
        touch_tolerance_mm: A wire this close to a surface touches, mm.
        arc_start_distance_mm: Arc-on is refused when the wire tip is farther
            than this from the work, mm.
        arc_reach_mm: The arc strikes to the nearest work within this radius of
            the wire's axis (its root spans a few mm), mm.
        wire_feed_range_mm_s: Accepted wire feed speeds, mm/s.
        current_range_a: Accepted currents, A.
        voltage_range_v: Accepted voltages, V.
    """

    wire_diameter_mm: float = 1.2
    stickout_mm: float = 15.0
    deposition_coefficient: float = PAPER_DEPOSITION_COEFFICIENT
    bead_width_mm: float = 6.0
    max_bead_height_mm: float = 3.0
    touch_tolerance_mm: float = 0.05
    arc_start_distance_mm: float = 8.0
    arc_reach_mm: float = 2.0
    wire_feed_range_mm_s: tuple[float, float] = (10.0, 400.0)
    current_range_a: tuple[float, float] = (30.0, 450.0)
    voltage_range_v: tuple[float, float] = (10.0, 45.0)

    @property
    def wire_area_mm2(self) -> float:
        """Cross-section of the wire, mm^2."""
        return math.pi * self.wire_diameter_mm ** 2 / 4.0


def bead_area_mm2(wire_diameter_mm: float, wire_feed_mm_s: float, travel_speed_mm_s: float,
                  deposition_coefficient: float = PAPER_DEPOSITION_COEFFICIENT) -> float:
    """Cross-section of a bead laid at a steady travel speed, mm^2.

    Args:
        wire_diameter_mm: Wire diameter, mm.
        wire_feed_mm_s: Wire feed speed, mm/s.
        travel_speed_mm_s: Torch travel speed, mm/s (> 0).
        deposition_coefficient: Deposited / melted volume.
    """
    if travel_speed_mm_s <= 0.0:
        raise ValueError(f'travel_speed_mm_s={travel_speed_mm_s!r} must be > 0')
    return (math.pi * wire_diameter_mm ** 2 / 4.0 * wire_feed_mm_s / travel_speed_mm_s
            * deposition_coefficient)


def water_fill(surface_mm: np.ndarray, area_mm2: float, dx_mm: float) -> float:
    """Level whose area above a surface row equals a deposited area.

    Args:
        surface_mm: (n,) surface heights of the bins of the window, mm (finite).
        area_mm2: Area to place, mm^2 (>= 0).
        dx_mm: Bin width, mm.

    Returns:
        The level, mm.
    """
    s = np.sort(np.asarray(surface_mm, dtype=float))
    n = np.arange(1, s.size + 1)
    csum = np.cumsum(s)
    # area needed to bring the k lowest bins up to the k-th height
    needed = (n * s - csum) * dx_mm
    k = int(np.searchsorted(needed, area_mm2, side='right'))   # bins under water
    k = max(k, 1)
    return float((area_mm2 / dx_mm + csum[k - 1]) / k)


class WelderModel:
    """Touch sensing and deposition over a scene, with one deposit grid per joint.

    Args:
        scene: The simulated scene.
        spec: Welder settings.
        wire_tip_offset_mm: True wire tip in the nominal tcp frame (TCP error), mm.
    """

    def __init__(self, scene: Scene, spec: WelderSpec | None = None,
                 wire_tip_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.scene = scene
        self.spec = spec or WelderSpec()
        self.wire_tip_offset_mm = np.asarray(wire_tip_offset_mm, dtype=float)
        self.deposits = {j.sequence: DepositGrid.for_joint(j) for j in scene.joints}
        self._seam_inv = {j.sequence: j.seam_pose.inverse().to_matrix() for j in scene.joints}
        # each joint's solid lies in its box in {S} (its cap room included): a wire
        # outside the box, by more than the tolerance, touches nothing of that joint
        margin = self.spec.touch_tolerance_mm
        self._boxes = {j.sequence: tuple(corner + sign * margin for corner, sign
                                         in zip(j.bounds_in_seam_mm(), (-1.0, 1.0)))
                       for j in scene.joints}
        self._last_tip: np.ndarray | None = None

    # --- geometry ------------------------------------------------------------------

    def wire_points_base_mm(self, tcp_pose: Pose, samples: int = 16) -> np.ndarray:
        """Points along the wire from the contact tip to the wire tip in base, (n, 3) mm."""
        tip = self.wire_tip_offset_mm
        along = np.linspace(-self.spec.stickout_mm, 0.0, samples)
        local = np.stack([tip[0] + along, np.full(samples, tip[1]), np.full(samples, tip[2])],
                         axis=1)
        m = tcp_pose.to_matrix()
        return local @ m[:3, :3].T + m[:3, 3]

    def _to_seam(self, sequence: int, points_base_mm: np.ndarray) -> np.ndarray:
        m = self._seam_inv[sequence]
        return np.asarray(points_base_mm, dtype=float).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]

    def touching(self, tcp_pose: Pose) -> bool:
        """Whether the wire touches any workpiece surface at a true TCP pose (base, mm)."""
        pts = self.wire_points_base_mm(tcp_pose)
        for joint in self.scene.joints:
            local = self._to_seam(joint.sequence, pts)
            lo, hi = self._boxes[joint.sequence]
            if not np.any(np.all((local >= lo) & (local <= hi), axis=1)):
                continue
            if np.any(inside_solid(joint, self.deposits[joint.sequence], local,
                                   self.spec.touch_tolerance_mm)):
                return True
        return bool(np.any(pts[:, 2] <= self.scene.table_z_mm + self.spec.touch_tolerance_mm))

    def tip_distance_to_work_mm(self, tcp_pose: Pose) -> tuple[float, int | None]:
        """Height of the wire tip above the work below it (along {S} Z), and the joint.

        The arc strikes to the nearest work within ``arc_reach_mm`` of the wire's
        axis, so the work's highest point on that disc counts (a bead's start or
        end is a step in the deposit grid, and a wire over its edge still
        strikes the bead).

        Returns:
            (distance mm, joint sequence) for the nearest joint under the tip,
            or (inf, None) when the tip is over no joint.
        """
        tip = self.wire_points_base_mm(tcp_pose, 2)[-1]
        reach = self.spec.arc_reach_mm
        dx = np.concatenate([[0.0], reach * np.cos(_DISC)]) if reach > 0 else np.zeros(1)
        dy = np.concatenate([[0.0], reach * np.sin(_DISC)]) if reach > 0 else np.zeros(1)
        best = (math.inf, None)
        for joint in self.scene.joints:
            p = self._to_seam(joint.sequence, tip)[0]
            h = surface_height_mm(joint, self.deposits[joint.sequence], p[0] + dx, p[1] + dy)
            if not np.isfinite(h[0]):
                continue                  # the wire's axis is not over this joint
            top = float(np.nanmax(h))
            if abs(p[2] - top) < abs(best[0]):
                best = (float(p[2] - top), joint.sequence)
        return best

    # --- arc -------------------------------------------------------------------------

    def check_arc_on(self, tcp_pose: Pose, wire_feed_mm_s: float, current_a: float,
                     voltage_v: float) -> int:
        """Check that an arc may be struck; return the joint under the wire.

        Raises:
            ArcRefusedError: Parameters outside the welder's ranges or the wire
                not at the work (the reason is in the message).
        """
        s = self.spec
        for name, value, (low, high), unit in (
                ('wire feed speed', wire_feed_mm_s, s.wire_feed_range_mm_s, 'mm/s'),
                ('current', current_a, s.current_range_a, 'A'),
                ('voltage', voltage_v, s.voltage_range_v, 'V')):
            if not (math.isfinite(value) and low <= value <= high):
                raise ArcRefusedError(f'{name} {value:g} {unit} is outside [{low:g}, {high:g}]')
        distance, sequence = self.tip_distance_to_work_mm(tcp_pose)
        if sequence is None:
            raise ArcRefusedError('the wire is not over any workpiece')
        if distance > s.arc_start_distance_mm:
            raise ArcRefusedError(f'the wire tip is {distance:.1f} mm above the work '
                                  f'(limit {s.arc_start_distance_mm:g} mm)')
        if distance < -s.stickout_mm:
            raise ArcRefusedError(f'the wire tip is {-distance:.1f} mm inside the work')
        return sequence

    def reset_path(self) -> None:
        """Forget the previous TCP position (call on arc-on, so no bead bridges two passes)."""
        self._last_tip = None

    def deposit_step(self, tcp_pose: Pose, wire_feed_mm_s: float, dt_s: float) -> int | None:
        """Deposit the metal melted in one step while the arc is on.

        Args:
            tcp_pose: True TCP pose at the end of the step (base, mm).
            wire_feed_mm_s: Wire feed speed, mm/s.
            dt_s: Step duration, s.

        Returns:
            The sequence of the joint that received metal, or None (the wire is
            over no joint's groove: the metal is lost, like spatter).
        """
        tip = self.wire_points_base_mm(tcp_pose, 2)[-1]
        previous = tip if self._last_tip is None else self._last_tip
        self._last_tip = tip
        volume = self.spec.wire_area_mm2 * wire_feed_mm_s * dt_s * \
            self.spec.deposition_coefficient
        if volume <= 0.0:
            return None
        for joint in self.scene.joints:
            p0, p1 = self._to_seam(joint.sequence, np.stack([previous, tip]))
            if not (-joint.plate_width_mm <= p1[0] <= joint.plate_width_mm
                    and 0.0 <= p1[1] <= joint.groove.length_mm):
                continue
            self.deposit_volume(joint.sequence, p0[1], p1[1], p1[0], volume)
            return joint.sequence
        return None

    def deposit_volume(self, sequence: int, y_from_mm: float, y_to_mm: float,
                       x_center_mm: float, volume_mm3: float) -> None:
        """Put a volume of metal along a stretch of seam around a lateral position.

        Args:
            sequence: Joint sequence number.
            y_from_mm: Start of the stretch along the seam, mm.
            y_to_mm: End of the stretch, mm.
            x_center_mm: Lateral position of the arc in {S}, mm.
            volume_mm3: Deposited volume, mm^3.
        """
        joint = self.scene.joint(sequence)
        grid = self.deposits[sequence]
        lo, hi = sorted((float(y_from_mm), float(y_to_mm)))
        lo, hi = max(lo, 0.0), min(hi, joint.groove.length_mm)
        ny = grid.top_mm.shape[0]
        if hi - lo < 1e-9:
            bins = np.array([int(grid.y_index(hi))])
            weights = np.ones(1)
        else:
            first, last = int(grid.y_index(lo)), int(grid.y_index(hi))
            bins = np.arange(first, min(last, ny - 1) + 1)
            starts = np.maximum(bins * grid.dy_mm, lo)
            ends = np.minimum((bins + 1) * grid.dy_mm, hi)
            weights = np.clip(ends - starts, 0.0, None)
            if weights.sum() <= 0.0:
                weights = np.ones(bins.size)
            weights = weights / weights.sum()
        x = grid.x_mm
        nx = x.size
        centre = int(np.clip(np.rint((x_center_mm - grid.x0_mm) / grid.dx_mm), 0, nx - 1))
        half_bins = max(0, int(round(self.spec.bead_width_mm / 2.0 / grid.dx_mm)))
        for b, w in zip(bins, weights):
            area = volume_mm3 * w / grid.dy_mm
            y = (b + 0.5) * grid.dy_mm
            walls = wall_height_mm(joint, x, np.full(nx, y))
            row = grid.top_mm[b]
            surface = np.where(np.isfinite(row), np.fmax(walls, row), walls)
            surface = np.where(np.isnan(surface), np.inf, surface)
            lo, hi = max(centre - half_bins, 0), min(centre + half_bins + 1, nx)
            while True:
                level = water_fill(surface[lo:hi], area, grid.dx_mm)
                # the pool spreads while it is neither held by higher ground at both
                # edges nor low enough for surface tension to hold the bead
                spill_lo = lo > 0 and surface[lo] < level
                spill_hi = hi < nx and surface[hi - 1] < level
                tall = level - surface[lo:hi].min() > self.spec.max_bead_height_mm
                if not ((spill_lo or spill_hi) and tall):
                    break
                grow = max(1, (hi - lo) // 8)       # widen in steps: few passes per bin
                lo = max(lo - grow, 0) if spill_lo else lo
                hi = min(hi + grow, nx) if spill_hi else hi
            wet = np.zeros(nx, dtype=bool)
            wet[lo:hi] = surface[lo:hi] < level
            new_row = row.copy()
            new_row[wet] = level
            grid.top_mm[b] = new_row
            grid.area_mm2[b] += area
        grid.revision += 1

    # --- truth ------------------------------------------------------------------------

    def fill_summary(self) -> list[dict]:
        """Per joint: deposited area (over the seam, and over its welded stretch), fill level.

        Returns:
            JSON-ready dicts, mm and mm^2.
        """
        out = []
        for joint in self.scene.joints:
            grid = self.deposits[joint.sequence]
            area = grid.area_mm2
            centre = np.argmin(np.abs(grid.x_mm))
            level = grid.top_mm[:, centre]
            groove_area = joint.groove.area_mm2()
            welded = area > 0.0
            out.append({
                'sequence': joint.sequence,
                'deposited_area_mm2_mean': float(area.mean()),
                'deposited_area_mm2_min': float(area.min()),
                'deposited_area_mm2_max': float(area.max()),
                'fill_fraction_mean': float(area.mean() / groove_area) if groove_area else 0.0,
                'fill_height_mm_centre_mean': (float(np.nanmean(level))
                                               if np.any(np.isfinite(level)) else None),
                'deposited_length_mm': float(welded.sum() * grid.dy_mm),
                # over the welded stretch only: a fill short of the ends shows in the length
                'deposited_area_mm2_welded_median': (float(np.median(area[welded]))
                                                     if welded.any() else 0.0),
                'fill_fraction_welded_median': (float(np.median(area[welded]) / groove_area)
                                                if welded.any() and groove_area else 0.0),
                'revision': grid.revision,
            })
        return out
