"""Seam scan: profiles tagged with the TCP pose, start/end detection, robust aggregation (pure).

A scan drives the profiler along the seam; every profile's features are
tagged with the TCP pose at the profile's stamp (interpolated between the two
nearest TCP poses), taken to the base frame through the hand-laser transform
``tHs`` (tcp -> scancontrol), and to a reference frame (the joint frame {W} or
the seam frame the scan ran along).

* Start and end of the specimen: where the bevel height (0 for a profile
  without a groove) steps by more than ``step_mm`` (paper: 5 mm) between
  neighbouring profiles of the 3-tap median-filtered sequence.
* Outliers: each feature's samples outside ``[Q1 - 1.5 IQR, Q3 + 1.5 IQR]`` are
  rejected, for each scan direction on its own; the kept samples of both
  directions are averaged.

Frames and units: positions in mm (base unless named), angles in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.ndimage import median_filter

from weld_core.errors import GeometryError, WeldError
from weld_core.frames import Pose
from weld_core.groove import VGroove
from weld_core.pose_buffer import PoseBuffer, PoseInterpolationError  # noqa: F401 (re-exported)
from weld_laser.profile_features import ProfileFeatures

#: Features aggregated along the seam: name -> ProfileFeatures attribute.
AGGREGATED_FEATURES = {
    'thickness': 'thickness_mm',
    'groove_angle': 'groove_angle_deg',
    'root_gap': 'root_gap_mm',
    'root_face': 'root_face_mm',
    'root_offset': 'root_offset_mm',
    'remaining_area': 'remaining_area_mm2',
    'top_tilt': 'top_tilt_deg',
}


class SeamScanError(WeldError):
    """A seam scan cannot be evaluated (the message says why)."""


@dataclass(frozen=True)
class FeatureStat:
    """One feature aggregated along the seam (unit of the feature).

    Attributes:
        value: Mean of the kept samples (NaN if none).
        spread: Standard deviation of the kept samples.
        samples: Samples kept.
        rejected: Samples rejected by the IQR rule.
    """

    value: float = math.nan
    spread: float = math.nan
    samples: int = 0
    rejected: int = 0


@dataclass(frozen=True)
class TaggedProfile:
    """A profile's features with its pose and its seam point.

    Attributes:
        stamp_s: Profile stamp, s.
        features: Features in the profiler frame.
        tcp_pose: TCP pose in base at the stamp, mm.
        seam_point_mm: Root middle in base, mm (NaN if the profile is invalid).
        line_point_mm: Point of the laser line at the seam stand-off in base, mm
            (where the profile was taken, also for an invalid profile).
        direction: +1 forward scan, -1 backward.
    """

    stamp_s: float
    features: ProfileFeatures
    tcp_pose: Pose
    seam_point_mm: np.ndarray
    line_point_mm: np.ndarray
    direction: int = 1
    tilt_about_y_deg: float = math.nan
    sensor_in_ref: Pose | None = None


@dataclass(frozen=True)
class SeamScanResult:
    """Aggregated groove features of one seam.

    Attributes:
        features: Feature name (see :data:`AGGREGATED_FEATURES`) -> statistic.
        length_mm: Specimen length between the detected start and end, mm
            (the scanned extent if a step was not seen).
        start_point_mm: Root middle at the start of the specimen, base, mm.
        end_point_mm: Root middle at the end of the specimen, base, mm.
        start_detected: A bevel-height step was found at the start (in at
            least one scan direction; the directions that found it give it).
        end_detected: The same at the end.
        seam_path_mm: (N, 3) root middle along the seam (inside the specimen,
            ordered along the seam, lateral and height outliers rejected by the
            IQR rule), base, mm.
        top_tilt_about_y_deg: Mean top-surface tilt about the reference
            frame's Y axis (right-hand rule), deg.
        confidence: 0..1.
        profiles_used: Valid profiles inside the specimen.
    """

    features: dict[str, FeatureStat]
    length_mm: float
    start_point_mm: np.ndarray
    end_point_mm: np.ndarray
    start_detected: bool
    end_detected: bool
    seam_path_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    top_tilt_about_y_deg: float = math.nan
    confidence: float = 0.0
    profiles_used: int = 0


def cross_section_profile(x_mm: np.ndarray, z_mm: np.ndarray,
                          sensor_in_ref: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Project a profile onto the reference frame's cross-section plane (X-Z).

    The laser plane of a torch-mounted profiler is usually oblique to the seam
    (the paper's 10 deg travel angle); measured in it, depths and the groove
    angle are stretched. Projected along the reference Y axis they are the
    true cross-section. The result is a profile of a virtual sensor at the
    real sensor's origin with x along the reference X and z along -Z.

    Args:
        x_mm, z_mm: Profile in the profiler frame, mm.
        sensor_in_ref: The scancontrol frame in the reference frame, mm.

    Returns:
        ``(x_mm, z_mm)`` of the virtual sensor, NaN kept.
    """
    r = sensor_in_ref.rotation
    xs = np.asarray(x_mm, dtype=float)
    zs = np.asarray(z_mm, dtype=float)
    # only the X and Z rows of R (x, 0, z): the Y coordinate is dropped
    return r[0, 0] * xs + r[0, 2] * zs, -(r[2, 0] * xs + r[2, 2] * zs)


def cross_section_point(x_mm: float, z_mm: float, sensor_in_ref: Pose) -> np.ndarray:
    """The point of the laser plane seen at ``(x, z)`` of :func:`cross_section_profile`.

    Returns:
        The point in the reference frame, mm (NaN if the laser plane contains
        the reference Y axis).
    """
    o = sensor_in_ref.position_mm
    r = sensor_in_ref.rotation
    big_x, big_z = o[0] + x_mm, o[2] - z_mm
    n = r[:, 1]                                 # laser plane normal
    if abs(n[1]) < 1e-9:
        return np.full(3, np.nan)
    y = o[1] - (n[0] * (big_x - o[0]) + n[2] * (big_z - o[2])) / n[1]
    return np.array([big_x, y, big_z])


def tag_profile(stamp_s: float, features: ProfileFeatures, tcp_pose: Pose,
                hand_laser: Pose, nominal_z_mm: float, direction: int = 1,
                reference: Pose | None = None) -> TaggedProfile:
    """Take one profile's seam point to base.

    Args:
        stamp_s: Profile stamp, s.
        features: The profile's features: in the profiler frame, or with
            ``reference`` in the virtual cross-section sensor of
            :func:`cross_section_profile`.
        tcp_pose: TCP pose in base at the stamp, mm.
        hand_laser: ``tHs``, the scancontrol frame in the tcp frame, mm.
        nominal_z_mm: Distance used for the laser-line point when the profile
            has no groove, mm.
        direction: +1 forward, -1 backward scan.
        reference: Reference frame in base (see above); it also gives
            ``tilt_about_y_deg``.
    """
    b_h_s = tcp_pose @ hand_laser
    seam = np.full(3, np.nan)
    tilt = math.nan
    if reference is None:
        if features.valid:
            seam = b_h_s.transform_points(
                np.array([features.seam_x_mm, 0.0, features.seam_z_mm]))[0]
        line_z = features.seam_z_mm if features.valid else nominal_z_mm
        line = b_h_s.transform_points(np.array([0.0, 0.0, line_z]))[0]
    else:
        s_in_ref = reference.inverse() @ b_h_s
        if features.valid:
            seam = reference.transform_points(
                cross_section_point(features.seam_x_mm, features.seam_z_mm, s_in_ref))[0]
            # rising toward +X of the reference is a negative turn about its +Y
            tilt = -features.top_tilt_deg
        line_z = features.seam_z_mm if features.valid else nominal_z_mm
        line = reference.transform_points(cross_section_point(0.0, line_z, s_in_ref))[0]
    return TaggedProfile(stamp_s, features, tcp_pose, seam, line, direction, tilt,
                         None if reference is None else reference.inverse() @ b_h_s)


def profiles_in_legs(profiles: Sequence[TaggedProfile],
                     legs: Sequence[tuple[float, float, int]]) -> list[TaggedProfile]:
    """The profiles taken while the scan's legs moved, each with its leg's direction.

    The legs are told apart by the robot's own account of each move (the cycle
    its path started and the one it ended), so a profile taken while the robot
    rested between legs, however long that rest lasted, belongs to none.

    Args:
        profiles: Tagged profiles, any order.
        legs: (start s, end s, direction) of each leg, in the profiles' clock.

    Returns:
        The profiles within a leg (inclusive), in stamp order.
    """
    kept = []
    for profile in sorted(profiles, key=lambda t: t.stamp_s):
        for start_s, end_s, direction in legs:
            if start_s <= profile.stamp_s <= end_s:
                kept.append(profile if profile.direction == direction else
                            replace(profile, direction=direction))
                break
    return kept


def iqr_keep(values: np.ndarray, k: float = 1.5) -> np.ndarray:
    """Mask of the values inside ``[Q1 - k IQR, Q3 + k IQR]`` (NaN never kept)."""
    v = np.asarray(values, dtype=float)
    finite = np.isfinite(v)
    if finite.sum() < 4:
        return finite
    q1, q3 = np.percentile(v[finite], [25.0, 75.0])
    iqr = q3 - q1
    return finite & (v >= q1 - k * iqr) & (v <= q3 + k * iqr)


def aggregate_feature(values: np.ndarray, directions: np.ndarray) -> FeatureStat:
    """IQR rejection per scan direction, then mean and spread of the kept samples."""
    v = np.asarray(values, dtype=float)
    dirs = np.asarray(directions)
    keep = np.zeros(v.size, dtype=bool)
    for d in np.unique(dirs):
        sel = dirs == d
        keep[sel] = iqr_keep(v[sel])
    finite = int(np.isfinite(v).sum())
    kept = v[keep]
    if kept.size == 0:
        return FeatureStat(samples=0, rejected=finite)
    return FeatureStat(float(kept.mean()), float(kept.std()), int(kept.size),
                       finite - int(kept.size))


def _edges(bevel_mm: np.ndarray, plateau_mm: float, step_mm: float,
           thickness_mm: np.ndarray | None = None,
           tolerance_mm: float = 1.0, y_mm: np.ndarray | None = None,
           anchor_y_mm: float = 0.0,
           min_split_mm: float = 25.0) -> tuple[int | None, int | None]:
    """Indices of the first and last full profile of the specimen in a bevel sequence.

    A profile is on the specimen when its bevel height (and its thickness,
    where measured) is within ``tolerance_mm`` of the median; an edge exists
    where the 3-tap median-filtered sequence steps from more than ``step_mm``
    below the plateau (the paper's 5 mm rule) onto it. Profiles cut partly by
    an oblique laser plane at an end face (which see the table through the
    gap, or lose part of a wall) are thus not counted as full ones. Where the
    scan crosses several specimens (joints laid in line), the full profiles
    fall into runs split where one unbroken stretch of stepped-down profiles
    spans ``min_split_mm`` (the gap between two specimens); the specimen is the
    run nearest ``anchor_y_mm`` (positions ``y_mm``, sorted; default: the
    profile index). Short filled stretches inside one joint (a tack weld, a
    pass's start and end blobs) do not split it, however far apart.
    """
    if plateau_mm <= step_mm or bevel_mm.size < 2:
        return None, None
    f = median_filter(bevel_mm, size=3, mode='nearest') if bevel_mm.size >= 3 else bevel_mm
    on = np.abs(bevel_mm - plateau_mm) < tolerance_mm
    if thickness_mm is not None and np.isfinite(thickness_mm).any():
        typical = float(np.median(thickness_mm[on & np.isfinite(thickness_mm)])) \
            if (on & np.isfinite(thickness_mm)).any() else math.nan
        if math.isfinite(typical):
            on &= ~(np.abs(thickness_mm - typical) >= tolerance_mm)   # NaN thickness passes
    if not on.any():
        return None, None
    full = np.flatnonzero(on)
    low = f < plateau_mm - step_mm
    y = np.arange(bevel_mm.size, dtype=float) if y_mm is None else np.asarray(y_mm, float)
    # two specimens where, between consecutive full profiles, one unbroken stretch of
    # stepped-down profiles spans at least min_split_mm: lost profiles (none seen) or
    # short stretches of filled or spattered ones inside one specimen (two blobs 60 mm
    # apart read as one 60 mm gap cut a joint to its first 4 mm) must not split it
    breaks = []
    for n, (a, b) in enumerate(zip(full[:-1], full[1:])):
        lows = np.flatnonzero(low[a + 1:b]) + a + 1
        if lows.size == 0:
            continue
        stretches = np.split(lows, np.flatnonzero(np.diff(lows) > 1) + 1)
        if max(y[r[-1]] - y[r[0]] for r in stretches) >= min_split_mm:
            breaks.append(n)
    runs = np.split(full, np.asarray(breaks, dtype=int) + 1)
    run = min(runs, key=lambda r: max(y[r[0]] - anchor_y_mm, anchor_y_mm - y[r[-1]], 0.0))
    first, last = int(run[0]), int(run[-1])
    start = first if first > 0 and f[:first].min() < plateau_mm - step_mm else None
    end = last if last < f.size - 1 and f[last + 1:].min() < plateau_mm - step_mm else None
    return start, end


def _y_extreme(profile: TaggedProfile, depths_mm: tuple[float, float], fallback: float,
               pick) -> float:
    """Along-seam extreme of a profile's cross-section between top and root, mm.

    An oblique laser plane cuts the top surface and the root at different Y;
    a profile shows the whole groove only when both lie on the specimen, so
    the end face lies between the extreme Y of the last full profile and of
    the next one.
    """
    if profile.sensor_in_ref is None or not all(math.isfinite(z) for z in depths_mm):
        return fallback
    ys = [cross_section_point(0.0, z, profile.sensor_in_ref)[1] for z in depths_mm]
    if not all(math.isfinite(v) for v in ys):
        return fallback
    return float(pick(ys))


def _line_y(profile: TaggedProfile, depth_mm: float, inv_reference: Pose) -> float:
    """Along-seam coordinate of a profile's laser line at a common depth, mm."""
    if profile.sensor_in_ref is not None and math.isfinite(depth_mm):
        y = cross_section_point(0.0, depth_mm, profile.sensor_in_ref)[1]
        if math.isfinite(y):
            return float(y)
    return float(inv_reference.transform_points(profile.line_point_mm)[0, 1])


def tilt_about_y_deg(features: ProfileFeatures, tcp_pose: Pose, hand_laser: Pose,
                     reference: Pose) -> float:
    """A profile's top-surface tilt as a rotation about the reference frame's Y axis, deg.

    The top surface's direction across the laser line in the profiler frame
    is ``(cos t, 0, -sin t)`` (``t`` = ``top_tilt_deg``, height = -z); in the
    reference frame a surface turned by ``b`` about +Y runs along
    ``(cos b, 0, -sin b)``.
    """
    t = math.radians(features.top_tilt_deg)
    v_s = np.array([math.cos(t), 0.0, -math.sin(t)])
    rotation = reference.rotation.T @ (tcp_pose @ hand_laser).rotation
    v = rotation @ v_s
    if v[0] < 0:
        v = -v
    return math.degrees(math.atan2(-v[2], v[0]))


def thin_profiles(profiles: Sequence[TaggedProfile], spacing_mm: float,
                  reference: Pose) -> list[TaggedProfile]:
    """Keep one profile per ``spacing_mm`` along the reference Y, per scan direction.

    Args:
        profiles: Tagged profiles in the order they were taken.
        spacing_mm: Distance between kept profiles, mm (<= 0 keeps all).
        reference: Frame whose Y is the scan direction, base, mm.
    """
    if spacing_mm <= 0.0:
        return list(profiles)
    inv = reference.inverse()
    kept: list[TaggedProfile] = []
    last: dict[int, float] = {}
    for p in profiles:
        y = float(inv.transform_points(p.line_point_mm)[0, 1])
        if p.direction not in last or abs(y - last[p.direction]) >= spacing_mm - 1e-6:
            kept.append(p)
            last[p.direction] = y
    return kept


def evaluate_scan(profiles: Sequence[TaggedProfile], reference: Pose,
                  hand_laser: Pose, step_mm: float = 5.0,
                  min_profiles: int = 5, feature_spacing_mm: float = 0.0,
                  anchor_y_mm: float = 0.0) -> SeamScanResult:
    """Aggregate a scan (one or both directions) into the groove features of the seam.

    Args:
        profiles: Tagged profiles of all scan directions, each direction in
            the order it was taken.
        reference: Frame whose +Y is the scan direction (the seam or joint
            frame in base), mm.
        hand_laser: ``tHs`` (for the tilt about Y).
        step_mm: Bevel-height step that marks the specimen's start and end, mm.
        min_profiles: Fewest valid profiles inside the specimen.
        feature_spacing_mm: Profile spacing of the feature statistics (the
            paper: 1 mm); the start and end use every profile, so their
            resolution is the sensor's, not this spacing.
        anchor_y_mm: A point on this specimen along the reference's +Y, mm
            (e.g. the touch point); where the scan crosses several specimens
            in line, the one nearest it is measured.

    Returns:
        The aggregated features, the start/end points, length and seam path.

    Raises:
        SeamScanError: Too few valid profiles, or no profiles at all.
    """
    if not profiles:
        raise SeamScanError('the scan recorded no profiles')
    inside: list[TaggedProfile] = []
    # edges seen, per direction; the scanned extent where a direction saw none
    starts, ends, start_fallback, end_fallback = [], [], [], []
    inv = reference.inverse()
    valid = [p for p in profiles if p.features.valid]
    # the typical cross-section: depth of the top surface and bevel height
    plateau = float(np.median([p.features.bevel_height_mm for p in valid])) if valid else 0.0
    root_z = float(np.median([p.features.seam_z_mm for p in valid])) if valid else math.nan
    depth = np.array([p.features.thickness_mm if math.isfinite(p.features.thickness_mm)
                      else p.features.bevel_height_mm for p in valid])
    top_z = root_z - float(np.median(depth)) if valid else math.nan
    mid_z = top_z + 0.5 * plateau
    for direction in sorted({p.direction for p in profiles}):
        seq = [p for p in profiles if p.direction == direction]
        # along-seam coordinate of each profile in the reference frame, all at the
        # same depth (an oblique laser plane meets a deeper table further along)
        y = np.array([_line_y(p, mid_z, inv) for p in seq])
        order = np.argsort(y, kind='stable')
        seq = [seq[i] for i in order]
        y = y[order]
        bevel = np.array([p.features.bevel_height_mm if p.features.valid else 0.0 for p in seq])
        bevel = np.nan_to_num(bevel, nan=0.0)
        thickness = np.array([p.features.thickness_mm if p.features.valid else math.nan
                              for p in seq])
        i0, i1 = _edges(bevel, plateau, step_mm, thickness, y_mm=y, anchor_y_mm=anchor_y_mm)
        lo = i0 if i0 is not None else 0
        hi = i1 if i1 is not None else len(seq) - 1
        if hi < lo:
            continue
        depths = (root_z, top_z)
        if i0 is not None:
            starts.append(0.5 * (_y_extreme(seq[lo - 1], depths, y[lo - 1], min)
                                 + _y_extreme(seq[lo], depths, y[lo], min)))
        else:
            start_fallback.append(y[lo])
        if i1 is not None:
            ends.append(0.5 * (_y_extreme(seq[hi], depths, y[hi], max)
                               + _y_extreme(seq[hi + 1], depths, y[hi + 1], max)))
        else:
            end_fallback.append(y[hi])
        inside += [p for p in thin_profiles(seq[lo:hi + 1] if direction > 0 else
                                            seq[lo:hi + 1][::-1], feature_spacing_mm, reference)
                   if p.features.valid]
    if len(inside) < min_profiles:
        raise SeamScanError(f'only {len(inside)} valid profiles on the specimen '
                            f'(need {min_profiles})')
    dirs = np.array([p.direction for p in inside])
    stats = {name: aggregate_feature(np.array([getattr(p.features, attr) for p in inside]),
                                     dirs)
             for name, attr in AGGREGATED_FEATURES.items()}
    seam = np.array([p.seam_point_mm for p in inside])
    local = inv.transform_points(seam)
    order = np.argsort(local[:, 1], kind='stable')
    seam, local = seam[order], local[order]
    # robust straight seam line through the root middles: x, z as functions of y
    keep = iqr_keep(local[:, 0]) & iqr_keep(local[:, 2])
    a = np.column_stack((local[keep, 1], np.ones(int(keep.sum()))))
    cx, *_ = np.linalg.lstsq(a, local[keep, 0], rcond=None)
    cz, *_ = np.linalg.lstsq(a, local[keep, 2], rcond=None)
    # a direction that saw an edge wins over one that only ran out of profiles
    start_found, end_found = bool(starts), bool(ends)
    y_start = float(np.mean(starts)) if starts else float(min(start_fallback))
    y_end = float(np.mean(ends)) if ends else float(max(end_fallback))

    def on_line(yv: float) -> np.ndarray:
        return reference.transform_points(np.array([cx[0] * yv + cx[1], yv,
                                                    cz[0] * yv + cz[1]]))[0]

    tilts = np.array([p.tilt_about_y_deg if math.isfinite(p.tilt_about_y_deg) else
                      tilt_about_y_deg(p.features, p.tcp_pose, hand_laser, reference)
                      for p in inside])
    tilt_keep = iqr_keep(tilts)
    confidence = float(np.median([p.features.confidence for p in inside]))
    if not (start_found and end_found):
        confidence *= 0.8
    return SeamScanResult(
        features=stats, length_mm=float(np.linalg.norm(on_line(y_end) - on_line(y_start))),
        start_point_mm=on_line(y_start), end_point_mm=on_line(y_end),
        start_detected=start_found, end_detected=end_found, seam_path_mm=seam[keep],
        top_tilt_about_y_deg=float(tilts[tilt_keep].mean()) if tilt_keep.any() else math.nan,
        confidence=confidence, profiles_used=len(inside))


def measured_groove(result: SeamScanResult, min_samples: int = 5) -> VGroove | None:
    """The empty groove a scan measured (the reference of later re-scans of the fill).

    Returns:
        The groove from the aggregated thickness, angle, gap and root face, or
        None when the scan did not see the backing in ``min_samples`` profiles
        (a filled or zero-gap groove) or the values make no groove.
    """
    f = result.features
    need = ('thickness', 'groove_angle', 'root_gap', 'root_face')
    if any(f[k].samples < min_samples or not math.isfinite(f[k].value) for k in need):
        return None
    try:
        return VGroove(f['thickness'].value, f['groove_angle'].value,
                       max(f['root_gap'].value, 0.0), max(f['root_face'].value, 0.0))
    except GeometryError:
        return None


def scan_waypoints(seam_frame: Pose, scan_length_mm: float, standoff_pose: Pose,
                   both_directions: bool = True) -> list[Pose]:
    """TCP targets of a scan along +Y of a seam frame (and back).

    Args:
        seam_frame: Start of the scan in base, Y along the seam, mm.
        scan_length_mm: Distance along +Y, mm.
        standoff_pose: TCP pose relative to a point of the seam line
            (orientation and stand-off), mm.
        both_directions: Add the way back to the start.

    Returns:
        TCP poses in base: the end (and the start again).
    """
    if not scan_length_mm > 0:
        raise SeamScanError(f'scan length {scan_length_mm} mm must be > 0')
    along = Pose(np.array([0.0, scan_length_mm, 0.0]))
    targets = [seam_frame @ along @ standoff_pose]
    if both_directions:
        targets.append(seam_frame @ standoff_pose)
    return targets
