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

The numbers are computed by the compiled kernel :mod:`weld_laser.profile_kernel`
(numba); this module is its typed interface. :func:`extract_profile_batch`
measures many profiles in one call (a seam scan, ``weld measure``, a node's
backlog) without the per-profile Python overhead.

Sign conventions: ``top_tilt_deg`` is the angle of the top surface in the
``(x, -z)`` plane (height up), positive when the surface rises toward +x.
The seam centre is the root middle: on the back surface when the backing is
visible, else at the bevels' meeting point (zero gap) or the fill surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from weld_core.errors import GeometryError, WeldError
from weld_core.groove import VGroove
from weld_laser import profile_kernel as pk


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


_DEFAULT_PARAMS = ExtractionParams()

_REASONS = {
    pk.REASON_FEW_POINTS: lambda v, p: f'only {int(v)} valid points (need {p.min_points})',
    pk.REASON_NO_EXTENT: lambda v, p: 'profile has no extent across the laser line',
    pk.REASON_NO_TOP: lambda v, p: 'no top surface at the ends of the profile',
    pk.REASON_NOT_PARALLEL: lambda v, p: ('the two ends of the profile are not parallel top '
                                          'surfaces (groove wider than the field of view, or '
                                          'no plates)'),
    pk.REASON_TOP_SHORT: lambda v, p: 'top surfaces too short to fit',
    pk.REASON_FLAT: lambda v, p: ('no groove: the profile is flat within '
                                  f'{p.min_groove_depth_mm} mm of the top surface'),
    pk.REASON_AT_END: lambda v, p: 'groove reaches the end of the field of view',
    pk.REASON_NARROW: lambda v, p: f'no groove: the dip is only {v:.2f} mm wide',
    pk.REASON_WALL_FEW: lambda v, p: 'a bevel wall has too few points',
    pk.REASON_WALL_FIT: lambda v, p: 'a bevel wall could not be fitted',
    pk.REASON_NOT_V: lambda v, p: 'walls do not form a V (left must descend, right rise)',
    pk.REASON_ANGLE: lambda v, p: (
        f'groove angle {v:.1f} deg outside [{p.min_groove_angle_deg - p.angle_margin_deg:.0f}, '
        f'{p.max_groove_angle_deg + p.angle_margin_deg:.0f}] deg'),
    pk.REASON_PARALLEL_WALLS: lambda v, p: 'bevel walls are parallel',
    pk.REASON_NO_CORNERS: lambda v, p: 'root-face corners not found',
    pk.REASON_GAP_WIDE: lambda v, p: (f'root gap {v:.1f} mm is wider than the largest expected '
                                      f'{p.max_root_gap_mm} mm'),
    pk.REASON_BEVEL: lambda v, p: f'bevel height {v:.1f} mm outside the ROI',
}

#: ProfileFeatures attribute -> column of the kernel's result row.
_COLUMNS = {
    'thickness_mm': pk.OUT_THICKNESS, 'bevel_height_mm': pk.OUT_BEVEL,
    'groove_angle_deg': pk.OUT_ANGLE, 'root_gap_mm': pk.OUT_GAP, 'root_face_mm': pk.OUT_FACE,
    'root_offset_mm': pk.OUT_OFFSET, 'remaining_area_mm2': pk.OUT_AREA,
    'fill_depth_mm': pk.OUT_FILL, 'seam_x_mm': pk.OUT_SEAM_X, 'seam_z_mm': pk.OUT_SEAM_Z,
    'top_tilt_deg': pk.OUT_TILT, 'misalignment_mm': pk.OUT_MISALIGN,
    'confidence': pk.OUT_CONF,
}
_CONFIDENCE_FIELDS = ('thickness', 'groove_angle', 'root_gap', 'root_face', 'seam', 'top_tilt',
                      'root_offset')


@lru_cache(maxsize=32)
def _param_vector(params: ExtractionParams) -> np.ndarray:
    v = np.full(pk.N_PARAMS, np.nan)
    v[pk.P_MIN_THICK], v[pk.P_MAX_THICK] = params.min_thickness_mm, params.max_thickness_mm
    v[pk.P_MIN_ANGLE], v[pk.P_MAX_ANGLE] = params.min_groove_angle_deg, params.max_groove_angle_deg
    v[pk.P_ANGLE_MARGIN], v[pk.P_MAX_GAP] = params.angle_margin_deg, params.max_root_gap_mm
    v[pk.P_MIN_DEPTH], v[pk.P_NOISE] = params.min_groove_depth_mm, params.noise_mm
    v[pk.P_MIN_STEP], v[pk.P_TAPS] = params.min_root_face_step_mm, params.median_taps
    v[pk.P_MIN_POINTS], v[pk.P_BAND] = params.min_points, params.inlier_band_mm
    v.setflags(write=False)
    return v


_DEFAULT_VECTOR = _param_vector(_DEFAULT_PARAMS)


def _kernel_params(params: ExtractionParams | None, reference: VGroove | None) -> np.ndarray:
    if params is None and reference is None:
        return _DEFAULT_VECTOR          # the common call: no hashing of the params
    v = _param_vector(params or _DEFAULT_PARAMS)
    if reference is None:
        return v
    v = v.copy()
    v[pk.P_REF_THICK] = reference.thickness_mm
    # read-only like the cached vector: numba types a writable array differently,
    # and a second signature is a second compile (minutes under load, holding the GIL)
    v.setflags(write=False)
    return v


def _finish_area_rows(rows: np.ndarray, reference: VGroove | None) -> None:
    """Complete the rows measured by open area alone (``KIND_FILLED_AREA``) from the
    reference groove: root offset = the reference's fill height for the filled area."""
    if reference is None:
        return
    for i in np.flatnonzero(rows[:, pk.OUT_KIND] == pk.KIND_FILLED_AREA):
        row = rows[i]                    # a view: edited in place
        filled = max(reference.area_mm2() - row[pk.OUT_AREA], 0.0)
        try:
            offset = reference.fill_height_for_area_mm(filled)
        except GeometryError:        # more metal than the groove holds: flush
            offset = reference.lower_top_mm()
        depth = reference.thickness_mm - offset
        tilt = math.radians(row[pk.OUT_TILT])
        c, s = math.cos(tilt), math.sin(tilt)
        u_lv, h_lv = row[pk.OUT_SEAM_X], row[pk.OUT_SEAM_Z] - depth
        row[pk.OUT_SEAM_X], row[pk.OUT_SEAM_Z] = u_lv * c - h_lv * s, -(u_lv * s + h_lv * c)
        row[pk.OUT_OFFSET] = offset
        row[pk.OUT_FILL] = row[pk.OUT_BEVEL] = depth
        row[pk.OUT_FC + 6] = row[pk.OUT_CONF]           # root offset
        row[pk.OUT_FC + 4] = 0.5 * row[pk.OUT_CONF]     # seam: the open area's centroid


def _from_row(row: np.ndarray, params: ExtractionParams) -> ProfileFeatures:
    """The dataclass of one kernel result row."""
    values = row.tolist()
    points = int(values[pk.OUT_POINTS])
    reason = int(values[pk.OUT_REASON])
    if reason:
        return ProfileFeatures(valid=False, points_used=points,
                               reason=_REASONS[reason](values[pk.OUT_REASON_VALUE], params))
    fc = FeatureConfidence(*values[pk.OUT_FC:pk.OUT_FC + 7])
    return ProfileFeatures(
        valid=True, kind='empty' if values[pk.OUT_KIND] == pk.KIND_EMPTY else 'filled',
        feature_confidence=fc, key_points_mm=row[pk.OUT_KEY:pk.OUT_KEY + 12].reshape(6, 2),
        points_used=points, **{name: values[i] for name, i in _COLUMNS.items()})


def _as_profiles(x_mm, z_mm, ndim: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.ascontiguousarray(x_mm, dtype=float)
    z = np.ascontiguousarray(z_mm, dtype=float)
    if x.ndim != ndim or x.shape != z.shape or x.shape[-1] == 0:
        what = 'equal 1-D shapes' if ndim == 1 else 'equal (M, N) shapes'
        raise ProfileInputError(f'profile x {x.shape} and z {z.shape} must be {what}')
    return x, z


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
    x, z = _as_profiles(x_mm, z_mm, 1)
    rows = np.empty((1, pk.N_OUT))
    pk.extract_into(x, z, _kernel_params(params, reference), rows[0])
    _finish_area_rows(rows, reference)
    return _from_row(rows[0], params or _DEFAULT_PARAMS)


@dataclass(frozen=True)
class ProfileBatch:
    """Features of many profiles, one row per profile (see :func:`extract_profile_batch`).

    Columns are the numeric attributes of :class:`ProfileFeatures` (same names
    and units, NaN where invalid); ``batch[i]`` is the full dataclass of profile i.
    """

    rows: np.ndarray
    params: ExtractionParams

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def __getitem__(self, i: int) -> ProfileFeatures:
        return _from_row(self.rows[i], self.params)

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    @property
    def valid(self) -> np.ndarray:
        """(M,) True where a groove was measured."""
        return self.rows[:, pk.OUT_REASON] == 0

    def column(self, name: str) -> np.ndarray:
        """(M,) values of one :class:`ProfileFeatures` attribute (e.g. 'thickness_mm').

        Raises:
            KeyError: Not a numeric attribute.
        """
        if name == 'points_used':
            return self.rows[:, pk.OUT_POINTS].astype(int)
        if name not in _COLUMNS:
            raise KeyError(f'{name!r} is not a feature column ({", ".join(_COLUMNS)})')
        return self.rows[:, _COLUMNS[name]]


def extract_profile_batch(x_mm: np.ndarray, z_mm: np.ndarray,
                          params: ExtractionParams | None = None,
                          reference: VGroove | None = None) -> ProfileBatch:
    """Measure the V-groove in each of many profiles (the same as
    :func:`extract_profile_features` per row, without its per-profile overhead).

    Args:
        x_mm: (M, N) across the laser line, profiler frame, mm; shorter
            profiles padded with NaN.
        z_mm: (M, N) distance from the sensor, mm; NaN/inf invalid.
        params: Extraction settings.
        reference: Groove measured before filling (root offset of filled profiles).

    Raises:
        ProfileInputError: x and z are not equal (M, N) arrays.
    """
    x, z = _as_profiles(x_mm, z_mm, 2)
    rows = np.empty((x.shape[0], pk.N_OUT))
    pk.extract_batch_into(x, z, _kernel_params(params, reference), rows)
    _finish_area_rows(rows, reference)
    return ProfileBatch(rows, params or _DEFAULT_PARAMS)


def warm_up() -> None:
    """Compile (or load from the cache) the kernel: call at node start, not on a profile.

    Both entry points, with and without a reference groove, so that no
    profile of a scan or re-scan waits for a compile.
    """
    x = np.linspace(-50.0, 50.0, 64)
    reference = VGroove(10.0, 90.0, 2.0, 2.0)
    for groove in (None, reference):
        extract_profile_features(x, np.full_like(x, 250.0), reference=groove)
        extract_profile_batch(x[None, :], np.full((1, x.size), 250.0), reference=groove)
