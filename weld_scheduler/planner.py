"""Multi-pass planner: from a groove, a procedure and the fill so far to layers and passes.

Frame and units: the seam frame {S} of docs/ARCHITECTURE.md (x across the seam,
0 at the gap middle; y along the seam from the joint start; z up from the back
surface), mm, deg, mm/s, g, s.

How a schedule is built:

1. The procedure's fixed passes (root, second pass) come first, one per layer,
   unless already welded (``completed_passes``).
2. Fill layers follow. A layer welded with parameter set ``p`` deposits
   ``n * A_p``; its top is where the groove's open area below equals what has
   been deposited (``VGroove.fill_height_for_area_mm``), so area is conserved
   by construction. ``n`` is the fewest beads that span the layer's mid-height
   width under the overlap model (:mod:`weld_scheduler.bead_model`).
3. The layer whose deposit would reach the top surface becomes the cap: it
   deposits exactly the open area left plus the reinforcement (top opening
   plus the toe overlap on each side, times the reinforcement height), with
   the cap's travel speed trimmed within the procedure's limits if the
   procedure allows it (otherwise the cap overfills by less than one bead).
4. The set of every layer is searched: all combinations of the procedure's
   parameter sets (exhaustive up to ``PlannerOptions.max_schedules`` complete
   schedules; deeper layers then keep their parent's set). Each complete
   candidate gets a weighted cost ``C = w_p N/N* + w_c M/M* + w_t T/T*`` where
   N, M, T are its passes, consumable mass and arc time and ``*`` marks the
   best value over all candidates, so every term is 1 for the best candidate
   and a weight prices a relative excess: with C(80 %, 5 %, 15 %) one extra
   pass in 14 (7 %) costs 0.057, as much as 38 % more wire.
5. Every pass is checked against the procedure (heat input, current, voltage,
   travel speed, wire feed) and the groove against its qualified range; a
   schedule that breaks one is refused with the reason.

Re-planning: the same search from the measured fill level (height above the
root face, or the open area left), numbering passes after the welded ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from weld_core.errors import GeometryError
from weld_core.frames import Pose, matrix_to_quaternion, rotation_y, rotation_z
from weld_core.groove import VGroove
from weld_scheduler.bead_model import (Bead, bead_area_mm2, bead_centres_mm, bead_shape,
                                       beads_to_cover, consumable_g, travel_speed_for_area_mm_s)
from weld_scheduler.errors import CostWeightsError, ProcedureLimitError, ScheduleError
from weld_scheduler.wps import (ParameterSet, WeldingProcedure, check_groove,
                                check_pass_parameters)

_AREA_EPS_MM2 = 1e-9


@dataclass(frozen=True)
class CostWeights:
    """Weights of the cost function C(w_passes, w_consumable, w_time); they sum to 1.

    Attributes:
        passes: Weight of the number of passes.
        consumable: Weight of the consumable (wire) mass.
        time: Weight of the arc time.
    """

    passes: float = 0.80
    consumable: float = 0.05
    time: float = 0.15

    def __post_init__(self) -> None:
        values = (self.passes, self.consumable, self.time)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0 for v in values):
            raise CostWeightsError(f'cost weights {values} must be finite and >= 0')
        if abs(sum(values) - 1.0) > 1e-6:
            raise CostWeightsError(f'cost weights {values} sum to {sum(values):.6g}, not 1')

    @classmethod
    def parse(cls, text: str) -> CostWeights:
        """Weights from ``"0.8,0.05,0.15"`` (passes, consumable, time); percentages also work."""
        parts = [p.strip().rstrip('%') for p in text.split(',')]
        try:
            values = [float(p) for p in parts]
        except ValueError as exc:
            raise CostWeightsError(f'cost weights {text!r}: expected three numbers '
                                   f'"passes,consumable,time"') from exc
        if len(values) != 3:
            raise CostWeightsError(f'cost weights {text!r}: expected three numbers, '
                                   f'got {len(values)}')
        if sum(values) > 1.5:          # given in percent
            values = [v / 100.0 for v in values]
        return cls(*values)


PAPER_WEIGHTS = CostWeights(0.80, 0.05, 0.15)


@dataclass(frozen=True)
class PlannerOptions:
    """Search settings of the planner.

    Attributes:
        max_schedules: Most complete candidate schedules to enumerate; with
            ``k`` parameter sets the first ``floor(log_k(max_schedules))`` fill
            layers are searched exhaustively, deeper ones keep their parent's set.
        runners_up: Number of runners-up to report.
        max_layers: Refuse grooves needing more layers than this.
        max_passes_per_layer: Refuse layers needing more beads than this.
        interpass_time_s: Time added per pass to the time term (moves, cleaning), s.
    """

    max_schedules: int = 4096
    runners_up: int = 3
    max_layers: int = 40
    max_passes_per_layer: int = 15
    interpass_time_s: float = 0.0

    def __post_init__(self) -> None:
        if self.max_schedules < 1 or self.runners_up < 0 or self.max_layers < 1 \
                or self.max_passes_per_layer < 1 or not self.interpass_time_s >= 0.0:
            raise ScheduleError(f'invalid planner options {self}')


@dataclass(frozen=True)
class Pass:
    """One planned pass.

    Attributes:
        index: 1-based over the whole job (welded passes included).
        layer: 1-based layer number.
        pass_in_layer: 1-based, left (-x) to right (+x).
        parameter_set: Name of the procedure's set.
        wire_feed_mm_s: Wire feed speed, mm/s.
        travel_speed_mm_s: Travel speed, mm/s.
        current_a: Current, A.
        voltage_v: Voltage, V.
        heat_input_kj_mm: Heat input, kJ/mm.
        offset_mm: Lateral offset of the aim point from the seam middle (x in {S}), mm.
        height_mm: Height of the aim point (the layer's base) above the root face, mm.
        work_angle_deg: Tilt of the wire about the seam axis, deg; positive
            points the wire toward +x (the right wall), 0 is vertical.
        weave_width_mm: Weave width, mm (0: no weave).
        weave_frequency_hz: Weave frequency, Hz.
        bead_area_mm2: Deposited area, mm^2.
        bead_width_mm: Bead width, mm.
        bead_height_mm: Height of the free bead, mm.
        consumable_g: Wire mass fed, g.
        arc_time_s: Arc-on time, s.
        start_pose: Torch (TCP) pose in {S} at the seam start, X along the wire.
        end_pose: Torch pose in {S} at the seam end.
        rescan_after: Re-scan and re-plan after this pass (last pass of a layer).
    """

    index: int
    layer: int
    pass_in_layer: int
    parameter_set: str
    wire_feed_mm_s: float
    travel_speed_mm_s: float
    current_a: float
    voltage_v: float
    heat_input_kj_mm: float
    offset_mm: float
    height_mm: float
    work_angle_deg: float
    weave_width_mm: float
    weave_frequency_hz: float
    bead_area_mm2: float
    bead_width_mm: float
    bead_height_mm: float
    consumable_g: float
    arc_time_s: float
    start_pose: Pose = field(compare=False)
    end_pose: Pose = field(compare=False)
    rescan_after: bool = False


@dataclass(frozen=True)
class Layer:
    """One layer of the schedule.

    Attributes:
        number: 1-based layer number.
        parameter_set: Name of the set its passes use.
        passes: Number of passes.
        base_z_mm: Fill level it starts from (z in {S}), mm.
        top_z_mm: Fill level after it, mm (the cap: top surface + reinforcement).
        left_wall_mm: x of the left wall at its mid-height (cap: toe), mm.
        right_wall_mm: x of the right wall at its mid-height (cap: toe), mm.
        kind: ``fixed``, ``fill`` or ``cap``.
    """

    number: int
    parameter_set: str
    passes: int
    base_z_mm: float
    top_z_mm: float
    left_wall_mm: float
    right_wall_mm: float
    kind: str


@dataclass(frozen=True)
class CostBreakdown:
    """Totals and weighted, normalised cost terms of one candidate.

    Attributes:
        passes: Number of (remaining) passes.
        consumable_g: Total wire mass, g.
        arc_time_s: Total arc time (plus inter-pass time), s.
        cost_passes: w_passes * passes / best passes.
        cost_consumable: w_consumable * consumable / best consumable.
        cost_time: w_time * time / best time.
    """

    passes: int
    consumable_g: float
    arc_time_s: float
    cost_passes: float
    cost_consumable: float
    cost_time: float

    @property
    def total(self) -> float:
        """The weighted cost C (1.0 for a candidate best in every term)."""
        return self.cost_passes + self.cost_consumable + self.cost_time


@dataclass(frozen=True)
class Candidate:
    """A complete candidate schedule, summarised.

    Attributes:
        layer_sets: Parameter set of every fill/cap layer, bottom to top.
        passes_per_layer: Passes of every fill/cap layer.
        cost: Totals and cost terms.
    """

    layer_sets: tuple[str, ...]
    passes_per_layer: tuple[int, ...]
    cost: CostBreakdown

    def summary(self) -> str:
        """One line: layer sets, totals and cost breakdown."""
        layers = ' '.join(f'{s}x{n}' for s, n in zip(self.layer_sets, self.passes_per_layer))
        c = self.cost
        return (f'{layers} | {c.passes} passes, {c.consumable_g:.1f} g, {c.arc_time_s:.0f} s | '
                f'C={c.total:.4f} (passes {c.cost_passes:.4f} + consumable '
                f'{c.cost_consumable:.4f} + time {c.cost_time:.4f})')


@dataclass(frozen=True)
class Schedule:
    """A planned (or re-planned) schedule for one joint.

    Attributes:
        groove: The groove planned for.
        procedure_name: Name of the procedure.
        weights: Cost weights used.
        passes: The passes still to weld, in order.
        layers: Their layers.
        cost: Cost of the chosen candidate.
        runners_up: The next best candidates, best first.
        completed_passes: Passes already welded before this plan.
        start_fill_z_mm: Fill level the plan starts from (z in {S}), mm.
        target_area_mm2: Area to deposit: the open groove above the start level
            plus the reinforcement, mm^2.
        reinforcement_area_mm2: The reinforcement part of it, mm^2.
        candidates_evaluated: Complete candidates compared.
    """

    groove: VGroove
    procedure_name: str
    weights: CostWeights
    passes: tuple[Pass, ...]
    layers: tuple[Layer, ...]
    cost: CostBreakdown
    runners_up: tuple[Candidate, ...]
    completed_passes: int
    start_fill_z_mm: float
    target_area_mm2: float
    reinforcement_area_mm2: float
    candidates_evaluated: int

    @property
    def planned_area_mm2(self) -> float:
        """Sum of the planned beads' areas, mm^2."""
        return float(sum(p.bead_area_mm2 for p in self.passes))

    @property
    def total_consumable_g(self) -> float:
        """Total wire mass of the planned passes, g."""
        return float(sum(p.consumable_g for p in self.passes))

    @property
    def total_arc_time_s(self) -> float:
        """Total arc time of the planned passes, s."""
        return float(sum(p.arc_time_s for p in self.passes))


# --- internals ------------------------------------------------------------------------------

@dataclass(frozen=True)
class _LayerPlan:
    parameter_set: ParameterSet
    count: int
    base_z_mm: float
    top_z_mm: float
    left_mm: float
    right_mm: float
    bead: Bead
    travel_speed_mm_s: float
    kind: str


class _Context:
    """What every layer evaluation needs, computed once."""

    def __init__(self, groove: VGroove, procedure: WeldingProcedure) -> None:
        self.groove = groove
        self.procedure = procedure
        self.params = procedure.bead_model
        self.total_area = groove.area_mm2()
        self.top_z = groove.lower_top_mm()
        top_left = float(groove.wall_x_mm(groove.thickness_mm, -1))
        top_right = float(groove.wall_x_mm(groove.thickness_mm + groove.misalignment_mm, +1))
        toe = procedure.cap_toe_overlap_mm
        self.cap_left, self.cap_right = top_left - toe, top_right + toe
        self.reinforcement_area = (self.cap_right - self.cap_left) * procedure.reinforcement_mm
        self.nominal: dict[str, tuple[float, Bead]] = {}
        for s in procedure.fixed_passes + procedure.parameter_sets:
            area = bead_area_mm2(s.wire_feed_mm_s, s.travel_speed_mm_s, self.params)
            self.nominal[s.name] = (area, bead_shape(area, procedure.weave_width_mm(s), self.params))

    def walls(self, z_mm: float) -> tuple[float, float]:
        return float(self.groove.wall_x_mm(z_mm, -1)), float(self.groove.wall_x_mm(z_mm, +1))

    def level_for_area(self, area_mm2: float) -> float:
        return self.groove.fill_height_for_area_mm(min(area_mm2, self.total_area))


def _fixed_layer(ctx: _Context, z0: float, parameter_set: ParameterSet) -> _LayerPlan:
    """A fixed pass of the procedure from z0; the cap when its bead closes the groove.

    A re-plan after the root pass may find less open area than the fixed second
    pass deposits: within the reinforcement that pass then closes the groove
    (kind ``cap``, nothing follows); beyond it the schedule is refused.
    """
    area, bead = ctx.nominal[parameter_set.name]
    open_area = ctx.total_area - ctx.groove.area_mm2(min(z0, ctx.top_z))
    if area > open_area + ctx.reinforcement_area + _AREA_EPS_MM2:
        raise ScheduleError(f'fixed pass {parameter_set.name!r} ({area:.1f} mm^2) overfills the '
                            f'groove: only {open_area:.1f} mm^2 open above z={z0:.2f} mm and '
                            f'{ctx.reinforcement_area:.1f} mm^2 of reinforcement')
    if area >= open_area - _AREA_EPS_MM2:
        top = ctx.top_z + (area - open_area) / (ctx.cap_right - ctx.cap_left)
        return _LayerPlan(parameter_set, 1, z0, top, ctx.cap_left, ctx.cap_right, bead,
                          parameter_set.travel_speed_mm_s, 'cap')
    z1 = ctx.level_for_area(ctx.groove.area_mm2(z0) + area)
    left, right = ctx.walls(0.5 * (z0 + z1))
    return _LayerPlan(parameter_set, 1, z0, z1, left, right, bead,
                      parameter_set.travel_speed_mm_s, 'fixed')


def _fill_layer(ctx: _Context, z0: float, parameter_set: ParameterSet,
                max_count: int) -> _LayerPlan | None:
    """A fill layer of this set from z0, or None if its deposit reaches the top (the cap)."""
    area, bead = ctx.nominal[parameter_set.name]
    a0 = ctx.groove.area_mm2(z0)
    for count in range(1, max_count + 1):
        deposited = a0 + count * area
        if deposited >= ctx.total_area - _AREA_EPS_MM2:
            return None
        z1 = ctx.level_for_area(deposited)
        left, right = ctx.walls(0.5 * (z0 + z1))
        if beads_to_cover(right - left, bead.width_mm, ctx.params) <= count:
            return _LayerPlan(parameter_set, count, z0, z1, left, right, bead,
                              parameter_set.travel_speed_mm_s, 'fill')
    raise ScheduleError(f'layer at z={z0:.2f} mm with {parameter_set.name!r} needs more than '
                        f'{max_count} passes')


def _cap_layer(ctx: _Context, z0: float, parameter_set: ParameterSet,
               max_count: int) -> _LayerPlan | None:
    """The cap from z0 with this set, or None if no bead count keeps the procedure's limits."""
    procedure, params = ctx.procedure, ctx.params
    remaining = ctx.total_area - ctx.groove.area_mm2(min(z0, ctx.top_z)) + ctx.reinforcement_area
    width = ctx.cap_right - ctx.cap_left
    weave = procedure.weave_width_mm(parameter_set)
    nominal_area, nominal_bead = ctx.nominal[parameter_set.name]
    top = ctx.top_z + procedure.reinforcement_mm
    # The trimmed travel speed keeps the limits and the heat-input band around the set's
    # nominal (heat input is inversely proportional to travel speed).
    band = procedure.cap_heat_input_band
    speed_low = max(procedure.limits.travel_speed_mm_s[0],
                    parameter_set.travel_speed_mm_s / (1.0 + band))
    speed_high = min(procedure.limits.travel_speed_mm_s[1],
                     parameter_set.travel_speed_mm_s / max(1.0 - band, 1e-6))
    first = beads_to_cover(width, nominal_bead.width_mm, params)

    def nominal_cap() -> _LayerPlan | None:
        # Nominal parameters: the cap overfills by less than one bead.
        count = max(first, math.ceil(remaining / nominal_area - 1e-9))
        if count > max_count or top - z0 > params.max_layer_height_ratio * nominal_bead.height_mm:
            return None
        return _LayerPlan(parameter_set, count, z0, top, ctx.cap_left, ctx.cap_right,
                          nominal_bead, parameter_set.travel_speed_mm_s, 'cap')

    if not procedure.trim_cap_travel_speed:
        return nominal_cap()
    # Trim: the bead count whose travel speed is nearest the nominal and within limits.
    best = None
    for count in range(1, max_count + 1):
        speed = travel_speed_for_area_mm_s(parameter_set.wire_feed_mm_s, remaining / count, params)
        if speed > speed_high + 1e-9:
            break
        if speed < speed_low - 1e-9:
            continue
        bead = bead_shape(remaining / count, weave, params)
        if beads_to_cover(width, bead.width_mm, params) > count \
                or top - z0 > params.max_layer_height_ratio * bead.height_mm:
            continue
        misfit = abs(math.log(speed / parameter_set.travel_speed_mm_s))
        if best is None or misfit < best[0] - 1e-12:
            best = (misfit, count, speed, bead)
    if best is None:
        return nominal_cap()
    _, count, speed, bead = best
    return _LayerPlan(parameter_set, count, z0, top, ctx.cap_left, ctx.cap_right, bead, speed,
                      'cap')


def _layer_totals(ctx: _Context, layer: _LayerPlan, interpass_s: float) -> tuple[float, float]:
    arc = ctx.groove.length_mm / layer.travel_speed_mm_s
    mass = consumable_g(layer.parameter_set.wire_feed_mm_s, arc, ctx.params)
    return layer.count * mass, layer.count * (arc + interpass_s)


def _search(ctx: _Context, z0: float, options: PlannerOptions) -> list[tuple[_LayerPlan, ...]]:
    sets = ctx.procedure.parameter_sets
    free_depth = options.max_layers if len(sets) == 1 else \
        int(math.floor(math.log(options.max_schedules) / math.log(len(sets)) + 1e-9))
    found: list[tuple[_LayerPlan, ...]] = []

    def grow(z: float, layers: tuple[_LayerPlan, ...], parent: ParameterSet | None) -> None:
        if len(layers) >= options.max_layers:
            raise ScheduleError(f'the groove needs more than {options.max_layers} fill layers')
        choices = sets if len(layers) < free_depth or parent is None else (parent,)
        for parameter_set in choices:
            layer = _fill_layer(ctx, z, parameter_set, options.max_passes_per_layer)
            # The cap closes the groove when this layer would reach the top, and is also
            # tried one layer early when the fill layer would leave less than a bead's
            # height below the top (a sliver no layer could weld on its own).
            if layer is None or ctx.top_z - layer.top_z_mm < layer.bead.height_mm:
                cap = _cap_layer(ctx, z, parameter_set, options.max_passes_per_layer)
                if cap is not None:
                    found.append(layers + (cap,))
            if layer is not None:
                grow(layer.top_z_mm, layers + (layer,), parameter_set)

    grow(z0, (), None)
    return found


def _trim(layers: tuple[_LayerPlan, ...]) -> float:
    """How far the layers' travel speeds are from their sets' nominal (sum of |log ratio|)."""
    return sum(abs(math.log(l.travel_speed_mm_s / l.parameter_set.travel_speed_mm_s))
               for l in layers)


def _candidate_costs(ctx: _Context, fixed: tuple[_LayerPlan, ...],
                     candidates: list[tuple[_LayerPlan, ...]], weights: CostWeights,
                     options: PlannerOptions) -> list[Candidate]:
    totals = []
    for layers in candidates:
        n = m = t = 0.0
        for layer in fixed + layers:
            mass, time = _layer_totals(ctx, layer, options.interpass_time_s)
            n, m, t = n + layer.count, m + mass, t + time
        totals.append((n, m, t))
    best = [max(min(column), 1e-12) for column in zip(*totals)]
    result = []
    for layers, (n, m, t) in zip(candidates, totals):
        cost = CostBreakdown(passes=int(n), consumable_g=m, arc_time_s=t,
                             cost_passes=weights.passes * n / best[0],
                             cost_consumable=weights.consumable * m / best[1],
                             cost_time=weights.time * t / best[2])
        result.append(Candidate(tuple(layer.parameter_set.name for layer in layers),
                                tuple(layer.count for layer in layers), cost))
    return result


def _torch_pose(offset_mm: float, y_mm: float, z_mm: float, work_angle_deg: float,
                travel_angle_deg: float) -> Pose:
    # KUKA A=90, B=90-travel: tool X (the wire) points down, leaning forward along +Y
    # (forehand); the work angle then rotates it about the seam axis toward a wall.
    rotation = rotation_y(-work_angle_deg) @ rotation_z(90.0) @ rotation_y(90.0 - travel_angle_deg)
    return Pose(np.array([offset_mm, y_mm, z_mm]), matrix_to_quaternion(rotation))


def _build_passes(ctx: _Context, layers: tuple[_LayerPlan, ...], first_index: int,
                  first_layer: int) -> tuple[tuple[Pass, ...], tuple[Layer, ...]]:
    procedure, groove = ctx.procedure, ctx.groove
    passes: list[Pass] = []
    out_layers: list[Layer] = []
    index = first_index
    for number, layer in enumerate(layers, start=first_layer):
        s = layer.parameter_set
        centres = bead_centres_mm(layer.left_mm, layer.right_mm, layer.count,
                                  layer.bead.width_mm, ctx.params)
        height = max(layer.base_z_mm - groove.root_face_mm, 0.0)
        aim_z = groove.root_face_mm + height
        arc = groove.length_mm / layer.travel_speed_mm_s
        area = bead_area_mm2(s.wire_feed_mm_s, layer.travel_speed_mm_s, ctx.params)
        for k, x in enumerate(centres, start=1):
            label = f'pass {index} (layer {number}, {s.name})'
            heat = check_pass_parameters(label, s.wire_feed_mm_s, layer.travel_speed_mm_s,
                                         s.current_a, s.voltage_v, procedure)
            if layer.count == 1:
                angle = 0.0
            elif k == 1:
                angle = -procedure.side_work_angle_deg
            elif k == layer.count:
                angle = procedure.side_work_angle_deg
            else:
                angle = 0.0
            passes.append(Pass(
                index=index, layer=number, pass_in_layer=k, parameter_set=s.name,
                wire_feed_mm_s=s.wire_feed_mm_s, travel_speed_mm_s=layer.travel_speed_mm_s,
                current_a=s.current_a, voltage_v=s.voltage_v, heat_input_kj_mm=heat,
                offset_mm=float(x), height_mm=height, work_angle_deg=angle,
                weave_width_mm=layer.bead.weave_width_mm,
                weave_frequency_hz=procedure.weave_frequency_hz if layer.bead.weave_width_mm > 0
                else 0.0,
                bead_area_mm2=area, bead_width_mm=layer.bead.width_mm,
                bead_height_mm=layer.bead.height_mm,
                consumable_g=consumable_g(s.wire_feed_mm_s, arc, ctx.params), arc_time_s=arc,
                start_pose=_torch_pose(float(x), 0.0, aim_z, angle, procedure.travel_angle_deg),
                end_pose=_torch_pose(float(x), groove.length_mm, aim_z, angle,
                                     procedure.travel_angle_deg),
                rescan_after=(k == layer.count)))
            index += 1
        out_layers.append(Layer(number, s.name, layer.count, layer.base_z_mm, layer.top_z_mm,
                                layer.left_mm, layer.right_mm, layer.kind))
    return tuple(passes), tuple(out_layers)


def _start_level(ctx: _Context, fill_height_mm: float | None, remaining_area_mm2: float | None,
                 completed_passes: int) -> float | None:
    """Fill level z (mm) to plan from; None asks for the model's prediction."""
    if completed_passes == 0:
        if (fill_height_mm not in (None, 0.0)) or (remaining_area_mm2 is not None
                                                   and remaining_area_mm2 < ctx.total_area - 1e-6):
            raise ScheduleError('a measured fill was given with completed_passes=0; give the '
                                'number of welded passes')
        return 0.0
    if remaining_area_mm2 is not None:
        if not math.isfinite(remaining_area_mm2) or remaining_area_mm2 < 0.0:
            raise ScheduleError(f'remaining_area_mm2={remaining_area_mm2!r} must be >= 0')
        if remaining_area_mm2 > ctx.total_area + 1e-6:
            raise ScheduleError(f'remaining_area_mm2={remaining_area_mm2:.2f} exceeds the open '
                                f'groove {ctx.total_area:.2f} mm^2')
        return ctx.level_for_area(ctx.total_area - remaining_area_mm2)
    if fill_height_mm is not None:
        z = ctx.groove.root_face_mm + fill_height_mm
        if not math.isfinite(fill_height_mm) or fill_height_mm < 0.0 \
                or z > ctx.top_z + ctx.procedure.reinforcement_mm + 1e-6:
            raise ScheduleError(f'fill_height_mm={fill_height_mm!r} must be in [0, '
                                f'{ctx.top_z - ctx.groove.root_face_mm:.2f}] above the root face')
        return min(z, ctx.top_z)
    return None


def plan_schedule(groove: VGroove, procedure: WeldingProcedure,
                  weights: CostWeights = PAPER_WEIGHTS, fill_height_mm: float | None = None,
                  completed_passes: int = 0, remaining_area_mm2: float | None = None,
                  options: PlannerOptions = PlannerOptions(),
                  completed_layers: int | None = None) -> Schedule:
    """Plan the (remaining) passes of a joint.

    Args:
        groove: The measured groove (constant section; a tapered gap is planned
            at its widest section).
        procedure: The welding procedure.
        weights: Cost weights C(passes, consumable, time).
        fill_height_mm: Measured fill surface above the root face after the
            welded passes, mm (the paper's "root offset" after the root pass);
            ignored when ``remaining_area_mm2`` is given; ``None`` with welded
            passes uses the model's own prediction.
        completed_passes: Passes already welded (0: plan the whole joint).
        remaining_area_mm2: Measured open area left below the top surface, mm^2
            (a more robust re-planning input than a height for an uneven fill).
        options: Search settings.
        completed_layers: Layers already welded, for numbering; ``None``
            infers them from the nominal plan (a started layer counts as done).

    Returns:
        The schedule of the passes still to weld.

    Raises:
        GrooveOutOfRangeError: The groove is outside the procedure's range.
        ProcedureLimitError: A pass would break a procedure limit.
        ScheduleError: Inconsistent inputs, or no candidate keeps the limits.
    """
    if completed_passes < 0:
        raise ScheduleError(f'completed_passes={completed_passes!r} must be >= 0')
    check_groove(groove, procedure)
    if groove.root_gap_end_mm is not None:
        groove = groove.at(0.0) if groove.root_gap_mm >= groove.root_gap_end_mm \
            else groove.at(groove.length_mm)
    ctx = _Context(groove, procedure)
    z0 = _start_level(ctx, fill_height_mm, remaining_area_mm2, completed_passes)
    nominal = None
    if z0 is None or (completed_passes > 0 and completed_layers is None):
        nominal = plan_schedule(groove, procedure, weights, options=options)
        if completed_passes > len(nominal.passes):
            raise ScheduleError(f'completed_passes={completed_passes} exceeds the '
                                f'{len(nominal.passes)} passes of the nominal plan; give the '
                                f'measured fill')
    if z0 is None:
        done = nominal.passes[completed_passes - 1]
        layer = next(l for l in nominal.layers if l.number == done.layer)
        if done.pass_in_layer < layer.passes:       # mid-layer: interpolate by area
            a_base, a_top = groove.area_mm2(layer.base_z_mm), groove.area_mm2(
                min(layer.top_z_mm, ctx.top_z))
            z0 = ctx.level_for_area(a_base + (a_top - a_base) * done.pass_in_layer / layer.passes)
        else:
            z0 = min(layer.top_z_mm, ctx.top_z)
    if completed_layers is None:
        completed_layers = 0 if nominal is None else \
            nominal.passes[completed_passes - 1].layer
    fixed_sets = procedure.fixed_passes[min(completed_passes, len(procedure.fixed_passes)):]

    fixed: list[_LayerPlan] = []
    z = z0
    try:
        for parameter_set in fixed_sets:
            layer = _fixed_layer(ctx, z, parameter_set)
            fixed.append(layer)
            z = layer.top_z_mm
            if layer.kind == 'cap':
                break
        remaining = ctx.total_area - groove.area_mm2(min(z, ctx.top_z)) + ctx.reinforcement_area
        smallest = min(ctx.nominal[s.name][0] for s in procedure.parameter_sets)
        if fixed and fixed[-1].kind == 'cap':
            candidates: list[tuple[_LayerPlan, ...]] = [()]     # a fixed pass closed it
        elif z >= ctx.top_z - 1e-9 and remaining <= 0.25 * smallest and not fixed:
            candidates = [()]
        else:
            candidates = _search(ctx, z, options)
    except GeometryError as exc:
        raise ScheduleError(f'groove geometry: {exc}') from exc
    if not candidates:
        raise ProcedureLimitError(f'no cap layer of procedure {procedure.name!r} keeps the '
                                  f'travel speed within {procedure.limits.travel_speed_mm_s} mm/s')
    scored = _candidate_costs(ctx, tuple(fixed), candidates, weights, options)
    # Ties (equal cost) go to fewer passes, then to the cap nearest its nominal travel speed.
    order = sorted(range(len(scored)), key=lambda i: (
        round(scored[i].cost.total, 12), scored[i].cost.passes, round(_trim(candidates[i]), 9),
        scored[i].cost.consumable_g, scored[i].cost.arc_time_s, scored[i].layer_sets))
    chosen = order[0]
    runners, seen = [], {scored[chosen].layer_sets}
    for i in order[1:]:
        if len(runners) >= options.runners_up:
            break
        if scored[i].layer_sets not in seen:
            seen.add(scored[i].layer_sets)
            runners.append(scored[i])
    passes, layers = _build_passes(ctx, tuple(fixed) + candidates[chosen],
                                   completed_passes + 1, completed_layers + 1)
    start = min(z0, ctx.top_z)
    target = ctx.total_area - groove.area_mm2(start) + ctx.reinforcement_area
    return Schedule(groove=groove, procedure_name=procedure.name, weights=weights,
                    passes=passes, layers=layers, cost=scored[chosen].cost,
                    runners_up=tuple(runners), completed_passes=completed_passes,
                    start_fill_z_mm=z0, target_area_mm2=target,
                    reinforcement_area_mm2=ctx.reinforcement_area,
                    candidates_evaluated=len(scored))


def replan(schedule: Schedule, procedure: WeldingProcedure, completed_passes: int,
           fill_height_mm: float | None = None, remaining_area_mm2: float | None = None,
           groove: VGroove | None = None, options: PlannerOptions = PlannerOptions()) -> Schedule:
    """Re-plan the rest of a schedule after some of its passes were welded.

    Args:
        schedule: The schedule being welded.
        procedure: Its procedure.
        completed_passes: Passes welded so far (over the whole job).
        fill_height_mm: Measured fill above the root face, mm.
        remaining_area_mm2: Measured open area left, mm^2 (preferred when given).
        groove: A re-measured groove; default the schedule's.
        options: Search settings.

    Returns:
        The schedule of the remaining passes, numbered after the welded ones.
    """
    welded = [p for p in schedule.passes if p.index <= completed_passes]
    layer = welded[-1].layer if welded else None
    return plan_schedule(groove or schedule.groove, procedure, schedule.weights,
                         fill_height_mm=fill_height_mm, completed_passes=completed_passes,
                         remaining_area_mm2=remaining_area_mm2, options=options,
                         completed_layers=layer)
