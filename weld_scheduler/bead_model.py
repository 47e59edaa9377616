"""Bead model: deposited area, bead width and height, overlap and placement of beads.

All lengths in mm in the seam cross-section (x across the seam, z up, frame {S}),
speeds in mm/s, masses in g.

Deposited area of one pass (the volume balance of the wire, as in the
reference paper's planner, Loukas et al. 2022 and its ref. [45])::

    A = a_H * (pi * d^2 / 4) * v_wire / v_travel

``a_H`` is the paper's deposition coefficient (1.03): it lumps what the
simple volume balance misses (bead porosity, measured vs nominal wire
diameter, spatter loss), fitted on the paper's own trials.

Bead shape. A free bead is a parabolic segment (width ``w``, height ``h``,
``A = 2/3 w h``), the shape most bead-geometry studies fit to GMAW beads on
plate. Without weaving its width/height ratio is ``aspect_ratio`` (an
assumption, 3.0 by default: GMAW beads on plate lie at about 2.5 to 4), so
``w0 = sqrt(1.5 * A * aspect_ratio)``. Weaving widens the bead by the weave
width (the torch sweeps that much further to each side at the same area):
``w = w0 + weave``, ``h = 1.5 * A / w``.

Overlap model (how beads in a layer are placed):

* neighbours: the centre distance of two beads in a layer is at most
  ``(1 - neighbour_overlap) * w``. 0.3 by default: for parabolic beads a
  centre distance of about two thirds to three quarters of the width gives a
  flat layer (the "tangent overlapping" result for parabolic bead profiles);
* walls: the outer bead of a layer reaches ``wall_overlap_mm`` past the groove
  wall at the layer's mid-height (0.5 mm by default, an assumption: sidewall
  fusion needs the arc to melt into the bevel face);
* a layer needs the fewest beads ``n`` with ``(n - 1) * s + w >= W + 2 e``
  (``W`` the layer's mid-height width, ``s`` the maximum centre distance,
  ``e`` the wall overlap); the beads' centres are then spread evenly between
  ``wall + w/2 - e`` on each side.

Area is conserved by construction: the planner stacks layers by the area the
beads deposit (the groove's own ``fill_height_for_area_mm``), never by the
bead height, so the overlap model only decides how many beads a layer needs
and where they go.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weld_scheduler.errors import ProcedureError


@dataclass(frozen=True)
class BeadModelParams:
    """Constants of the bead model; each with its source.

    Attributes:
        wire_diameter_mm: Solid wire diameter, mm (paper: 1.2 mm).
        deposition_coefficient: a_H, deposited area over the wire volume
            balance (paper: 1.03).
        density_g_cm3: Density of the deposited steel, g/cm^3 (7.85 for
            carbon steel).
        aspect_ratio: Width/height of a free bead without weaving (assumption,
            3.0; GMAW beads on plate are about 2.5 to 4).
        neighbour_overlap: Minimum overlap of neighbouring beads as a fraction
            of the bead width (0.3, tangent-overlap result for parabolic beads).
        wall_overlap_mm: How far the outer bead reaches past the groove wall,
            mm (assumption, 0.5 mm, for sidewall fusion).
        max_layer_height_ratio: Thickest layer, as a multiple of its beads'
            free height (assumption, 1.3: beads confined between walls or
            neighbours pile up, but a layer much thicker than its beads means
            the area came from a too slow travel speed, not from the bead).
    """

    wire_diameter_mm: float = 1.2
    deposition_coefficient: float = 1.03
    density_g_cm3: float = 7.85
    aspect_ratio: float = 3.0
    neighbour_overlap: float = 0.3
    wall_overlap_mm: float = 0.5
    max_layer_height_ratio: float = 1.3

    def __post_init__(self) -> None:
        checks = (
            ('wire_diameter_mm', 0.3 <= self.wire_diameter_mm <= 5.0, 'must be in [0.3, 5] mm'),
            ('deposition_coefficient', 0.5 <= self.deposition_coefficient <= 2.0,
             'must be in [0.5, 2]'),
            ('density_g_cm3', 1.0 <= self.density_g_cm3 <= 25.0, 'must be in [1, 25] g/cm^3'),
            ('aspect_ratio', 0.5 <= self.aspect_ratio <= 20.0, 'must be in [0.5, 20]'),
            ('neighbour_overlap', 0.0 <= self.neighbour_overlap < 0.9, 'must be in [0, 0.9)'),
            ('wall_overlap_mm', 0.0 <= self.wall_overlap_mm <= 5.0, 'must be in [0, 5] mm'),
            ('max_layer_height_ratio', 1.0 <= self.max_layer_height_ratio <= 10.0,
             'must be in [1, 10]'),
        )
        for name, ok, rule in checks:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or not ok:
                raise ProcedureError(f'bead_model.{name}={value!r} {rule}')

    @property
    def wire_area_mm2(self) -> float:
        """Cross-section of the wire, mm^2."""
        return math.pi * self.wire_diameter_mm ** 2 / 4.0


@dataclass(frozen=True)
class Bead:
    """Cross-section of one bead.

    Attributes:
        area_mm2: Deposited area, mm^2.
        width_mm: Bead width including the weave, mm.
        height_mm: Height of the free parabolic bead, mm.
        weave_width_mm: Weave width (peak to peak), mm.
    """

    area_mm2: float
    width_mm: float
    height_mm: float
    weave_width_mm: float


def bead_area_mm2(wire_feed_mm_s: float, travel_speed_mm_s: float,
                  params: BeadModelParams) -> float:
    """Deposited area of one pass, ``a_H * pi d^2/4 * v_wire / v_travel``, mm^2.

    Args:
        wire_feed_mm_s: Wire feed speed, mm/s.
        travel_speed_mm_s: Travel speed, mm/s (> 0).
        params: Bead model constants.
    """
    if travel_speed_mm_s <= 0.0 or wire_feed_mm_s <= 0.0:
        raise ProcedureError(f'wire feed {wire_feed_mm_s!r} and travel speed '
                             f'{travel_speed_mm_s!r} mm/s must be > 0')
    return params.deposition_coefficient * params.wire_area_mm2 * wire_feed_mm_s / travel_speed_mm_s


def travel_speed_for_area_mm_s(wire_feed_mm_s: float, area_mm2: float,
                               params: BeadModelParams) -> float:
    """Travel speed that deposits a given area at a wire feed speed, mm/s (inverse of bead_area_mm2)."""
    if area_mm2 <= 0.0:
        raise ProcedureError(f'bead area {area_mm2!r} mm^2 must be > 0')
    return params.deposition_coefficient * params.wire_area_mm2 * wire_feed_mm_s / area_mm2


def bead_shape(area_mm2: float, weave_width_mm: float, params: BeadModelParams) -> Bead:
    """Width and height of a bead from its area and weave width (parabolic segment).

    Args:
        area_mm2: Deposited area, mm^2 (> 0).
        weave_width_mm: Weave width, mm (>= 0).
        params: Bead model constants.
    """
    if area_mm2 <= 0.0 or weave_width_mm < 0.0:
        raise ProcedureError(f'bead area {area_mm2!r} must be > 0 and weave width '
                             f'{weave_width_mm!r} >= 0')
    free_width = math.sqrt(1.5 * area_mm2 * params.aspect_ratio)
    width = free_width + weave_width_mm
    return Bead(area_mm2=area_mm2, width_mm=width, height_mm=1.5 * area_mm2 / width,
                weave_width_mm=weave_width_mm)


def consumable_g(wire_feed_mm_s: float, arc_time_s: float, params: BeadModelParams) -> float:
    """Mass of wire fed during a pass, g.

    Args:
        wire_feed_mm_s: Wire feed speed, mm/s.
        arc_time_s: Arc-on time, s.
        params: Bead model constants (wire diameter, density).
    """
    volume_mm3 = params.wire_area_mm2 * wire_feed_mm_s * arc_time_s
    return volume_mm3 * params.density_g_cm3 * 1e-3


def beads_to_cover(layer_width_mm: float, bead_width_mm: float, params: BeadModelParams) -> int:
    """Fewest beads that span a layer with the overlap model.

    Args:
        layer_width_mm: Width between the walls at the layer's mid-height, mm.
        bead_width_mm: Bead width, mm.
        params: Bead model constants (neighbour and wall overlap).

    Returns:
        n >= 1 with ``(n - 1) * (1 - overlap) * w + w >= W + 2 * wall_overlap``.
    """
    span = layer_width_mm + 2.0 * params.wall_overlap_mm
    if bead_width_mm >= span:
        return 1
    spacing = (1.0 - params.neighbour_overlap) * bead_width_mm
    return 1 + int(math.ceil((span - bead_width_mm) / spacing - 1e-9))


def bead_centres_mm(left_wall_mm: float, right_wall_mm: float, count: int,
                    bead_width_mm: float, params: BeadModelParams) -> np.ndarray:
    """Lateral positions of the beads of a layer, left to right, mm in {S}.

    One bead sits in the middle of the walls; more beads put the outer ones
    ``w/2 - wall_overlap`` inside their walls and the rest evenly between.

    Args:
        left_wall_mm: x of the left wall at the layer's mid-height, mm.
        right_wall_mm: x of the right wall at the layer's mid-height, mm.
        count: Number of beads (>= 1).
        bead_width_mm: Bead width, mm.
        params: Bead model constants.
    """
    if count < 1:
        raise ProcedureError(f'bead count {count!r} must be >= 1')
    middle = 0.5 * (left_wall_mm + right_wall_mm)
    if count == 1:
        return np.array([middle])
    inset = bead_width_mm / 2.0 - params.wall_overlap_mm
    first, last = left_wall_mm + inset, right_wall_mm - inset
    if first >= last:       # beads wider than the layer: stack them at the middle
        return np.full(count, middle)
    return np.linspace(first, last, count)


def parabolic_bead_outline(centre_x_mm: float, base_z_mm: float, bead: Bead,
                           samples: int = 21) -> np.ndarray:
    """Outline of a free parabolic bead standing on a level, for drawing, mm.

    Args:
        centre_x_mm: Bead centre x, mm.
        base_z_mm: Level the bead stands on, mm.
        bead: The bead's shape.
        samples: Points along the parabola.

    Returns:
        (samples, 2) x, z points from left toe to right toe.
    """
    u = np.linspace(-1.0, 1.0, samples)
    x = centre_x_mm + u * bead.width_mm / 2.0
    z = base_z_mm + bead.height_mm * (1.0 - u * u)
    return np.column_stack([x, z])
