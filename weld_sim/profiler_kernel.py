"""Compiled kernels of the simulated profiler's ray casting (pure; numba).

:mod:`weld_sim.profiler_model` documents the model; these are its two inner
loops, every ray (or sight line) against every segment of a joint's cut.
Written as numpy broadcasts they built (rays x segments) arrays a dozen
times per profile, ~1 ms of a profile's render; compiled loops skip a
segment as soon as one test fails. ``cache=True`` keeps the machine code in
``__pycache__``; :func:`warm_up` compiles (or loads) it before a first profile.

Segments are rows ``[x0, z0, x1, z1]`` in the scancontrol x-z plane (mm) for
:func:`first_hits_into`, in the seam frame's x-z plane for
:func:`blocked_sight_lines`.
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


def warm_up() -> None:
    """Compile (or load from the cache) both kernels: at start, not on a first profile."""
    segments = np.array([[-10.0, 300.0, 10.0, 300.0]])
    slopes = np.linspace(-0.1, 0.1, 4)
    first_hits_into(slopes, -100.0, segments, 1, np.full(4, np.inf), np.zeros(4),
                    np.zeros(4, dtype=np.int64))
    blocked_sight_lines(np.zeros(2), np.zeros(2), 0.0, 1.0, segments)
    segments.setflags(write=False)      # the model's cached outlines are read-only
    blocked_sight_lines(np.zeros(2), np.zeros(2), 0.0, 1.0, segments)
