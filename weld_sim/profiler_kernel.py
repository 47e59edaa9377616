"""Compiled kernels of the simulated profiler's ray casting (pure; numba).

:mod:`weld_sim.profiler_model` documents the model; these are its two inner
loops, every ray (or sight line) against every segment of a joint's cut.
Written as numpy broadcasts they built (rays x segments) arrays a dozen
times per profile, ~1 ms of a profile's render; compiled loops skip a
segment as soon as one test fails. ``cache=True`` keeps the machine code in
``__pycache__``; :func:`warm_up` compiles (or loads) it before a first profile.

Segments are rows ``[x0, z0, x1, z1]`` in the scancontrol x-z plane (mm) for
:func:`first_hits_into`, in the seam frame's x-z plane for
:func:`blocked_sight_lines`. The small steps around them (the laser plane's
cut of an outline, the table, the hits back in the seam frame) are compiled
too: as numpy calls on a few dozen segments each cost more in the call than
in the arithmetic, ~0.2 ms of a profile together.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: numpy's error model: a division by zero gives inf/NaN, which the range tests reject.
_jit = njit(cache=True, error_model='numpy')


@_jit
def first_hits_into(slopes: np.ndarray, apex_z_mm: float, segments: np.ndarray,
                    joint_sequence: int, best_t: np.ndarray, cos_incidence: np.ndarray,
                    joint_of: np.ndarray) -> None:
    """Lower the first hit of each ray of the fan where a segment lies nearer.

    Ray ``i`` runs from the apex ``(0, apex_z_mm)`` along ``(slopes[i], 1)``;
    its parameter ``t`` is the depth below the apex. Where a segment is hit
    at ``0 < t < best_t[i]``, ``best_t``, the cosine of the incidence angle
    and ``joint_of`` (= ``joint_sequence``) are updated in place; among equal
    distances the first segment wins.

    Args:
        slopes: dx/dz of each ray, (N,).
        apex_z_mm: z of the fan's apex, mm.
        segments: (S, 4) segments ``[x0, z0, x1, z1]``, mm.
        joint_sequence: Joint the segments belong to.
        best_t: Nearest hit so far per ray, mm (inf: none); updated.
        cos_incidence: Cosine between ray and the hit segment's normal; updated.
        joint_of: Joint of the hit per ray; updated.
    """
    n_segments = segments.shape[0]
    for i in range(slopes.size):
        s = slopes[i]
        ray_length = math.sqrt(s * s + 1.0)
        nearest = best_t[i]
        hit = -1
        for k in range(n_segments):
            px, pz = segments[k, 0], segments[k, 1]
            ex, ez = segments[k, 2] - px, segments[k, 3] - pz
            denom = s * ez - ex
            if denom == 0.0:
                continue
            u = (px - s * (pz - apex_z_mm)) / denom
            if u < 0.0 or u > 1.0:
                continue
            t = pz - apex_z_mm + u * ez
            if t > 0.0 and t < nearest:
                nearest = t
                hit = k
        if hit >= 0:
            ex = segments[hit, 2] - segments[hit, 0]
            ez = segments[hit, 3] - segments[hit, 1]
            length = math.sqrt(ex * ex + ez * ez)
            best_t[i] = nearest
            cos_incidence[i] = abs(-ez / length * s + ex / length) / ray_length
            joint_of[i] = joint_sequence


@_jit
def blocked_sight_lines(hit_x_mm: np.ndarray, hit_z_mm: np.ndarray, receiver_x_mm: float,
                        receiver_z_mm: float, segments: np.ndarray) -> np.ndarray:
    """Which sight lines from the hits to the receiver cross a segment.

    The line from hit ``i`` to the receiver is blocked where it meets a
    segment beyond 0.05 mm from the hit (so that the hit's own segment does
    not count) and before the receiver.

    Args:
        hit_x_mm: x of each hit, mm (H,).
        hit_z_mm: z of each hit, mm (H,).
        receiver_x_mm: x of the receiving optics, mm.
        receiver_z_mm: z of the receiving optics, mm.
        segments: (S, 4) segments ``[x0, z0, x1, z1]``, mm.

    Returns:
        (H,) True where the receiver cannot see the hit.
    """
    blocked = np.zeros(hit_x_mm.size, dtype=np.bool_)
    n_segments = segments.shape[0]
    for i in range(hit_x_mm.size):
        hx, hz = hit_x_mm[i], hit_z_mm[i]
        dx, dz = receiver_x_mm - hx, receiver_z_mm - hz
        eps = 0.05 / max(math.sqrt(dx * dx + dz * dz), 1e-9)
        for k in range(n_segments):
            px, pz = segments[k, 0], segments[k, 1]
            ex, ez = segments[k, 2] - px, segments[k, 3] - pz
            denom = dx * ez - dz * ex
            if denom == 0.0:
                continue
            wx, wz = px - hx, pz - hz
            along_sight = (wx * ez - wz * ex) / denom
            if along_sight <= eps or along_sight > 1.0:
                continue
            along_segment = (wx * dz - wz * dx) / denom
            if 0.0 <= along_segment <= 1.0:
                blocked[i] = True
                break
    return blocked


@_jit
def cut_in_sensor(outline: np.ndarray, rotation: np.ndarray, origin_mm: np.ndarray,
                  length_mm: float) -> np.ndarray:
    """The laser plane's cut of a joint's outline, in the scancontrol x-z plane.

    Each outline segment (in the x-z plane of the seam frame {S}) is an edge of
    the extrusion along y; it meets the laser plane at one y per vertex. The
    cut is clipped to the joint's length (0 <= y <= length) and expressed in
    the scancontrol frame.

    Args:
        outline: (S, 2, 2) segments ``[[x0, z0], [x1, z1]]`` in {S}, mm.
        rotation: Rotation of the scancontrol frame in {S} (3, 3); its y column is
            the laser plane's normal (not along the seam: ``|rotation[1, 1]| > 0``).
        origin_mm: Origin of the scancontrol frame in {S}, mm (3,).
        length_mm: Length of the joint along y, mm.

    Returns:
        (M, 4) segments ``[x0, z0, x1, z1]`` in the scancontrol x-z plane, mm
        (M <= S: the parts within the length only).
    """
    nx, ny, nz = rotation[0, 1], rotation[1, 1], rotation[2, 1]
    ox, oy, oz = origin_mm[0], origin_mm[1], origin_mm[2]
    out = np.empty((outline.shape[0], 4))
    m = 0
    for k in range(outline.shape[0]):
        ax, az = outline[k, 0, 0], outline[k, 0, 1]
        bx, bz = outline[k, 1, 0], outline[k, 1, 1]
        ay = oy - (nx * (ax - ox) + nz * (az - oz)) / ny
        by = oy - (nx * (bx - ox) + nz * (bz - oz)) / ny
        dy = by - ay
        if abs(dy) > 1e-12:
            t0 = (0.0 - ay) / dy
            t1 = (length_mm - ay) / dy
            lo = min(max(max(0.0, min(t0, t1)), 0.0), 1.0)
            hi = min(max(min(1.0, max(t0, t1)), 0.0), 1.0)
        else:
            lo = 0.0
            hi = 1.0 if 0.0 <= ay <= length_mm else 0.0
        if not hi - lo > 1e-9:
            continue
        for end, f in ((0, lo), (1, hi)):
            px = ax + f * (bx - ax) - ox
            py = ay + f * dy - oy
            pz = az + f * (bz - az) - oz
            out[m, 2 * end] = px * rotation[0, 0] + py * rotation[1, 0] + pz * rotation[2, 0]
            out[m, 2 * end + 1] = px * rotation[0, 2] + py * rotation[1, 2] + pz * rotation[2, 2]
        m += 1
    return out[:m]


@_jit
def table_hits_into(slopes: np.ndarray, apex_z_mm: float, rotation_z_row: np.ndarray,
                    origin_z_mm: float, table_z_mm: float, best_t: np.ndarray,
                    cos_incidence: np.ndarray, joint_of: np.ndarray) -> None:
    """Lower the first hit of each ray where the table (a horizontal plane in base) is nearer.

    Args:
        slopes: dx/dz of each ray, (N,).
        apex_z_mm: z of the fan's apex in the scancontrol frame, mm.
        rotation_z_row: Row z of the scancontrol frame's rotation in base (3,).
        origin_z_mm: z of the scancontrol origin in base, mm.
        table_z_mm: Height of the table in base, mm.
        best_t, cos_incidence, joint_of: As :func:`first_hits_into`; a table
            hit has joint 0.
    """
    apex_base_z = origin_z_mm + rotation_z_row[2] * apex_z_mm
    for i in range(slopes.size):
        dz = rotation_z_row[0] * slopes[i] + rotation_z_row[2]
        t = (table_z_mm - apex_base_z) / dz
        if t > 0.0 and t < best_t[i] and math.isfinite(t):
            best_t[i] = t
            cos_incidence[i] = abs(dz) / math.hypot(slopes[i], 1.0)
            joint_of[i] = 0


@_jit
def hits_in_seam(joint_of: np.ndarray, joint_sequence: int, x_mm: np.ndarray, z_mm: np.ndarray,
                 rotation: np.ndarray, origin_mm: np.ndarray) -> tuple:
    """The valid hits on one joint, in the seam frame {S}.

    Args:
        joint_of: Joint of each hit (N,).
        joint_sequence: The joint.
        x_mm, z_mm: Hits in the scancontrol x-z plane, mm (N,); NaN where none.
        rotation: Rotation of the scancontrol frame in {S} (3, 3).
        origin_mm: Its origin in {S}, mm (3,).

    Returns:
        (indices, x, y, z): the hits' indices into the profile and their
        coordinates in {S}, mm, each (H,).
    """
    count = 0
    for i in range(joint_of.size):
        if joint_of[i] == joint_sequence and math.isfinite(z_mm[i]):
            count += 1
    indices = np.empty(count, dtype=np.int64)
    xs, ys, zs = np.empty(count), np.empty(count), np.empty(count)
    m = 0
    for i in range(joint_of.size):
        if joint_of[i] == joint_sequence and math.isfinite(z_mm[i]):
            hx, hz = x_mm[i], z_mm[i]
            indices[m] = i
            xs[m] = rotation[0, 0] * hx + rotation[0, 2] * hz + origin_mm[0]
            ys[m] = rotation[1, 0] * hx + rotation[1, 2] * hz + origin_mm[1]
            zs[m] = rotation[2, 0] * hx + rotation[2, 2] * hz + origin_mm[2]
            m += 1
    return indices, xs, ys, zs


def warm_up() -> None:
    """Compile (or load from the cache) both kernels: at start, not on a first profile."""
    segments = np.array([[-10.0, 300.0, 10.0, 300.0]])
    slopes = np.linspace(-0.1, 0.1, 4)
    first_hits_into(slopes, -100.0, segments, 1, np.full(4, np.inf), np.zeros(4),
                    np.zeros(4, dtype=np.int64))
    blocked_sight_lines(np.zeros(2), np.zeros(2), 0.0, 1.0, segments)
    segments.setflags(write=False)      # the model's cached outlines are read-only
    blocked_sight_lines(np.zeros(2), np.zeros(2), 0.0, 1.0, segments)
    outline = np.array([[[-10.0, 0.0], [10.0, 0.0]]])
    rotation, origin = np.eye(3)[:, [0, 2, 1]].copy(), np.array([0.0, 5.0, 100.0])
    cut_in_sensor(outline, rotation, origin, 10.0)
    outline.setflags(write=False)
    cut_in_sensor(outline, rotation, origin, 10.0)
    table_hits_into(slopes, -100.0, np.array([0.0, 0.0, -1.0]), 300.0, 0.0, np.full(4, np.inf),
                    np.zeros(4), np.zeros(4, dtype=np.int64))
    hits_in_seam(np.ones(4, dtype=np.int64), 1, np.zeros(4), np.ones(4), rotation, origin)
