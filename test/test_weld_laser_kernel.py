"""The compiled kernel's own helpers against the numpy / weld_core code they stand in
for (numba cannot call those), and the batch API against the per-profile one."""
import itertools

import numpy as np
import pytest

from weld_core.groove import VGroove, area_below_level_mm2
from weld_laser import profile_kernel as pk
from weld_laser.profile_features import (ProfileInputError, extract_profile_batch,
                                         extract_profile_features)
from weld_laser.synthetic import ProfilePlacement, synthesize_profile


def test_selection_matches_numpy_median_and_percentile():
    rng = np.random.default_rng(2)
    for n in list(range(1, 40)) + [100, 511, 1280]:
        for a in (rng.normal(size=n), np.sort(rng.normal(size=n)),
                  np.sort(rng.normal(size=n))[::-1].copy(),
                  rng.integers(0, 3, n).astype(float)):
            assert pk._median(a) == np.median(a)
            assert pk._percentile(a, 95.0) == pytest.approx(np.percentile(a, 95), abs=1e-12)


def test_median_of_five_and_the_median_filter():
    for perm in itertools.permutations([1.0, 2.0, 3.0, 4.0, 5.0]):
        assert pk._median5(*perm) == 3.0
    from scipy.ndimage import median_filter
    d = np.random.default_rng(3).normal(size=300)
    for taps in (1, 3, 5, 7):
        assert np.array_equal(pk._median_filter(d, taps),
                              median_filter(d, size=taps, mode='nearest'))


def test_areas_match_weld_core():
    rng = np.random.default_rng(4)
    for _ in range(50):
        u = np.sort(rng.uniform(-20, 20, 40))
        h = rng.normal(0, 3, 40)
        level = rng.normal()
        assert pk._area_below_level(u, h, level) == pytest.approx(
            area_below_level_mm2(np.column_stack((u, h)), level), rel=1e-12, abs=1e-12)
    for t, a, g, f, m in [(12, 90, 2, 1.5, 0.0), (15.28, 87.6, 2.09, 1.8, 0.6),
                          (9.87, 91.6, 2.22, 2.06, -0.8), (20, 60, 0, 0.5, 1.2)]:
        assert pk._groove_area(t, a, g, f, m) == pytest.approx(
            VGroove(t, a, g, f, misalignment_mm=m).area_mm2(), rel=1e-12)
    assert np.isnan(pk._groove_area(10.0, 90.0, -1.0, 1.0, 0.0))   # VGroove refuses it


def test_batch_equals_single_profiles():
    rng = np.random.default_rng(5)
    xs, zs = [], []
    for t, a, g, f in [(8, 60, 0.0, 1.0), (16, 105, 1.0, 2.0), (20, 120, 3.0, 3.0)]:
        x, z = synthesize_profile(VGroove(t, a, g, f), ProfilePlacement(tilt_deg=2.0),
                                  n_points=1280, noise_mm=0.02, dropout_bursts=4,
                                  outlier_fraction=0.01, rng=rng)
        xs.append(x)
        zs.append(z)
    xs.append(xs[0])
    zs.append(np.full(1280, np.inf))             # all invalid
    batch = extract_profile_batch(np.array(xs), np.array(zs))
    assert list(batch.valid) == [True, True, True, False]
    for i, (x, z) in enumerate(zip(xs, zs)):
        one = extract_profile_features(x, z)
        assert batch[i].reason == one.reason
        for name in ('thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'seam_x_mm',
                     'confidence'):
            np.testing.assert_equal(batch.column(name)[i], getattr(one, name))
    with pytest.raises(KeyError):
        batch.column('kind')
    with pytest.raises(ProfileInputError):
        extract_profile_batch(np.zeros((2, 5)), np.zeros((2, 6)))


@pytest.mark.skipif(not hasattr(pk.extract_into, 'signatures'), reason='NUMBA_DISABLE_JIT set')
def test_warm_up_compiles_every_signature_a_scan_uses():
    # a re-scan's first profile (with a reference groove) once compiled a second
    # signature of the kernel: minutes at load on a fresh clone, with the GIL held,
    # and the whole laser_profiler node frozen
    from weld_laser.profile_features import warm_up
    warm_up()
    compiled = (len(pk.extract_into.signatures), len(pk.extract_batch_into.signatures))
    x = np.linspace(-30.0, 30.0, 200)
    z = 250.0 + np.where(np.abs(x) < 8.0, 6.0 - 0.5 * np.abs(x), 0.0)
    for reference in (None, VGroove(12.0, 80.0, 1.0, 1.5)):
        extract_profile_features(x, z, reference=reference)
        extract_profile_batch(x[None, :], z[None, :], reference=reference)
        extract_profile_features(list(x), list(z), reference=reference)
    assert (len(pk.extract_into.signatures), len(pk.extract_batch_into.signatures)) == compiled
    assert compiled == (1, 1)
