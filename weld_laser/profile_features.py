"""Groove features of one laser profile of a single-sided V-groove (pure).

Input: one profile as the scanCONTROL driver gives it, ``x`` across the laser
line and ``z`` the distance from the sensor (growing away from it), mm, in the
profiler frame, NaN (or inf) for invalid points, in sensor column order.

Method (no decision rests on a single point):

1. ROI anchored to the top surface: robust lines through the two ends of the
   profile (the plates' top surfaces) with a shared slope; their slope is the
   top-surface tilt about the seam axis. Everything is then measured in the
   levelled frame, depth ``d`` below the left top surface.
2. The groove is the longest run of the 5-tap median-filtered profile below
   the top surfaces; a run touching either end of the profile means the groove
   is wider than the field of view.
3. Each bevel wall gets an orthogonal (total least squares) line fitted with
   Tukey-biweight iterative reweighting; the groove angle is the angle between
   them. Each wall ends at its root-face corner, the last point of its inlier
   run; the corners give the root gap and the bevel height.
4. Between the corners: the backing, seen through the gap, a root face below
   the corners (empty groove: thickness = backing depth, root face =
   thickness - bevel height); or a fill surface level with the wall ends
   (partly filled groove: fill level, and the remaining area integrated from
   the measured profile). With zero gap the backing is invisible: thickness
   and root face are reported as NaN with zero confidence.

Sign conventions: ``top_tilt_deg`` is the angle of the top surface in the
``(x, -z)`` plane (height up), positive when the surface rises toward +x.
The seam centre is the root middle: on the back surface when the backing is
visible, else at the bevels' meeting point (zero gap) or the fill surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from weld_core.errors import GeometryError, WeldError
from weld_core.groove import VGroove, area_below_level_mm2


class NoGrooveError(WeldError):
    """The profile holds no measurable groove (the message says why)."""


class ProfileInputError(WeldError, ValueError):
    """The profile arrays are malformed (shapes, dimensions)."""


@dataclass(frozen=True)
class ExtractionParams:
    """Settings of the per-profile extraction (mm, deg).

    Attributes:
        min_thickness_mm: Thinnest plate of the ROI, mm.
        max_thickness_mm: Thickest plate of the ROI, mm.
        min_groove_angle_deg: Smallest included groove angle, deg.
        max_groove_angle_deg: Largest included groove angle, deg.
        angle_margin_deg: Tolerance outside the angle range before a profile
            is rejected, deg.
        max_root_gap_mm: Largest root gap; a wider flat bottom is a fill surface, mm.
        min_groove_depth_mm: A dip shallower than this is not a groove, mm.
        noise_mm: Expected point noise (1 sigma), mm; sets the inlier band.
        min_root_face_step_mm: Smallest drop from the wall ends to the backing
            that counts as a visible backing (below it the bottom is fill), mm.
        median_taps: Median filter length used for segmentation only.
        min_points: Fewest valid points to attempt an extraction.
    """

    min_thickness_mm: float = 8.0
    max_thickness_mm: float = 20.0
    min_groove_angle_deg: float = 60.0
    max_groove_angle_deg: float = 120.0
    angle_margin_deg: float = 10.0
    max_root_gap_mm: float = 5.0
    min_groove_depth_mm: float = 1.0
    noise_mm: float = 0.02
    min_root_face_step_mm: float = 0.25
    median_taps: int = 5
    min_points: int = 50

    def __post_init__(self) -> None:
        if not 0.0 < self.min_thickness_mm < self.max_thickness_mm:
            raise GeometryError('need 0 < min_thickness_mm < max_thickness_mm')
        if not 0.0 < self.min_groove_angle_deg < self.max_groove_angle_deg < 180.0:
            raise GeometryError('need 0 < min_groove_angle_deg < max_groove_angle_deg < 180')
        if self.noise_mm <= 0.0 or self.min_groove_depth_mm <= 0.0:
            raise GeometryError('noise_mm and min_groove_depth_mm must be > 0')
        if self.median_taps < 1 or self.median_taps % 2 == 0:
            raise GeometryError('median_taps must be odd and >= 1')

    @property
    def inlier_band_mm(self) -> float:
        """Orthogonal distance within which a point belongs to a fitted line, mm."""
        return max(6.0 * self.noise_mm, 0.08)


@dataclass(frozen=True)
class FeatureConfidence:
    """Confidence (0..1) of each feature of :class:`ProfileFeatures`."""

    thickness: float = 0.0
    groove_angle: float = 0.0
    root_gap: float = 0.0
    root_face: float = 0.0
    seam: float = 0.0
    top_tilt: float = 0.0
    root_offset: float = 0.0


@dataclass(frozen=True)
class ProfileFeatures:
    """Groove features of one profile (mm, deg; profiler frame for positions).

    Attributes:
        valid: False when no groove was measured; then ``reason`` says why and
            every number is NaN.
        reason: Why the profile is invalid ('' when valid).
        kind: 'empty' (backing or bevel meeting point visible), 'filled' (a
            fill surface between the walls) or '' when invalid.
        thickness_mm: Plate thickness = depth of the backing below the left
            top surface, mm; NaN when the backing is not visible.
        bevel_height_mm: Depth of the root-face corners below the top, mm.
        groove_angle_deg: Included angle between the bevel walls, deg.
        root_gap_mm: Distance between the root-face corners, mm ('empty').
        root_face_mm: ``thickness - bevel height``, mm; NaN when unknown.
        root_offset_mm: Fill height above the back surface, mm (0 for an
            empty groove; NaN for a filled groove without a reference groove).
        remaining_area_mm2: Open cross-section left below the lower top
            surface, mm^2.
        fill_depth_mm: Depth of the fill surface below the left top, mm ('filled').
        seam_x_mm: Root middle across the laser line, profiler frame, mm.
        seam_z_mm: Root middle distance from the sensor, profiler frame, mm.
        top_tilt_deg: Top-surface tilt about the seam axis, deg (see module doc).
        misalignment_mm: Right top surface above the left one (high-low), mm.
        confidence: Overall confidence 0..1.
        feature_confidence: Per-feature confidence.
        key_points_mm: (6, 2) x, z in the profiler frame: left top edge, left
            corner, left bottom, right bottom, right corner, right top edge
            (NaN rows where unknown), for plots and reports.
        points_used: Valid points in the profile.
    """

    valid: bool
    reason: str = ''
    kind: str = ''
    thickness_mm: float = math.nan
    bevel_height_mm: float = math.nan
    groove_angle_deg: float = math.nan
    root_gap_mm: float = math.nan
    root_face_mm: float = math.nan
    root_offset_mm: float = math.nan
    remaining_area_mm2: float = math.nan
    fill_depth_mm: float = math.nan
    seam_x_mm: float = math.nan
    seam_z_mm: float = math.nan
    top_tilt_deg: float = math.nan
    misalignment_mm: float = math.nan
    confidence: float = 0.0
    feature_confidence: FeatureConfidence = field(default_factory=FeatureConfidence)
    key_points_mm: np.ndarray = field(default_factory=lambda: np.full((6, 2), np.nan))
    points_used: int = 0

    def raise_if_invalid(self) -> ProfileFeatures:
        """Return self when valid.

        Raises:
            NoGrooveError: The profile holds no groove (with the reason).
        """
        if not self.valid:
            raise NoGrooveError(self.reason)
        return self

    def to_groove(self) -> VGroove:
        """The measured cross-section as the groove model (empty grooves only).

        Raises:
            NoGrooveError: Invalid profile, or thickness/root face not measured.
            GeometryError: The values do not make a valid groove.
        """
        self.raise_if_invalid()
        if not (math.isfinite(self.thickness_mm) and math.isfinite(self.root_face_mm)):
            raise NoGrooveError('thickness and root face were not measured in this profile')
        return VGroove(self.thickness_mm, self.groove_angle_deg, max(self.root_gap_mm, 0.0),
                       max(self.root_face_mm, 0.0), misalignment_mm=self.misalignment_mm)


def _invalid(reason: str, points_used: int = 0) -> ProfileFeatures:
    return ProfileFeatures(valid=False, reason=reason, points_used=points_used)


@dataclass(frozen=True)
class _Line:
    """Orthogonal line: unit direction ``d`` (dx >= 0) through centroid ``c``."""

    c: np.ndarray
    d: np.ndarray
    rms: float
    count: int

    def residual(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (u - self.c[0]) * self.d[1] - (v - self.c[1]) * self.d[0]

    def v_at(self, u: float) -> float:
        if abs(self.d[0]) < 1e-12:
            return math.nan
        return float(self.c[1] + (u - self.c[0]) * self.d[1] / self.d[0])


def _fit_line(u: np.ndarray, v: np.ndarray, band: float, iterations: int = 6) -> _Line | None:
    """Orthogonal line with Tukey-biweight reweighting (cutoff = 2 x inlier band)."""
    if u.size < 3:
        return None
    cutoff = 2.0 * band
    # robust start: the line through the medians of the two halves, then a
    # wide Tukey window that the iterations narrow to the final cutoff
    half = u.size // 2
    order = np.argsort(u, kind='stable')
    a = np.array([_median(u[order[:half]]), _median(v[order[:half]])])
    b = np.array([_median(u[order[half:]]), _median(v[order[half:]])])
    d0 = b - a
    norm = float(np.hypot(*d0))
    if norm < 1e-9:
        return None
    d0 /= norm
    r0 = (u - a[0]) * d0[1] - (v - a[1]) * d0[0]
    start_cut = max(cutoff, 3.0 * 1.4826 * float(_median(np.abs(r0 - _median(r0)))))
    w = np.where(np.abs(r0) < start_cut, (1.0 - (r0 / start_cut) ** 2) ** 2, 0.0)
    line = None
    for _ in range(iterations):
        total = w.sum()
        if total < 3.0:
            return line
        cu, cv = np.dot(w, u) / total, np.dot(w, v) / total
        du, dv = u - cu, v - cv
        suu, svv, suv = np.dot(w, du * du), np.dot(w, dv * dv), np.dot(w, du * dv)
        # principal direction of the weighted scatter matrix
        angle = 0.5 * math.atan2(2.0 * suv, suu - svv)
        d = np.array([math.cos(angle), math.sin(angle)])
        if d[0] < 0:
            d = -d
        r = du * d[1] - dv * d[0]
        inside = np.abs(r) < cutoff
        new_w = np.where(inside, (1.0 - (r / cutoff) ** 2) ** 2, 0.0)
        inl = np.abs(r) < band
        rms = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else math.inf
        line = _Line(np.array([cu, cv]), d, rms, int(inl.sum()))
        if float(np.max(np.abs(new_w - w))) < 1e-4:
            break
        w = new_w
    return line


def _median(values: np.ndarray) -> float:
    """Median of a non-empty array (np.partition: a fraction of np.median's overhead)."""
    v = np.asarray(values, dtype=float).ravel()
    k = v.size // 2
    part = np.partition(v, (k - 1, k) if v.size % 2 == 0 and v.size > 1 else k)
    return float(0.5 * (part[k - 1] + part[k])) if v.size % 2 == 0 and v.size > 1 else \
        float(part[k])


def _quality(rms: float, noise: float) -> float:
    """1 for residuals at the expected noise, falling off above it."""
    return 1.0 / (1.0 + (max(rms - noise, 0.0) / (3.0 * noise)) ** 2)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges of the True runs of a boolean array."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def extract_profile_features(x_mm: np.ndarray, z_mm: np.ndarray,
                             params: ExtractionParams | None = None,
                             reference: VGroove | None = None) -> ProfileFeatures:
    """Measure the V-groove in one laser profile.

    Args:
        x_mm: Position across the laser line, profiler frame, mm (N,).
        z_mm: Distance from the sensor, profiler frame, mm (N,); NaN/inf invalid.
        params: Extraction settings (defaults: 8-20 mm plates, 60-120 deg).
        reference: Groove measured before filling (e.g. the root-pass scan);
            lets a partly filled groove report its root offset.

    Returns:
        The features; ``valid=False`` with a reason for an all-invalid
        profile, a flat plate, a groove wider than the field of view, or a
        shape outside the ROI. Never raises for those.

    Raises:
        ProfileInputError: x and z are not equal-length 1-D arrays.
    """
    p = params or ExtractionParams()
    x = np.asarray(x_mm, dtype=float)
    z = np.asarray(z_mm, dtype=float)
    if x.ndim != 1 or x.shape != z.shape:
        raise ProfileInputError(f'profile x {x.shape} and z {z.shape} must be equal 1-D shapes')
    ok = np.isfinite(x) & np.isfinite(z)
    n_valid = int(ok.sum())
    if n_valid < p.min_points:
        return _invalid(f'only {n_valid} valid points (need {p.min_points})', n_valid)
    u0, h0 = x[ok], -z[ok]
    if u0[-1] < u0[0]:
        u0, h0 = u0[::-1], h0[::-1]
    band = p.inlier_band_mm
    span = u0[-1] - u0[0]
    if span <= 0:
        return _invalid('profile has no extent across the laser line', n_valid)

    # --- 1. top surfaces at both ends, shared slope ---------------------------------
    edge = max(10, int(0.04 * u0.size))   # ~4 mm of a 100 mm line: top surface even off-centre
    left = _fit_line(u0[:edge], h0[:edge], band)
    right = _fit_line(u0[-edge:], h0[-edge:], band)
    if left is None or right is None:
        return _invalid('no top surface at the ends of the profile', n_valid)
    slope_l, slope_r = left.d[1] / left.d[0], right.d[1] / right.d[0]
    if abs(math.degrees(math.atan(slope_l) - math.atan(slope_r))) > 3.0:
        return _invalid('the two ends of the profile are not parallel top surfaces '
                        '(groove wider than the field of view, or no plates)', n_valid)
    # shared slope, two intercepts, on the points close to either end line
    tilt = 0.5 * (math.atan(slope_l) + math.atan(slope_r))
    runs_seen = (0, 0)
    for _ in range(6):
        c, s = math.cos(tilt), math.sin(tilt)
        ul, hl = u0 * c + h0 * s, -u0 * s + h0 * c        # rotate by -tilt
        lvl_l = float(_median(hl[:edge]))
        lvl_r = float(_median(hl[-edge:]))
        in_l = np.abs(hl - lvl_l) < band
        in_r = np.abs(hl - lvl_r) < band
        # only the outer runs: points of the top surfaces, not of a fill level
        run_l = _first_run(in_l, from_start=True)
        run_r = _first_run(in_r, from_start=False)
        if run_l < 8 or run_r < 8:
            return _invalid('top surfaces too short to fit', n_valid)
        if (run_l, run_r) == runs_seen:
            break
        runs_seen = (run_l, run_r)
        # only the in-band points of the runs: the spikes a run tolerates stay out
        keep_l, keep_r = in_l[:run_l], in_r[-run_r:]
        xs = np.concatenate((u0[:run_l][keep_l], u0[-run_r:][keep_r]))
        hs = np.concatenate((h0[:run_l][keep_l], h0[-run_r:][keep_r]))
        side = np.concatenate((np.zeros(keep_l.sum()), np.ones(keep_r.sum())))
        a = np.column_stack((xs, 1.0 - side, side))
        coef, *_ = np.linalg.lstsq(a, hs, rcond=None)
        tilt = math.atan(coef[0])
    c, s = math.cos(tilt), math.sin(tilt)
    ul, hl = u0 * c + h0 * s, -u0 * s + h0 * c
    n = u0.size
    top_l = float(_median(hl[:run_l]))
    top_r = float(_median(hl[-run_r:]))
    d = top_l - hl                          # depth below the left top surface, mm
    misalignment = top_r - top_l            # high-low: right top above the left one, mm
    top_res = np.concatenate((hl[:run_l] - top_l, hl[-run_r:] - top_r))
    top_in = np.abs(top_res) < band          # spikes tolerated inside the runs are not noise
    top_rms = float(np.sqrt(np.mean(top_res[top_in] ** 2))) if top_in.any() else math.inf
    conf_tilt = min(1.0, min(run_l, run_r) / 40.0, 2.0 * float(top_in.mean())) * _quality(top_rms, p.noise_mm)

    # --- 2. the groove run (median-filtered depth, below the local top surface) -------
    df = median_filter(d, size=p.median_taps, mode='nearest')
    centre_u = 0.5 * (ul[0] + ul[-1])
    local_top = np.where(ul > centre_u, -misalignment, 0.0)
    below = (df > local_top + p.min_groove_depth_mm) & (df < p.max_thickness_mm + 5.0)
    runs = [(a0, b0) for a0, b0 in _runs(below) if b0 - a0 >= 5]
    if not runs:
        return _invalid('no groove: the profile is flat within '
                        f'{p.min_groove_depth_mm} mm of the top surface', n_valid)
    g0, g1 = max(runs, key=lambda r: ul[r[1] - 1] - ul[r[0]])
    if g0 < run_l // 2 or g1 > n - run_r // 2:
        return _invalid('groove reaches the end of the field of view', n_valid)
    groove_width = ul[g1 - 1] - ul[g0]
    if groove_width < 1.0:
        return _invalid(f'no groove: the dip is only {groove_width:.2f} mm wide', n_valid)

    # --- 3. bevel walls ---------------------------------------------------------------
    gu, gd, gdf = ul[g0:g1], d[g0:g1], df[g0:g1]
    deepest = float(np.percentile(gdf, 95))
    deep = gdf > deepest - 0.5
    mid = float(_median(gu[deep])) if deep.any() else 0.5 * (gu[0] + gu[-1])
    walls = []
    for side_sign in (-1, 1):
        sel = (gu < mid) if side_sign < 0 else (gu > mid)
        sel &= (gdf > 0.15 * deepest) & (gdf < 0.85 * deepest)
        if sel.sum() < 10:
            return _invalid('a bevel wall has too few points', n_valid)
        line = _fit_line(gu[sel], -gd[sel], band)
        if line is None or line.count < 8:
            return _invalid('a bevel wall could not be fitted', n_valid)
        walls.append(line)
    wl, wr = walls
    if wl.d[1] >= 0 or wr.d[1] <= 0:
        return _invalid('walls do not form a V (left must descend, right rise)', n_valid)
    # half-angles of each wall from the normal of the top surface (levelled frame)
    half_l = math.degrees(math.atan2(abs(wl.d[0]), abs(wl.d[1])))
    half_r = math.degrees(math.atan2(abs(wr.d[0]), abs(wr.d[1])))
    angle = half_l + half_r
    lo = p.min_groove_angle_deg - p.angle_margin_deg
    hi = p.max_groove_angle_deg + p.angle_margin_deg
    if not lo <= angle <= hi:
        return _invalid(f'groove angle {angle:.1f} deg outside [{lo:.0f}, {hi:.0f}] deg', n_valid)
    conf_angle = min(min(1.0, w.count / 30.0) * _quality(w.rms, p.noise_mm) for w in walls)

    # --- 4. bottom: backing (empty groove), fill surface, or the walls meet -------
    vertex = _intersect(wl, wr)
    if vertex is None:
        return _invalid('bevel walls are parallel', n_valid)
    vertex_depth = float(-vertex[1])
    # wall points lie above the walls' meeting point; points below it (a
    # backing deeper than the meeting point) belong to the bottom
    under_vertex = gd > vertex_depth + band
    on_l = (np.abs(wl.residual(gu, -gd)) < band) & ~under_vertex
    on_r = (np.abs(wr.residual(gu, -gd)) < band) & ~under_vertex
    spacing = float(_median(np.diff(u0)))
    steady = np.abs(gd - gdf) < 3.0 * band          # not a spike
    bottom = ~on_l & ~on_r & steady & (gdf > 0.5 * deepest)
    kind = 'empty'
    thickness = root_face = fill_depth = math.nan
    root_offset = math.nan
    conf_thick = conf_face = conf_offset = 0.0
    floor = _robust_location(gd[bottom], band) if bottom.sum() >= 3 else math.nan
    if math.isfinite(floor):
        wall_top = gd < floor - 0.5 * p.min_root_face_step_mm
        i_l = _wall_end(on_l & wall_top, gu, True, bottom)
        i_r = _wall_end(on_r & wall_top, gu, False, bottom)
    else:
        i_l = _wall_end(on_l, gu, True, bottom)
        i_r = _wall_end(on_r, gu, False, bottom)
    if i_l is None or i_r is None or gu[i_l] >= gu[i_r] + 2.0 * spacing and \
            math.isfinite(floor):
        return _invalid('root-face corners not found', n_valid)
    # a dropout next to a corner leaves it uncertain by the dropout width
    next_l = gu[min(i_l + 1, gu.size - 1)] - gu[i_l]
    next_r = gu[i_r] - gu[max(i_r - 1, 0)]
    conf_l = math.exp(-(max(next_l - 1.5 * spacing, 0.0) / 0.2) ** 2)
    conf_r = math.exp(-(max(next_r - 1.5 * spacing, 0.0) / 0.2) ** 2)
    # the corner lies between the last wall point and the next sample
    x_cl = gu[i_l] + 0.5 * min(max(next_l, 0.0), 2.0 * spacing)
    x_cr = gu[i_r] - 0.5 * min(max(next_r, 0.0), 2.0 * spacing)
    # a corner hidden by a dropout or shadow: place it at the depth of the other,
    # clean corner (equal root faces), on its own wall line
    if conf_l < 0.5 <= conf_r:
        x_cl = _u_at_depth(wl, -wr.v_at(x_cr) + misalignment, x_cl)
        conf_l = 0.8 * conf_r
    elif conf_r < 0.5 <= conf_l:
        x_cr = _u_at_depth(wr, -wl.v_at(x_cl) - misalignment, x_cr)
        conf_r = 0.8 * conf_l
    corner_conf = min(conf_l, conf_r)
    if not math.isfinite(floor):
        # no bottom points: the walls meet (zero gap) if both reach the vertex;
        # otherwise the bottom is unseen (shadow, dropout)
        reach = max(-wl.v_at(gu[i_l]), -wr.v_at(gu[i_r]))
        if -vertex[1] - reach < 4.0 * band + 2.0 * spacing:
            x_cl = x_cr = float(vertex[0])
            bevel = float(-vertex[1])
            gap = 0.0
            # a gap narrower than the shadow of its root faces looks the same
            conf_gap = 0.4 * conf_angle
            seam_depth = bevel
            conf_seam = 0.5 * conf_angle
            root_offset, conf_offset = 0.0, conf_angle
        else:
            bevel = 0.5 * (-wl.v_at(x_cl) - wr.v_at(x_cr) + misalignment)
            gap = max(x_cr - x_cl, 0.0)
            conf_gap = 0.3 * conf_angle * corner_conf
            seam_depth = bevel
            conf_seam = conf_gap
    else:
        # depth of each corner; the right one is higher by the high-low
        bevel = 0.5 * (-wl.v_at(x_cl) - wr.v_at(x_cr) + misalignment)
        step = floor - bevel
        if step > p.min_root_face_step_mm:
            gap = x_cr - x_cl
            if gap > p.max_root_gap_mm:
                return _invalid(f'root gap {gap:.1f} mm is wider than the largest expected '
                                f'{p.max_root_gap_mm} mm', n_valid)
            conf_gap = conf_angle * corner_conf
            on_floor = bottom & (np.abs(gd - floor) < band)
            thickness = floor
            root_face = thickness - bevel
            spread = float(np.std(gd[on_floor])) if on_floor.any() else 1.0
            conf_thick = min(1.0, on_floor.sum() / 5.0) * _quality(spread, p.noise_mm)
            conf_face = min(conf_thick, conf_angle, corner_conf)
            seam_depth = thickness
            conf_seam = min(conf_gap, conf_thick)
            root_offset, conf_offset = 0.0, conf_thick
        else:
            kind = 'filled'
            gap = math.nan
            conf_gap = 0.0
            fill_depth = floor
            # the walls end where they meet the fill surface
            x_cl = _u_at_depth(wl, floor, x_cl)
            x_cr = _u_at_depth(wr, floor, x_cr)
            bevel = 0.5 * (-wl.v_at(x_cl) - wr.v_at(x_cr) + misalignment)
            seam_depth = floor
            on_floor = bottom & (np.abs(gd - floor) < 3.0 * band)
            conf_seam = conf_angle * min(1.0, on_floor.sum() / 10.0)
            if reference is not None:
                root_offset = reference.thickness_mm - fill_depth
                conf_offset = conf_seam
    if not 0.0 < bevel < p.max_thickness_mm + 5.0:
        return _invalid(f'bevel height {bevel:.1f} mm outside the ROI', n_valid)
    if math.isfinite(thickness) and not (
            p.min_thickness_mm - 2.0 <= thickness <= p.max_thickness_mm + 2.0):
        conf_thick *= 0.2
        conf_face *= 0.2

    # --- 4. remaining open area below the lower top surface -----------------------
    lower_top_depth = max(0.0, -misalignment)
    if kind == 'filled':
        # integrate the measured surface between the two top surfaces
        poly = np.column_stack((ul[run_l - 1:n - run_r + 1], -d[run_l - 1:n - run_r + 1]))
        remaining = area_below_level_mm2(poly, -lower_top_depth)
    else:
        try:
            if math.isfinite(thickness):
                model = VGroove(thickness, angle, gap, max(root_face, 0.0),
                                misalignment_mm=misalignment)
            else:   # backing unseen: the open area above the root-face corners
                model = VGroove(bevel, angle, gap, 0.0)
            remaining = model.area_mm2()
        except GeometryError:
            remaining = math.nan

    # --- back to the profiler frame -----------------------------------------------
    def to_profiler(u_lv: float, depth: float) -> tuple[float, float]:
        h_lv = top_l - depth
        return u_lv * c - h_lv * s, -(u_lv * s + h_lv * c)

    seam_x, seam_z = to_profiler(0.5 * (x_cl + x_cr), seam_depth)
    key = np.array([to_profiler(ul[run_l - 1], 0.0),
                    to_profiler(x_cl, -wl.v_at(x_cl)),
                    to_profiler(x_cl, seam_depth),
                    to_profiler(x_cr, seam_depth),
                    to_profiler(x_cr, -wr.v_at(x_cr)),
                    to_profiler(ul[n - run_r], -misalignment)])
    fc = FeatureConfidence(thickness=conf_thick, groove_angle=conf_angle,
                           root_gap=conf_gap if kind == 'empty' else 0.0, root_face=conf_face,
                           seam=conf_seam, top_tilt=conf_tilt, root_offset=conf_offset)
    overall = min(conf_angle, conf_seam, conf_tilt)
    if kind == 'empty':
        overall = min(overall, conf_gap)
        # without the backing, thickness and root face are unknown: say so
        overall = min(overall, conf_thick) if math.isfinite(thickness) else 0.5 * overall
    return ProfileFeatures(
        valid=True, kind=kind,
        thickness_mm=float(thickness), bevel_height_mm=float(bevel),
        groove_angle_deg=float(angle),
        root_gap_mm=float(gap) if kind == 'empty' else math.nan,
        root_face_mm=float(root_face), root_offset_mm=float(root_offset),
        remaining_area_mm2=float(remaining), fill_depth_mm=float(fill_depth),
        seam_x_mm=float(seam_x), seam_z_mm=float(seam_z),
        top_tilt_deg=math.degrees(tilt), misalignment_mm=float(misalignment),
        confidence=float(max(0.0, min(1.0, overall))), feature_confidence=fc,
        key_points_mm=key, points_used=n_valid)


def _first_run(mask: np.ndarray, from_start: bool, max_hole: int = 3) -> int:
    """Length of the True run at the start (or end) of a mask; holes of up to
    ``max_hole`` samples (spikes) do not end it."""
    m = mask if from_start else mask[::-1]
    long_holes = [a for a, b in _runs(~m) if b - a > max_hole and b < m.size]
    limit = long_holes[0] if long_holes else m.size
    true_idx = np.flatnonzero(m[:limit])
    return int(true_idx[-1] + 1) if true_idx.size else 0


def _wall_end(inliers: np.ndarray, u: np.ndarray, from_left: bool, barrier: np.ndarray,
              max_jump_mm: float = 1.5) -> int | None:
    """Index of a wall's root-face corner: the innermost inlier of the wall's
    largest cluster. Clusters (in sensor order) split where x jumps by more
    than ``max_jump_mm`` (so dropouts inside the wall do not end it) or where a
    ``barrier`` point (the bottom) lies between two inliers."""
    idx = np.flatnonzero(inliers)
    if idx.size == 0:
        return None
    crossed = np.cumsum(barrier)[idx]
    breaks = np.flatnonzero((np.abs(np.diff(u[idx])) > max_jump_mm) | (np.diff(crossed) > 0)) + 1
    clusters = np.split(idx, breaks)
    best = max(clusters, key=len)
    return int(best[np.argmax(u[best])] if from_left else best[np.argmin(u[best])])


def _u_at_depth(line: _Line, depth: float, fallback: float) -> float:
    """x where a line reaches a depth (levelled frame)."""
    if abs(line.d[1]) < 1e-9:
        return fallback
    return float(line.c[0] + (-depth - line.c[1]) * line.d[0] / line.d[1])


def _intersect(a: _Line, b: _Line) -> np.ndarray | None:
    m = np.column_stack((a.d, -b.d))
    if abs(np.linalg.det(m)) < 1e-9:
        return None
    t = np.linalg.solve(m, b.c - a.c)
    return a.c + t[0] * a.d


def _robust_location(values: np.ndarray, band: float) -> float:
    """Tukey-biweight location, started at the median."""
    loc = float(_median(values))
    cutoff = 3.0 * band
    for _ in range(5):
        r = values - loc
        w = np.where(np.abs(r) < cutoff, (1.0 - (r / cutoff) ** 2) ** 2, 0.0)
        if w.sum() <= 0:
            break
        loc = float(np.dot(w, values) / w.sum())
    return loc
