"""V-groove geometry: area against the closed form and its own polyline, fill inversion."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from weld_core.errors import GeometryError
from weld_core.groove import VGroove, area_below_level_mm2, polygon_area_mm2

PAPER_JOINTS = [VGroove(15.28, 87.60, 2.09, 1.80), VGroove(15.10, 86.81, 2.10, 1.57),
                VGroove(9.87, 91.60, 2.22, 2.06)]

grooves = st.builds(
    VGroove,
    thickness_mm=st.floats(8.0, 20.0),
    groove_angle_deg=st.floats(60.0, 120.0),
    root_gap_mm=st.floats(0.0, 3.0),
    root_face_mm=st.floats(0.5, 3.0),
    length_mm=st.floats(100.0, 500.0),
)


def closed_form_area(g: VGroove) -> float:
    # A root-gap rectangle over the full thickness plus two bevel triangles.
    bevel = g.thickness_mm - g.root_face_mm
    return g.root_gap_mm * g.thickness_mm + bevel ** 2 * math.tan(
        math.radians(g.groove_angle_deg / 2))


@given(grooves)
@settings(max_examples=300, deadline=None)
def test_area_matches_closed_form_and_polyline_integral(g):
    want = closed_form_area(g)
    assert g.area_mm2() == pytest.approx(want, rel=1e-12)
    polyline = g.cross_section_polyline(plate_width_mm=80.0)
    assert area_below_level_mm2(polyline, g.thickness_mm) == pytest.approx(want, rel=1e-9)
    assert polygon_area_mm2(g.groove_polygon(g.thickness_mm)) == pytest.approx(want, rel=1e-9)


@given(grooves, st.floats(0.0, 1.0))
@settings(max_examples=300, deadline=None)
def test_fill_height_inverts_area(g, fraction):
    area = fraction * g.area_mm2()
    height = g.fill_height_for_area_mm(area)
    assert 0.0 <= height <= g.thickness_mm + 1e-9
    if g.root_gap_mm > 1e-6 or height > g.root_face_mm:
        assert g.area_mm2(height) == pytest.approx(area, rel=1e-9, abs=1e-9)


@given(grooves, st.floats(0.05, 0.95))
@settings(max_examples=200, deadline=None)
def test_filled_polyline_area_is_the_open_rest(g, fraction):
    h = g.root_face_mm + fraction * g.bevel_height_mm
    polyline = g.cross_section_polyline(80.0, fill_height_mm=h)
    assert np.all(np.diff(polyline[:, 0]) >= -1e-12)
    open_rest = area_below_level_mm2(polyline, g.thickness_mm)
    assert open_rest == pytest.approx(g.area_mm2() - g.area_mm2(h), rel=1e-9, abs=1e-9)


def test_width_at_height_and_walls():
    g = VGroove(12.0, 90.0, 2.0, 2.0)
    assert g.width_at_height_mm(0.0) == pytest.approx(2.0)
    assert g.width_at_height_mm(2.0) == pytest.approx(2.0)
    # 45 deg bevels: each wall moves out by 1 mm per mm above the root face.
    assert g.width_at_height_mm(12.0) == pytest.approx(22.0)
    assert g.top_width_mm() == pytest.approx(22.0)
    assert g.wall_x_mm(7.0, -1) == pytest.approx(-6.0)
    with pytest.raises(GeometryError):
        g.width_at_height_mm(13.0)
    with pytest.raises(GeometryError):
        g.wall_x_mm(1.0, 0)


def test_taper_and_cross_section_at():
    g = VGroove(10.0, 60.0, 1.0, 1.0, length_mm=200.0, root_gap_end_mm=3.0)
    assert g.root_gap_at(0.0) == 1.0
    assert g.root_gap_at(100.0) == pytest.approx(2.0)
    assert g.root_gap_at(500.0) == pytest.approx(3.0)
    section = g.at(100.0)
    assert section.root_gap_mm == pytest.approx(2.0) and section.root_gap_end_mm is None


def test_misalignment_polygon_area_against_polyline():
    g = VGroove(15.0, 80.0, 2.0, 1.5, misalignment_mm=0.8)
    polyline = g.cross_section_polyline(80.0)
    # Below the lower (left) top surface, the open area is the polygon's.
    assert area_below_level_mm2(polyline, g.thickness_mm) == pytest.approx(g.area_mm2(), rel=1e-9)
    h = g.fill_height_for_area_mm(60.0)
    assert g.area_mm2(h) == pytest.approx(60.0, rel=1e-6)


def test_paper_joints_have_plausible_areas():
    areas = [g.area_mm2() for g in PAPER_JOINTS]
    # Joint 1 is about 14.3 mm of bevel at ~44 deg per side plus a 2.1 mm gap.
    assert areas[0] == pytest.approx(closed_form_area(PAPER_JOINTS[0]))
    assert areas[0] > areas[2]


@pytest.mark.parametrize('field, kwargs', [
    ('thickness_mm', dict(thickness_mm=0.0)),
    ('groove_angle_deg', dict(groove_angle_deg=180.0)),
    ('root_gap_mm', dict(root_gap_mm=-0.1)),
    ('root_face_mm', dict(root_face_mm=20.0)),
    ('length_mm', dict(length_mm=float('nan'))),
])
def test_invalid_groove_names_the_field(field, kwargs):
    values = dict(thickness_mm=12.0, groove_angle_deg=90.0, root_gap_mm=2.0, root_face_mm=1.5)
    values.update(kwargs)
    with pytest.raises(GeometryError, match=field):
        VGroove(**values)
