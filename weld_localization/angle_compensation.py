"""Angle compensation of the joint frame from laser inspection (pure; paper Algorithms 2, 3).

The localised joint frame {W} (QR code) is off by the marker placement and the
vision error. The laser measures the seam centre at the start and end of the
specimen (and optionally in between); those points, and the top-surface tilt
the profiler sees, give three corrections:

* about Z of {W}: the seam's direction in the X-Y plane of {W}
  (``error_about_z_deg = atan2(-dx, dy)``; the paper's Algorithm 2);
* about X of the Z-corrected frame: the seam's rise in Y-Z at a constant
  stand-off (``error_about_x_deg = atan2(dz, hypot(dx, dy))``; Algorithm 3);
* about Y (the seam axis): the top-surface tilt measured by the profiler's
  own triangulation.

Sign conventions (right-hand rule, degrees): a positive ``error_about_z_deg``
turns the seam's +Y toward -X of {W}; a positive ``error_about_x_deg`` turns
+Y toward +Z (the seam rises toward its end); a positive
``error_about_y_deg`` turns the plate's +X toward -Z (the surface falls
toward +X). The corrected seam frame is
``S = W @ Rz(error_about_z) @ Rx(error_about_x) @ Ry(error_about_y)`` with its
origin at the measured start point: its Y axis runs exactly from the start
point to the end point.

The paper writes Algorithms 2 and 3 as ``theta = atan(|slope|)`` and a sign
branch on the slope; :func:`paper_algorithm_2` and :func:`paper_algorithm_3`
keep that form for comparison. Algorithm 2 updates the torch angle A with
``-atan(slope_xy)`` (equal to our ``error_about_z``). Algorithm 3 updates the
torch angle C with ``-atan(slope_yz)``: the torch's C is measured about the
torch's own X axis, which with A = 90 deg, B = 80 deg points against {W}'s
rise, so the frame rotation about {W}'s X is ``+atan(slope_yz)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import Pose, homogeneous, rotation_x, rotation_y, rotation_z


class CompensationError(WeldError, ValueError):
    """The inspection points cannot give a correction (the message says why)."""


@dataclass(frozen=True)
class Compensation:
    """Result of the angle compensation.

    Attributes:
        seam_frame: Corrected seam frame in base (mm): origin at the start
            point, Y along the seam, Z out of the top surface.
        error_about_z_deg: Rotation about Z of {W}, deg.
        error_about_x_deg: Rotation about X of the Z-corrected frame, deg.
        error_about_y_deg: Rotation about the seam axis, deg.
        seam_length_mm: Distance from the first to the last point, mm.
    """

    seam_frame: Pose
    error_about_z_deg: float
    error_about_x_deg: float
    error_about_y_deg: float
    seam_length_mm: float


def paper_algorithm_2(phi_deg: float, x_start_mm: float, x_end_mm: float,
                      y_start_mm: float, y_end_mm: float) -> float:
    """The paper's Algorithm 2 as written: corrected angle A about Z, deg.

    Args:
        phi_deg: Angle A before correction, deg.
        x_start_mm, x_end_mm, y_start_mm, y_end_mm: Seam-centre X-Y at the start
            and end of the specimen in {W}, mm.
    """
    slope = (x_end_mm - x_start_mm) / (y_end_mm - y_start_mm)
    theta = math.degrees(math.atan(abs(slope)))
    return phi_deg + theta if slope < 0 else phi_deg - theta


def paper_algorithm_3(psi_deg: float, z_start_mm: float, z_end_mm: float,
                      y_start_mm: float, y_end_mm: float) -> float:
    """The paper's Algorithm 3 as written: corrected torch angle C, deg.

    Args:
        psi_deg: Angle C before correction, deg.
        z_start_mm, z_end_mm, y_start_mm, y_end_mm: TCP Y-Z at the start and end
            of the specimen in {W} at a constant stand-off, mm.
    """
    slope = (z_end_mm - z_start_mm) / (y_end_mm - y_start_mm)
    theta = math.degrees(math.atan(abs(slope)))
    return psi_deg + theta if slope < 0 else psi_deg - theta


def signed_error_about_z_deg(dx_mm: float, dy_mm: float) -> float:
    """Algorithm 2 in signed form: rotation about Z of {W} that aligns +Y with (dx, dy), deg.

    Equals ``paper_algorithm_2(0, 0, dx, 0, dy)`` for ``dy > 0``.
    """
    return math.degrees(math.atan2(-dx_mm, dy_mm))


def signed_error_about_x_deg(dz_mm: float, dy_mm: float) -> float:
    """Algorithm 3 in signed form: rotation about X that turns +Y up by (dy, dz), deg.

    Equals ``-paper_algorithm_3(0, 0, dz, 0, dy)`` for ``dy > 0`` (see the
    module docstring for the sign of the torch's C).
    """
    return math.degrees(math.atan2(dz_mm, dy_mm))


def compensate(joint_frame: Pose, seam_points_base_mm: np.ndarray,
               top_tilt_about_y_deg: float = 0.0,
               max_correction_deg: float = 20.0) -> Compensation:
    """Correct the joint frame from the seam centre measured along the seam.

    Args:
        joint_frame: {W} in base (mm) from localisation.
        seam_points_base_mm: (N, 2..) ordered start -> end, N >= 2: seam centre
            (TCP at the seam middle, or the root middle) in base, mm. With
            more than two points (start, middle, end) the line is fitted by
            least squares.
        top_tilt_about_y_deg: Top-surface tilt about the seam axis in the
            convention of the module docstring, deg.
        max_correction_deg: Larger corrections are refused as implausible.

    Returns:
        The corrected seam frame and the three angle errors.

    Raises:
        CompensationError: Fewer than two points, non-finite values, points
            too close together, a seam running backwards along {W}'s Y, or a
            correction above ``max_correction_deg``.
    """
    pts = np.asarray(seam_points_base_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 3:
        raise CompensationError(f'need at least two 3-D seam points, got shape {pts.shape}')
    if not np.all(np.isfinite(pts)) or not math.isfinite(top_tilt_about_y_deg):
        raise CompensationError('seam points and tilt must be finite')
    local = joint_frame.inverse().transform_points(pts)       # into {W}
    direction = local[-1] - local[0]
    if pts.shape[0] > 2:
        # least-squares line through all points, oriented start -> end
        _, _, vt = np.linalg.svd(local - local.mean(axis=0))
        direction = vt[0] if np.dot(vt[0], direction) >= 0 else -vt[0]
    length = float(np.linalg.norm(local[-1] - local[0]))
    if length < 10.0:
        raise CompensationError(f'start and end points are only {length:.1f} mm apart '
                                '(need >= 10 mm)')
    dx, dy, dz = (float(v) for v in direction)
    if dy <= 0.0:
        raise CompensationError(f'the seam runs along -Y of the joint frame (dy = {dy:.1f} mm): '
                                'start and end swapped, or the frame is wrong')
    ez = signed_error_about_z_deg(dx, dy)
    ex = signed_error_about_x_deg(dz, math.hypot(dx, dy))
    ey = float(top_tilt_about_y_deg)
    for name, value in (('about Z', ez), ('about X', ex), ('about Y', ey)):
        if abs(value) > max_correction_deg:
            raise CompensationError(f'correction {name} of {value:.2f} deg exceeds '
                                    f'{max_correction_deg} deg')
    rotation = rotation_z(ez) @ rotation_x(ex) @ rotation_y(ey)
    seam = joint_frame @ Pose.from_matrix(homogeneous(rotation, local[0]))
    return Compensation(seam, ez, ex, ey, length)
