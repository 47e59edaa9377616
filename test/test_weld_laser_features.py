"""Per-profile groove extraction against profiles of known truth (weld_core's VGroove).

Accuracy property: every feature reported with confidence > 0.5 is within
0.2 mm / 0.3 deg of the truth, over the whole range of thickness, angle, gap
and root face, with noise, dropouts, specular outliers, tilt and occlusion.
"""
import itertools
import math

import numpy as np
import pytest

from weld_core.groove import VGroove
from weld_core.pointcloud import ConversionError, parse_profile_bytes
from weld_laser.profile_features import (ExtractionParams, NoGrooveError, ProfileInputError,
                                         extract_profile_features)
from weld_laser.synthetic import ProfilePlacement, profile_truth, synthesize_profile

MM_TOL = 0.2
DEG_TOL = 0.3


def _grid():
    rng = np.random.default_rng(7)
    for t, a, g, f in itertools.product([8, 12, 16, 20], [60, 75, 90, 105, 120],
                                        [0.0, 0.5, 1.5, 3.0], [0.5, 1.5, 3.0]):
        pl = ProfilePlacement(seam_x_mm=rng.uniform(-5, 5), tilt_deg=rng.uniform(-5, 5),
                              view_deg=rng.uniform(-3, 3))
        yield VGroove(t, a, g, f), pl, rng


def _check(groove, pl, result):
    """Errors over tolerance of the features reported with confidence > 0.5."""
    fc = result.feature_confidence
    truth = profile_truth(groove, pl)
    bad = []
    checks = [('groove_angle', fc.groove_angle, result.groove_angle_deg, groove.groove_angle_deg,
               DEG_TOL),
              ('top_tilt', fc.top_tilt, result.top_tilt_deg, pl.tilt_deg, DEG_TOL),
              ('root_gap', fc.root_gap, result.root_gap_mm, groove.root_gap_mm, MM_TOL)]
    if groove.root_gap_mm > 0:
        checks += [('bevel', fc.root_gap, result.bevel_height_mm, groove.bevel_height_mm, MM_TOL),
                   ('thickness', fc.thickness, result.thickness_mm, groove.thickness_mm, MM_TOL),
                   ('root_face', fc.root_face, result.root_face_mm, groove.root_face_mm, MM_TOL),
                   ('seam_x', fc.seam, result.seam_x_mm, truth.seam_x_mm, MM_TOL),
                   ('seam_z', fc.seam, result.seam_z_mm, truth.seam_z_mm, MM_TOL)]
    for name, conf, value, true, tol in checks:
        if conf > 0.5 and not abs(value - true) <= tol:
            bad.append((name, round(conf, 2), value, true))
    return bad


def test_accuracy_over_the_whole_range_with_noise_dropouts_outliers():
    failures, confident = [], 0
    for groove, pl, rng in _grid():
        x, z = synthesize_profile(groove, pl, noise_mm=0.02, dropout_bursts=4,
                                  outlier_fraction=0.01, rng=rng)
        r = extract_profile_features(x, z)
        assert r.valid, (groove, r.reason)
        bad = _check(groove, pl, r)
        if bad:
            failures.append((groove, pl, bad))
        confident += r.feature_confidence.groove_angle > 0.5 and (
            groove.root_gap_mm == 0 or r.feature_confidence.thickness > 0.5)
    assert not failures, failures[:5]
    # the property must not pass by reporting low confidence everywhere
    assert confident >= 0.9 * 240


@pytest.mark.parametrize('t,a,g,f', [(8, 60, 2.0, 1.0), (15.28, 87.6, 2.09, 1.8),
                                     (9.87, 91.6, 2.22, 2.06), (20, 120, 3.0, 3.0)])
def test_clean_profile_recovers_every_feature(t, a, g, f):
    groove = VGroove(t, a, g, f)
    pl = ProfilePlacement(seam_x_mm=-2.0, tilt_deg=1.5)
    x, z = synthesize_profile(groove, pl, noise_mm=0.02, rng=np.random.default_rng(3))
    r = extract_profile_features(x, z)
    truth = profile_truth(groove, pl)
    assert r.valid and r.kind == 'empty'
    assert r.thickness_mm == pytest.approx(t, abs=0.1)
    assert r.groove_angle_deg == pytest.approx(a, abs=0.2)
    assert r.root_gap_mm == pytest.approx(g, abs=0.1)
    assert r.root_face_mm == pytest.approx(f, abs=0.1)
    assert r.seam_x_mm == pytest.approx(truth.seam_x_mm, abs=0.1)
    assert r.seam_z_mm == pytest.approx(truth.seam_z_mm, abs=0.1)
    assert r.top_tilt_deg == pytest.approx(1.5, abs=0.05)
    assert r.remaining_area_mm2 == pytest.approx(groove.area_mm2(), rel=0.03)
    assert r.confidence > 0.8
    assert r.to_groove().thickness_mm == pytest.approx(t, abs=0.1)


def test_zero_gap_reports_what_is_measurable_with_lower_confidence():
    groove = VGroove(12, 90, 0.0, 2.0)
    x, z = synthesize_profile(groove, ProfilePlacement(seam_x_mm=1.0), noise_mm=0.02)
    r = extract_profile_features(x, z)
    assert r.valid
    assert r.root_gap_mm == pytest.approx(0.0, abs=0.05)
    assert r.bevel_height_mm == pytest.approx(10.0, abs=0.1)
    assert math.isnan(r.thickness_mm) and math.isnan(r.root_face_mm)
    assert r.feature_confidence.thickness == 0.0
    assert r.confidence <= 0.5
    assert r.seam_x_mm == pytest.approx(1.0, abs=0.1)
    with pytest.raises(NoGrooveError):
        r.to_groove()


def test_high_low_misalignment_is_measured():
    groove = VGroove(12, 80, 2.0, 1.5, misalignment_mm=1.0)
    x, z = synthesize_profile(groove, noise_mm=0.02)
    r = extract_profile_features(x, z)
    assert r.valid
    assert r.misalignment_mm == pytest.approx(1.0, abs=0.05)
    assert r.thickness_mm == pytest.approx(12.0, abs=0.1)
    assert r.root_face_mm == pytest.approx(1.5, abs=0.15)
    assert r.groove_angle_deg == pytest.approx(80.0, abs=0.3)


@pytest.mark.parametrize('fill', [3.78, 7.0, 10.0])
def test_partly_filled_groove_gives_fill_level_root_offset_and_remaining_area(fill):
    groove = VGroove(15.28, 87.6, 2.09, 1.8)
    pl = ProfilePlacement(tilt_deg=-2.0)
    x, z = synthesize_profile(groove, pl, fill_height_mm=fill, noise_mm=0.02,
                              rng=np.random.default_rng(5))
    r = extract_profile_features(x, z, reference=groove)
    assert r.valid and r.kind == 'filled'
    assert r.fill_depth_mm == pytest.approx(groove.thickness_mm - fill, abs=0.1)
    assert r.root_offset_mm == pytest.approx(fill, abs=0.1)
    remaining = groove.area_mm2() - groove.area_mm2(fill)
    assert r.remaining_area_mm2 == pytest.approx(remaining, rel=0.03, abs=2.0)
    assert math.isnan(r.root_gap_mm)
    assert r.groove_angle_deg == pytest.approx(87.6, abs=0.3)
    # without the reference groove the root offset is unknown, not guessed
    r2 = extract_profile_features(x, z)
    assert math.isnan(r2.root_offset_mm) and r2.feature_confidence.root_offset == 0.0


def test_all_invalid_profile_is_no_groove():
    x = np.full(1280, np.nan)
    r = extract_profile_features(x, np.full(1280, np.inf))
    assert not r.valid and 'valid points' in r.reason
    assert r.confidence == 0.0 and math.isnan(r.groove_angle_deg)
    with pytest.raises(NoGrooveError, match='valid points'):
        r.raise_if_invalid()


def test_flat_plate_is_no_groove():
    rng = np.random.default_rng(0)
    x = np.linspace(-50, 50, 1280)
    z = 250.0 + 0.05 * x + rng.normal(0, 0.02, x.size)
    z[rng.random(x.size) < 0.01] += 5.0        # specular outliers do not make a groove
    r = extract_profile_features(x, z)
    assert not r.valid and 'no groove' in r.reason


def test_groove_wider_than_the_field_of_view_is_no_groove():
    groove = VGroove(20, 120, 3.0, 0.5)
    x, z = synthesize_profile(groove, ProfilePlacement(fov_mm=60.0), noise_mm=0.02)
    r = extract_profile_features(x, z)
    assert not r.valid
    assert 'field of view' in r.reason
    # off-centre so that one wall leaves the line
    x, z = synthesize_profile(groove, ProfilePlacement(seam_x_mm=30.0), noise_mm=0.02)
    r = extract_profile_features(x, z)
    assert not r.valid


def test_random_points_are_no_groove():
    rng = np.random.default_rng(1)
    r = extract_profile_features(rng.uniform(-50, 50, 1280), rng.uniform(200, 300, 1280))
    assert not r.valid


def test_malformed_input_raises_a_specific_error():
    with pytest.raises(ProfileInputError):
        extract_profile_features(np.zeros(10), np.zeros(11))
    with pytest.raises(ProfileInputError):
        extract_profile_features(np.zeros((2, 5)), np.zeros((2, 5)))


def test_roi_params_are_validated():
    with pytest.raises(Exception):
        ExtractionParams(min_thickness_mm=20, max_thickness_mm=8)
    with pytest.raises(Exception):
        ExtractionParams(median_taps=4)


def test_reversed_sensor_order_gives_the_same_result():
    groove = VGroove(10, 70, 1.0, 1.0)
    x, z = synthesize_profile(groove, ProfilePlacement(tilt_deg=3.0), noise_mm=0.02)
    a = extract_profile_features(x, z)
    b = extract_profile_features(x[::-1], z[::-1])
    assert a.groove_angle_deg == pytest.approx(b.groove_angle_deg, abs=1e-9)
    assert a.root_gap_mm == pytest.approx(b.root_gap_mm, abs=1e-9)


def test_byte_parser_reads_the_driver_layout_and_marks_inf_invalid():
    pts = np.zeros((3, 8), dtype=np.float32)
    pts[:, 0] = [0.001, 0.002, np.inf]
    pts[:, 2] = [0.25, 0.26, np.inf]
    fields = {'x': (0, 7), 'y': (4, 7), 'z': (8, 7), 'intensity': (16, 7)}
    x, z = parse_profile_bytes(pts.tobytes(), fields, 3, 1, 32, False)
    assert x[:2] == pytest.approx([1.0, 2.0]) and z[:2] == pytest.approx([250.0, 260.0])
    assert np.isnan(x[2]) and np.isnan(z[2])
    with pytest.raises(ConversionError, match='bytes'):
        parse_profile_bytes(pts.tobytes()[:-1], fields, 3, 1, 32, False)
    with pytest.raises(ConversionError, match="'z'"):
        parse_profile_bytes(pts.tobytes(), {'x': (0, 7)}, 3, 1, 32, False)
