"""Synthetic laser profiles of a known groove (pure; for tests, benchmarks and demos).

A simple line-triangulation model: the laser fan leaves the sensor origin and
each of its rays records the first surface it hits; a hit counts only if the
camera, looking back along a fixed viewing direction, sees it (occlusion). The
surface is :meth:`weld_core.groove.VGroove.cross_section_polyline`, placed in
the profiler frame with a lateral offset, a stand-off and a tilt about the
seam axis. Noise, dropout bursts and specular outliers are added on request.

Profiler frame as the scanCONTROL driver gives it: x across the laser line,
z the distance from the sensor (growing away from it), mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_core.groove import VGroove


@dataclass(frozen=True)
class ProfilePlacement:
    """Where the groove sits in front of the profiler.

    Attributes:
        seam_x_mm: Lateral position of the root middle, mm.
        standoff_mm: Distance from the sensor to the left top surface, mm.
        tilt_deg: Top-surface tilt about the seam axis, deg, positive when the
            surface rises toward +x (height up = -z).
        fov_mm: Width of the laser line at the stand-off, mm.
        view_deg: Camera viewing direction in the x-(-z) plane, deg from the
            sensor axis (0: straight back up, no lateral occlusion).
        plate_width_mm: Each plate's width from the seam middle, mm.
    """

    seam_x_mm: float = 0.0
    standoff_mm: float = 250.0
    tilt_deg: float = 0.0
    fov_mm: float = 100.0
    view_deg: float = 0.0
    plate_width_mm: float = 150.0


@dataclass(frozen=True)
class ProfileTruth:
    """Ground truth of a synthetic profile (profiler frame, mm, deg)."""

    seam_x_mm: float
    seam_z_mm: float
    top_tilt_deg: float


def _place(groove: VGroove, placement: ProfilePlacement,
           points_sz: np.ndarray) -> np.ndarray:
    """Seam-frame (x, z up) points to profiler (x, h = -z) points."""
    t = math.radians(placement.tilt_deg)
    c, s = math.cos(t), math.sin(t)
    qx = points_sz[:, 0]
    qz = points_sz[:, 1] - groove.thickness_mm
    return np.column_stack((placement.seam_x_mm + qx * c - qz * s,
                            -placement.standoff_mm + qx * s + qz * c))


def profile_truth(groove: VGroove, placement: ProfilePlacement) -> ProfileTruth:
    """Root middle on the back surface and tilt, in the profiler frame."""
    p = _place(groove, placement, np.array([[0.0, 0.0]]))[0]
    return ProfileTruth(float(p[0]), float(-p[1]), placement.tilt_deg)


def _first_hits(origins: np.ndarray, dirs: np.ndarray, seg_a: np.ndarray,
                seg_b: np.ndarray) -> np.ndarray:
    """Ray parameter of the first segment hit per ray (inf for none)."""
    e = seg_b - seg_a                                   # (M, 2)
    w = seg_a[None, :, :] - origins[:, None, :]         # (N, M, 2)
    denom = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        u = (w[..., 0] * dirs[:, None, 1] - w[..., 1] * dirs[:, None, 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf).min(axis=1)


def synthesize_profile(groove: VGroove, placement: ProfilePlacement | None = None, *,
                       n_points: int = 1280, fill_height_mm: float | None = None,
                       noise_mm: float = 0.0, dropout_bursts: int = 0,
                       outlier_fraction: float = 0.0,
                       rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One profile of a groove as a line profiler would record it.

    Args:
        groove: Groove cross-section (its constant section is used).
        placement: Pose of the groove in front of the sensor.
        n_points: Points per profile (rays of the laser fan).
        fill_height_mm: Fill level above the back surface (partly filled groove).
        noise_mm: Gaussian noise on the measured distance, mm (1 sigma).
        dropout_bursts: Number of random runs of 1-12 invalid points.
        outlier_fraction: Fraction of points moved 1-8 mm along their ray
            (specular reflections).
        rng: Random generator (seeded by the caller for repeatable tests).

    Returns:
        ``(x_mm, z_mm)`` in the profiler frame, NaN for invalid points.
    """
    pl = placement or ProfilePlacement()
    rng = rng or np.random.default_rng(0)
    poly = _place(groove, pl, groove.cross_section_polyline(pl.plate_width_mm, fill_height_mm))
    seg_a, seg_b = poly[:-1], poly[1:]
    half = math.atan2(pl.fov_mm / 2.0, pl.standoff_mm)
    phi = np.linspace(-half, half, n_points)
    dirs = np.column_stack((np.sin(phi), -np.cos(phi)))
    t = _first_hits(np.zeros((n_points, 2)), dirs, seg_a, seg_b)
    hits = dirs * t[:, None]
    valid = np.isfinite(t)
    # occlusion: the camera must see the lit point along its viewing direction
    view = math.radians(pl.view_deg)
    v = np.tile([math.sin(view), math.cos(view)], (n_points, 1))
    start = np.where(valid[:, None], hits + 1e-4 * v, 0.0)
    back = _first_hits(start, v, seg_a, seg_b)
    valid &= ~np.isfinite(back)
    if noise_mm > 0:
        t = t + rng.normal(0.0, noise_mm, n_points)
    if outlier_fraction > 0:
        k = rng.random(n_points) < outlier_fraction
        t = np.where(k, t + rng.choice([-1.0, 1.0], n_points) * rng.uniform(1.0, 8.0, n_points), t)
    for _ in range(dropout_bursts):
        i = int(rng.integers(0, n_points))
        valid[i:i + int(rng.integers(1, 13))] = False
    points = dirs * t[:, None]
    x = np.where(valid, points[:, 0], np.nan)
    z = np.where(valid, -points[:, 1], np.nan)
    return x, z
