"""A scanCONTROL 2910-100-like laser line profiler: the laser plane cut with the true scene.

Sensor frame ``scancontrol`` (as the driver reports it): x along the laser
line, z the measured distance along the sensor's axis, y = 0 in the laser
plane. The 29x0-100 measures z from 190 to 455 mm (midrange 300 mm) over a
line 83.1 mm long at the start and 143.5 mm at the end of the range, in 1280
points (Micro-Epsilon datasheet figures for the -100 models); these two widths
put the fan's virtual apex at z = -174.6 mm, and the 1280 rays are spaced
evenly in x at any depth, like the sensor's columns.

Per profile, for each joint the laser plane is intersected exactly with the
extruded cross-section (walls, backing through the gap, plate edges, deposits):
an edge of the extrusion at (x_i, z_i) of {S} meets the plane at one y, so the
cut is a polyline with one vertex per edge (clipped to the joint's length).
Each ray takes its first hit (the laser's own shadow). The receiving optics sit
``receiver_offset_mm`` from the laser origin (the triangulation baseline, out
of the laser plane); a hit the receiver cannot see, because the sight line to
it crosses the workpiece, is invalid, as is a hit outside the measuring range
or seen at a grazing incidence. Then depth noise along the ray, random
dropouts, a few specular outliers, and the last ``lost_points`` points, which
the driver overwrites with the profile timestamp, are added. Invalid points are
NaN here (+inf in the PointCloud2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_core.frames import Pose
from weld_sim.profiler_kernel import (blocked_sight_lines, cut_in_sensor, first_hits_into,
                                     hits_in_seam, table_hits_into, warm_up)
from weld_sim.scene import Scene
from weld_sim.workpiece import DepositGrid, cross_section_segments


@dataclass(frozen=True)
class ProfilerSpec:
    """Sensor model parameters (defaults: scanCONTROL 2910-100).

    Attributes:
        points: Points per profile.
        z_start_mm: Start of the measuring range, mm.
        z_end_mm: End of the measuring range, mm.
        x_range_start_mm: Line length at the start of the range, mm.
        x_range_end_mm: Line length at the end of the range, mm.
        depth_noise_mm: Standard deviation of the depth noise, mm.
        dropout_probability: Chance of a valid point being lost.
        outlier_probability: Chance of a valid point being a specular outlier.
        outlier_range_mm: Largest outlier displacement along the ray, mm.
        receiver_offset_mm: Receiving optics in the scancontrol frame, mm.
        max_incidence_deg: Hits seen more obliquely than this are invalid, deg.
        lost_points: Trailing points the driver overwrites with the timestamp.
    """

    points: int = 1280
    z_start_mm: float = 190.0
    z_end_mm: float = 455.0
    x_range_start_mm: float = 83.1
    x_range_end_mm: float = 143.5
    depth_noise_mm: float = 0.02
    dropout_probability: float = 0.002
    outlier_probability: float = 0.001
    outlier_range_mm: float = 3.0
    receiver_offset_mm: tuple[float, float, float] = (0.0, 60.0, 0.0)
    max_incidence_deg: float = 82.0
    lost_points: int = 2

    @property
    def apex_z_mm(self) -> float:
        """z of the fan's virtual apex, mm."""
        spread = (self.x_range_end_mm - self.x_range_start_mm) / (self.z_end_mm - self.z_start_mm)
        return self.z_start_mm - self.x_range_start_mm / spread

    @property
    def ray_slopes(self) -> np.ndarray:
        """dx/dz of each ray, (points,)."""
        half = self.x_range_end_mm / 2.0 / (self.z_end_mm - self.apex_z_mm)
        return np.linspace(-half, half, self.points)


@dataclass(frozen=True)
class Profile:
    """One profile in the scancontrol frame, mm; NaN where invalid.

    Attributes:
        x_mm: Position along the laser line, mm (points,).
        z_mm: Distance along the sensor axis, mm (points,).
        intensity: Reflected intensity 0..1023 (points,).
        joint: Sequence of the joint each point hit (0: table/none).
    """

    x_mm: np.ndarray
    z_mm: np.ndarray
    intensity: np.ndarray
    joint: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """Mask of valid points."""
        return np.isfinite(self.x_mm) & np.isfinite(self.z_mm)


class ProfilerModel:
    """Renders profiles of a scene.

    Args:
        scene: The simulated scene (truth).
        spec: Sensor parameters.
    """

    def __init__(self, scene: Scene, spec: ProfilerSpec | None = None) -> None:
        self.scene = scene
        self.spec = spec or ProfilerSpec()
        self._slopes = self.spec.ray_slopes
        self._seam_inv = {j.sequence: j.seam_pose.inverse().to_matrix() for j in scene.joints}
        self._corners = {}        # of each joint's bounding box in {S}, mm (8, 3)
        for joint in scene.joints:
            lo, hi = joint.bounds_in_seam_mm()
            self._corners[joint.sequence] = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        self._outlines: dict[tuple, tuple[DepositGrid | None, np.ndarray]] = {}
        warm_up()

    def _outline(self, joint, deposit: DepositGrid | None, y_mm: float) -> np.ndarray:
        """:func:`cross_section_segments` of a joint at ``y_mm``, cached.

        The outline changes along the seam only with a taper or from one deposit
        bin (1 mm) to the next, and in time only with the deposit's revision: a
        scan's 5 profiles per bin, each outlined twice (cut and sight lines), share
        one computation (~0.2 ms each with a bead).
        """
        g = joint.groove
        y = min(max(y_mm, 0.0), g.length_mm)
        filled = deposit is not None and not deposit.is_empty()
        key = (joint.sequence, y if g.root_gap_end_mm is not None else None,
               (id(deposit), deposit.revision, int(deposit.y_index(y))) if filled else None)
        cached = self._outlines.get(key)
        if cached is not None and cached[0] is (deposit if filled else None):
            return cached[1]
        if len(self._outlines) > 512:
            self._outlines.clear()
        segments = cross_section_segments(joint, deposit, y)
        segments.setflags(write=False)
        self._outlines[key] = (deposit if filled else None, segments)
        return segments

    def true_hits(self, sensor_pose: Pose,
                  deposits: dict[int, DepositGrid] | None = None) -> Profile:
        """Noise-free first hits of the rays (before occlusion, range and noise).

        Args:
            sensor_pose: The scancontrol frame in base, mm.
            deposits: Deposit grids by joint sequence.

        Returns:
            The profile of exact hits (NaN where a ray hits nothing);
            ``intensity`` holds the cosine of the incidence angle.
        """
        s = self._slopes
        apex = self.spec.apex_z_mm
        n = s.size
        best_t = np.full(n, np.inf)
        cos_inc = np.zeros(n)
        joint_of = np.zeros(n, dtype=np.int64)
        b_h_sc = sensor_pose.to_matrix()
        for joint in self.scene.joints:
            s_h_sc = self._seam_inv[joint.sequence] @ b_h_sc
            segments = self._cut(joint, s_h_sc, deposits)
            if segments is None:
                continue
            # each ray (s t, apex + t) against the cut's segments; the nearest hit wins
            first_hits_into(s, apex, segments, joint.sequence, best_t, cos_inc, joint_of)
        # the table, a horizontal plane in base
        table_hits_into(s, apex, np.ascontiguousarray(b_h_sc[2, :3]), float(b_h_sc[2, 3]),
                        self.scene.table_z_mm, best_t, cos_inc, joint_of)
        z = np.where(np.isfinite(best_t), apex + best_t, np.nan)
        x = s * (z - apex)
        return Profile(x, z, cos_inc, joint_of)

    def _cut(self, joint, s_h_sc: np.ndarray,
             deposits: dict[int, DepositGrid] | None) -> np.ndarray | None:
        """The laser plane's cut of one joint: (M, 4) segments in the scancontrol x-z plane."""
        rot, org = s_h_sc[:3, :3], s_h_sc[:3, 3]
        normal = rot[:, 1]                      # laser plane normal (sensor y) in {S}
        if abs(normal[1]) < 0.05:
            return None                          # line along the seam: not modelled
        side = (self._corners[joint.sequence] - org) @ normal
        if side.min() > 0.0 or side.max() < 0.0:
            return None
        mid_z = joint.groove.thickness_mm / 2.0
        y0 = org[1] - (normal[0] * (0.0 - org[0]) + normal[2] * (mid_z - org[2])) / normal[1]
        deposit = None if deposits is None else deposits.get(joint.sequence)
        segments = cut_in_sensor(self._outline(joint, deposit, y0), np.ascontiguousarray(rot),
                                 np.ascontiguousarray(org), joint.groove.length_mm)
        return segments if segments.shape[0] else None

    def render(self, sensor_pose: Pose, deposits: dict[int, DepositGrid] | None = None,
               rng: np.random.Generator | None = None) -> Profile:
        """A profile as the sensor reports it (occlusion, range, noise, dropouts, outliers).

        Args:
            sensor_pose: True scancontrol frame in base, mm.
            deposits: Deposit grids by joint sequence.
            rng: Random generator for the noise (None: noise-free apart from the
                deterministic effects).

        Returns:
            The profile, NaN where invalid.
        """
        spec = self.spec
        hits = self.true_hits(sensor_pose, deposits)
        x, z = hits.x_mm.copy(), hits.z_mm.copy()
        valid = np.isfinite(z)
        valid &= self._visible(sensor_pose, hits, deposits)
        valid &= hits.intensity >= math.cos(math.radians(spec.max_incidence_deg))
        intensity = np.clip(np.round(1023.0 * np.sqrt(np.clip(hits.intensity, 0.0, 1.0))),
                            0, 1023)
        apex = spec.apex_z_mm
        if rng is not None:
            n = z.size
            z = z + rng.normal(0.0, spec.depth_noise_mm, n)
            outlier = rng.random(n) < spec.outlier_probability
            z = np.where(outlier, z + rng.uniform(-spec.outlier_range_mm,
                                                  spec.outlier_range_mm, n), z)
            valid &= rng.random(n) >= spec.dropout_probability
            x = self._slopes * (z - apex)
        valid &= (z >= spec.z_start_mm) & (z <= spec.z_end_mm)
        if spec.lost_points > 0:
            valid[-spec.lost_points:] = False
        x = np.where(valid, x, np.nan)
        z = np.where(valid, z, np.nan)
        return Profile(x, z, np.where(valid, intensity, 0.0), np.where(valid, hits.joint, -1))

    def _visible(self, sensor_pose: Pose, hits: Profile,
                 deposits: dict[int, DepositGrid] | None) -> np.ndarray:
        """Which hits the receiving optics can see (sight line clear of the workpiece)."""
        visible = np.ones(hits.z_mm.size, dtype=bool)
        b_h_sc = sensor_pose.to_matrix()
        receiver_sc = np.asarray(self.spec.receiver_offset_mm, dtype=float)
        for joint in self.scene.joints:
            s_h_sc = self._seam_inv[joint.sequence] @ b_h_sc
            rot, org = np.ascontiguousarray(s_h_sc[:3, :3]), np.ascontiguousarray(s_h_sc[:3, 3])
            indices, x, y, z = hits_in_seam(hits.joint, joint.sequence, hits.x_mm, hits.z_mm,
                                            rot, org)
            if not indices.size:
                continue
            cam = rot @ receiver_sc + org
            deposit = None if deposits is None else deposits.get(joint.sequence)
            segs = self._outline(joint, deposit, float(np.median(y)))
            # 2D (x, z) sight lines from each hit toward the receiver vs the outline
            blocked = blocked_sight_lines(x, z, float(cam[0]), float(cam[2]),
                                          segs.reshape(-1, 4))
            visible[indices[blocked]] = False
        return visible
