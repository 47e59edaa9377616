"""Welding procedure specification (WPS): parameter sets, limits, checks.

A procedure file (YAML, see ``config/wps/paper_table_3_8.yaml``) holds:

* ``fixed_passes``: passes welded first with fixed parameters, one per layer
  (the paper's root pass and second pass);
* ``parameter_sets``: the qualified fill/cap combinations the planner
  searches per layer (the paper's Table 3.8, W_c1..W_c4);
* ``process``: arc efficiency, weaving factor, weave frequency, target
  reinforcement, cap toe overlap, and whether the cap's travel speed may be
  trimmed to deposit the exact remaining area;
* ``torch``: travel angle and the side passes' work angle;
* ``bead_model``: the constants of :class:`~weld_scheduler.bead_model.BeadModelParams`;
* ``limits``: the ranges the procedure qualifies: groove thickness, angle,
  gap, root face; current, voltage, travel speed, wire feed; heat input.

Heat input per pass (EN 1011-1): ``Q = eta * U * I / v`` in kJ/mm with U in
V, I in A and v in mm/s (``/ 1000`` for J -> kJ).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from weld_core.groove import VGroove
from weld_core.yaml_io import read_yaml
from weld_scheduler.bead_model import BeadModelParams
from weld_scheduler.errors import GrooveOutOfRangeError, ProcedureError, ProcedureLimitError

Range = tuple[float, float]


@dataclass(frozen=True)
class ParameterSet:
    """One qualified combination of welding parameters.

    Attributes:
        name: Name of the set (``Wc1``, ``root``...).
        wire_feed_mm_s: Wire feed speed, mm/s.
        travel_speed_mm_s: Nominal travel speed, mm/s.
        current_a: Mean welding current, A.
        voltage_v: Mean arc voltage, V.
        weave_width_mm: Weave width, mm; ``None`` uses the procedure's weaving factor.
        note: Source or assumption behind the numbers.
    """

    name: str
    wire_feed_mm_s: float
    travel_speed_mm_s: float
    current_a: float
    voltage_v: float
    weave_width_mm: float | None = None
    note: str = ''


@dataclass(frozen=True)
class ProcedureLimits:
    """Ranges the procedure qualifies, each ``(min, max)``.

    Attributes:
        thickness_mm: Plate thickness, mm.
        groove_angle_deg: Included groove angle, deg.
        root_gap_mm: Root gap, mm.
        root_face_mm: Root face, mm.
        current_a: Welding current, A.
        voltage_v: Arc voltage, V.
        travel_speed_mm_s: Travel speed, mm/s.
        wire_feed_mm_s: Wire feed speed, mm/s.
        heat_input_kj_mm: Heat input per pass, kJ/mm.
    """

    thickness_mm: Range
    groove_angle_deg: Range
    root_gap_mm: Range
    root_face_mm: Range
    current_a: Range
    voltage_v: Range
    travel_speed_mm_s: Range
    wire_feed_mm_s: Range
    heat_input_kj_mm: Range


@dataclass(frozen=True)
class WeldingProcedure:
    """A welding procedure: what the planner may use and the limits it must keep.

    Attributes:
        name: Procedure name.
        fixed_passes: Passes welded first, one per layer, in order (root first).
        parameter_sets: Fill/cap sets searched per layer.
        limits: Qualified ranges.
        bead_model: Bead model constants.
        arc_efficiency: Thermal efficiency eta of the process (0.8 for MAG, EN 1011-1).
        weaving_factor_mm: Weave width of passes that do not set one, mm (paper: 2 mm).
        weave_frequency_hz: Weave frequency, Hz.
        reinforcement_mm: Target cap height above the top surface, mm (paper: 1 mm).
        cap_toe_overlap_mm: How far the cap reaches onto each top surface past
            the groove edge, mm.
        trim_cap_travel_speed: Let the cap layer's travel speed deviate from the
            set's nominal (within the limits) to deposit exactly the remaining area.
        travel_angle_deg: Forehand travel angle of the torch, deg (paper: 10).
        side_work_angle_deg: Tilt of the outer passes of a layer toward their wall, deg.
        description: Free text.
        source: Where the numbers come from.
    """

    name: str
    fixed_passes: tuple[ParameterSet, ...]
    parameter_sets: tuple[ParameterSet, ...]
    limits: ProcedureLimits
    bead_model: BeadModelParams = BeadModelParams()
    arc_efficiency: float = 0.8
    weaving_factor_mm: float = 2.0
    weave_frequency_hz: float = 2.0
    reinforcement_mm: float = 1.0
    cap_toe_overlap_mm: float = 1.0
    trim_cap_travel_speed: bool = True
    cap_heat_input_band: float = 0.25
    travel_angle_deg: float = 10.0
    side_work_angle_deg: float = 10.0
    description: str = ''
    source: str = ''

    def weave_width_mm(self, parameter_set: ParameterSet) -> float:
        """Weave width a set welds with, mm."""
        if parameter_set.weave_width_mm is None:
            return self.weaving_factor_mm
        return parameter_set.weave_width_mm


def heat_input_kj_mm(current_a: float, voltage_v: float, travel_speed_mm_s: float,
                     arc_efficiency: float) -> float:
    """Heat input per unit length, ``eta * U * I / v``, kJ/mm.

    Args:
        current_a: Welding current, A.
        voltage_v: Arc voltage, V.
        travel_speed_mm_s: Travel speed, mm/s (> 0).
        arc_efficiency: Thermal efficiency eta, 0..1.
    """
    if travel_speed_mm_s <= 0.0:
        raise ProcedureLimitError(f'travel speed {travel_speed_mm_s!r} mm/s must be > 0')
    return arc_efficiency * voltage_v * current_a / travel_speed_mm_s / 1000.0


def _in_range(value: float, bounds: Range, tolerance: float = 1e-9) -> bool:
    return bounds[0] - tolerance <= value <= bounds[1] + tolerance


def check_groove(groove: VGroove, procedure: WeldingProcedure) -> None:
    """Refuse a groove the procedure does not qualify.

    Args:
        groove: The measured groove.
        procedure: The welding procedure.

    Raises:
        GrooveOutOfRangeError: Naming every feature outside its range.
    """
    limits = procedure.limits
    problems = []
    for name in ('thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'root_face_mm'):
        value = float(getattr(groove, name))
        bounds = getattr(limits, name)
        if not _in_range(value, bounds):
            problems.append(f'{name}={value:.3f} outside [{bounds[0]:g}, {bounds[1]:g}]')
    if groove.root_gap_end_mm is not None and not _in_range(groove.root_gap_end_mm,
                                                            limits.root_gap_mm):
        problems.append(f'root_gap_end_mm={groove.root_gap_end_mm:.3f} outside '
                        f'[{limits.root_gap_mm[0]:g}, {limits.root_gap_mm[1]:g}]')
    if problems:
        raise GrooveOutOfRangeError(f'groove outside procedure {procedure.name!r}: '
                                    + '; '.join(problems))


def check_pass_parameters(label: str, wire_feed_mm_s: float, travel_speed_mm_s: float,
                          current_a: float, voltage_v: float,
                          procedure: WeldingProcedure) -> float:
    """Check one pass's parameters against the limits and return its heat input.

    Args:
        label: Name of the pass for the message (``pass 3 (Wc1)``).
        wire_feed_mm_s: Wire feed speed, mm/s.
        travel_speed_mm_s: Travel speed, mm/s.
        current_a: Current, A.
        voltage_v: Voltage, V.
        procedure: The welding procedure.

    Returns:
        Heat input, kJ/mm.

    Raises:
        ProcedureLimitError: Naming every parameter outside its range.
    """
    limits = procedure.limits
    heat = heat_input_kj_mm(current_a, voltage_v, travel_speed_mm_s, procedure.arc_efficiency)
    values = (('wire_feed_mm_s', wire_feed_mm_s), ('travel_speed_mm_s', travel_speed_mm_s),
              ('current_a', current_a), ('voltage_v', voltage_v), ('heat_input_kj_mm', heat))
    problems = [f'{name}={value:.4g} outside [{getattr(limits, name)[0]:g}, '
                f'{getattr(limits, name)[1]:g}]'
                for name, value in values if not _in_range(value, getattr(limits, name))]
    if problems:
        raise ProcedureLimitError(f'{label} breaks procedure {procedure.name!r}: '
                                  + '; '.join(problems))
    return heat


# --- loading --------------------------------------------------------------------------------

def _number(data: dict, key: str, where: str, default: Any = ..., positive: bool = False) -> float:
    if key not in data:
        if default is ...:
            raise ProcedureError(f'{where}: missing key {key!r}')
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProcedureError(f'{where}.{key}={value!r} must be a finite number')
    if positive and value <= 0:
        raise ProcedureError(f'{where}.{key}={value!r} must be > 0')
    return float(value)


def _range(data: dict, key: str) -> Range:
    if key not in data:
        raise ProcedureError(f'limits: missing key {key!r}')
    value = data[key]
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value) or value[0] > value[1]):
        raise ProcedureError(f'limits.{key}={value!r} must be [min, max] with min <= max')
    return float(value[0]), float(value[1])


def _parameter_set(data: Any, where: str) -> ParameterSet:
    if not isinstance(data, dict):
        raise ProcedureError(f'{where} must be a mapping, got {type(data).__name__}')
    name = data.get('name')
    if not isinstance(name, str) or not name:
        raise ProcedureError(f'{where}: missing or empty key \'name\'')
    where = f'{where} ({name})'
    weave = data.get('weave_width_mm')
    if weave is not None:
        weave = _number(data, 'weave_width_mm', where)
        if weave < 0:
            raise ProcedureError(f'{where}.weave_width_mm={weave!r} must be >= 0')
    return ParameterSet(
        name=name,
        wire_feed_mm_s=_number(data, 'wire_feed_mm_s', where, positive=True),
        travel_speed_mm_s=_number(data, 'travel_speed_mm_s', where, positive=True),
        current_a=_number(data, 'current_a', where, positive=True),
        voltage_v=_number(data, 'voltage_v', where, positive=True),
        weave_width_mm=weave,
        note=str(data.get('note', '')),
    )


def procedure_from_dict(data: Any, source: str = '<dict>') -> WeldingProcedure:
    """Build and validate a procedure from parsed YAML.

    Every parameter set (fixed and fill) is checked against the limits, so a
    procedure that contradicts itself is refused when it is loaded.

    Args:
        data: The parsed YAML mapping.
        source: Where it came from, for messages.

    Raises:
        ProcedureError: A missing or invalid key, an empty procedure, or a
            parameter set outside the procedure's own limits.
    """
    if not isinstance(data, dict) or not data:
        raise ProcedureError(f'{source}: empty procedure (expected a mapping with '
                             f'parameter_sets and limits)')
    sets_data = data.get('parameter_sets')
    if not isinstance(sets_data, list) or not sets_data:
        raise ProcedureError(f'{source}: parameter_sets must be a non-empty list')
    fixed_data = data.get('fixed_passes', [])
    if not isinstance(fixed_data, list):
        raise ProcedureError(f'{source}: fixed_passes must be a list')
    fixed = tuple(_parameter_set(d, f'fixed_passes[{i}]') for i, d in enumerate(fixed_data))
    sets = tuple(_parameter_set(d, f'parameter_sets[{i}]') for i, d in enumerate(sets_data))
    names = [s.name for s in fixed + sets]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ProcedureError(f'{source}: duplicate parameter set names {duplicates}')

    limits_data = data.get('limits')
    if not isinstance(limits_data, dict):
        raise ProcedureError(f'{source}: missing mapping \'limits\'')
    limits = ProcedureLimits(**{f.name: _range(limits_data, f.name)
                                for f in fields(ProcedureLimits)})

    bead_data = data.get('bead_model', {}) or {}
    if not isinstance(bead_data, dict):
        raise ProcedureError(f'{source}: bead_model must be a mapping')
    known = {f.name for f in fields(BeadModelParams)}
    unknown = sorted(set(bead_data) - known)
    if unknown:
        raise ProcedureError(f'{source}: unknown bead_model keys {unknown} (known: {sorted(known)})')
    bead = BeadModelParams(**{k: _number(bead_data, k, 'bead_model') for k in bead_data})

    process = data.get('process', {}) or {}
    torch = data.get('torch', {}) or {}
    if not isinstance(process, dict) or not isinstance(torch, dict):
        raise ProcedureError(f'{source}: process and torch must be mappings')
    trim = process.get('trim_cap_travel_speed', True)
    if not isinstance(trim, bool):
        raise ProcedureError(f'process.trim_cap_travel_speed={trim!r} must be true or false')
    procedure = WeldingProcedure(
        name=str(data.get('name') or Path(source).stem),
        fixed_passes=fixed,
        parameter_sets=sets,
        limits=limits,
        bead_model=bead,
        arc_efficiency=_number(process, 'arc_efficiency', 'process', 0.8, positive=True),
        weaving_factor_mm=_number(process, 'weaving_factor_mm', 'process', 2.0),
        weave_frequency_hz=_number(process, 'weave_frequency_hz', 'process', 2.0),
        reinforcement_mm=_number(process, 'reinforcement_mm', 'process', 1.0),
        cap_toe_overlap_mm=_number(process, 'cap_toe_overlap_mm', 'process', 1.0),
        trim_cap_travel_speed=trim,
        cap_heat_input_band=_number(process, 'cap_heat_input_band', 'process', 0.25),
        travel_angle_deg=_number(torch, 'travel_angle_deg', 'torch', 10.0),
        side_work_angle_deg=_number(torch, 'side_work_angle_deg', 'torch', 10.0),
        description=str(data.get('description', '')),
        source=str(data.get('source', source)),
    )
    for name, value, low, high in (
            ('process.arc_efficiency', procedure.arc_efficiency, 0.0, 1.0),
            ('process.weaving_factor_mm', procedure.weaving_factor_mm, 0.0, 30.0),
            ('process.weave_frequency_hz', procedure.weave_frequency_hz, 0.0, 20.0),
            ('process.reinforcement_mm', procedure.reinforcement_mm, 0.0, 5.0),
            ('process.cap_toe_overlap_mm', procedure.cap_toe_overlap_mm, 0.0, 10.0),
            ('process.cap_heat_input_band', procedure.cap_heat_input_band, 0.0, 0.9),
            ('torch.travel_angle_deg', procedure.travel_angle_deg, -30.0, 30.0),
            ('torch.side_work_angle_deg', procedure.side_work_angle_deg, 0.0, 45.0)):
        if not low <= value <= high:
            raise ProcedureError(f'{source}: {name}={value!r} must be in [{low:g}, {high:g}]')
    for kind, group in (('fixed_passes', fixed), ('parameter_sets', sets)):
        for parameter_set in group:
            try:
                check_pass_parameters(f'{kind} {parameter_set.name}', parameter_set.wire_feed_mm_s,
                                      parameter_set.travel_speed_mm_s, parameter_set.current_a,
                                      parameter_set.voltage_v, procedure)
            except ProcedureLimitError as exc:
                raise ProcedureError(f'{source}: {exc}') from exc
    return procedure


def load_procedure(path: str | Path) -> WeldingProcedure:
    """Load and validate a procedure YAML file.

    Args:
        path: Path of the WPS YAML.

    Raises:
        ProcedureError: Missing or unreadable file, invalid YAML, or invalid content.
    """
    path = Path(path)
    data = read_yaml(path, ProcedureError, f'procedure file {str(path)!r}')
    return procedure_from_dict(data, str(path))


def resolve_procedure_path(path: str | Path, search_roots: tuple[Path, ...] = ()) -> Path:
    """Find a procedure file: absolute, relative to the working directory, or to a root.

    Relative paths are tried against the working directory, each of
    ``search_roots``, the repository root and the installed share directory
    (``share/weld_automation``), in that order.

    Args:
        path: The path as given (``config/wps/paper_table_3_8.yaml``).
        search_roots: Extra directories to try first after the working directory.

    Raises:
        ProcedureError: No candidate exists.
    """
    path = Path(path)
    if path.is_absolute():
        if path.is_file():
            return path
        raise ProcedureError(f'procedure file {str(path)!r} does not exist')
    repo_root = Path(__file__).resolve().parents[1]
    share = Path(sys.prefix) / 'share' / 'weld_automation'
    candidates = [Path.cwd() / path, *(Path(r) / path for r in search_roots),
                  repo_root / path, share / path]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ProcedureError(f'procedure file {str(path)!r} not found (tried: '
                         + ', '.join(str(c) for c in candidates) + ')')
