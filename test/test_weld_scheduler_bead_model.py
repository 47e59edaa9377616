"""Bead model: deposited area, shape, coverage and placement."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from weld_scheduler.bead_model import (BeadModelParams, bead_area_mm2, bead_centres_mm,
                                       bead_shape, beads_to_cover, consumable_g,
                                       travel_speed_for_area_mm_s)
from weld_scheduler.errors import ProcedureError

PARAMS = BeadModelParams()


def test_area_is_the_papers_volume_balance():
    # Wc1 of Table 3.8: 1.03 * pi * 1.2^2 / 4 * 76.63 / 5
    expected = 1.03 * math.pi * 0.36 * 76.63 / 5.0
    assert bead_area_mm2(76.63, 5.0, PARAMS) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(17.85, abs=0.01)


def test_travel_speed_inverts_area():
    area = bead_area_mm2(68.3, 5.5, PARAMS)
    assert travel_speed_for_area_mm_s(68.3, area, PARAMS) == pytest.approx(5.5)


@given(st.floats(1.0, 60.0), st.floats(0.0, 6.0))
@settings(max_examples=60, deadline=None)
def test_parabolic_shape_keeps_the_area(area, weave):
    bead = bead_shape(area, weave, PARAMS)
    assert 2.0 / 3.0 * bead.width_mm * bead.height_mm == pytest.approx(area, rel=1e-9)
    assert bead.width_mm >= math.sqrt(1.5 * area * PARAMS.aspect_ratio) - 1e-12


def test_weave_widens_and_flattens():
    plain, woven = bead_shape(17.0, 0.0, PARAMS), bead_shape(17.0, 2.0, PARAMS)
    assert woven.width_mm == pytest.approx(plain.width_mm + 2.0)
    assert woven.height_mm < plain.height_mm


def test_consumable_is_wire_volume_times_density():
    # 1 s of 100 mm/s wire: 113.1 mm^3 * 7.85 mg/mm^3
    assert consumable_g(100.0, 1.0, PARAMS) == pytest.approx(math.pi * 0.36 * 100 * 7.85e-3)


@given(st.floats(1.0, 40.0), st.floats(3.0, 15.0))
@settings(max_examples=80, deadline=None)
def test_cover_count_is_the_fewest_that_spans(width, bead_width):
    n = beads_to_cover(width, bead_width, PARAMS)
    spacing = (1 - PARAMS.neighbour_overlap) * bead_width
    span = width + 2 * PARAMS.wall_overlap_mm
    assert (n - 1) * spacing + bead_width >= span - 1e-9
    if n > 1:
        assert (n - 2) * spacing + bead_width < span


def test_centres_symmetric_and_inside():
    centres = bead_centres_mm(-8.0, 8.0, 3, 9.0, PARAMS)
    np.testing.assert_allclose(centres, -centres[::-1], atol=1e-12)
    assert centres[0] == pytest.approx(-8.0 + 4.5 - PARAMS.wall_overlap_mm)
    assert bead_centres_mm(-3.0, 5.0, 1, 9.0, PARAMS)[0] == pytest.approx(1.0)


@pytest.mark.parametrize('kwargs', [{'wire_diameter_mm': 0.0}, {'deposition_coefficient': 3.0},
                                    {'neighbour_overlap': 0.95}, {'aspect_ratio': float('nan')}])
def test_bad_constants_are_refused(kwargs):
    with pytest.raises(ProcedureError, match=next(iter(kwargs))):
        BeadModelParams(**kwargs)


def test_bad_speeds_are_refused():
    with pytest.raises(ProcedureError):
        bead_area_mm2(70.0, 0.0, PARAMS)
