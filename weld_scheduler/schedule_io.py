"""Schedule tables and files: rows in the paper's columns, CSV, YAML, JSON; GROOVE.yaml.

Files are written atomically (a temporary file in the target folder, then
``os.replace``), so a failed run never leaves a half-written schedule.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from weld_core.files import write_text_atomic
from weld_core.errors import GeometryError
from weld_core.groove import VGroove
from weld_core.yaml_io import read_yaml_mapping
from weld_scheduler.errors import GrooveFileError
from weld_scheduler.planner import Schedule

GROOVE_KEYS = ('thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'root_face_mm', 'length_mm')

# (key, header, format) in the paper's column order.
COLUMNS = (
    ('pass', 'pass', '{:d}'),
    ('layer', 'layer', '{:d}'),
    ('pass_in_layer', 'in layer', '{:d}'),
    ('parameter_set', 'set', '{}'),
    ('wire_feed_mm_s', 'wire feed mm/s', '{:.2f}'),
    ('travel_speed_mm_s', 'travel mm/s', '{:.2f}'),
    ('offset_mm', 'offset mm', '{:+.2f}'),
    ('height_mm', 'height mm', '{:.2f}'),
    ('work_angle_deg', 'work angle deg', '{:+.1f}'),
    ('weave_width_mm', 'weave mm', '{:.1f}'),
    ('consumable_g', 'consumable g', '{:.1f}'),
    ('arc_time_s', 'arc time s', '{:.1f}'),
)


def load_groove(path: str | Path) -> VGroove:
    """Read a GROOVE.yaml (thickness_mm, groove_angle_deg, root_gap_mm, root_face_mm, length_mm).

    Args:
        path: The file.

    Raises:
        GrooveFileError: Unreadable file, invalid YAML, a missing or
            non-numeric key, or an impossible geometry.
    """
    path = Path(path)
    data = read_yaml_mapping(path, GrooveFileError, f'groove file {str(path)!r}',
                             expected=f'a mapping of {", ".join(GROOVE_KEYS)}')
    missing = [k for k in GROOVE_KEYS if k not in data]
    if missing:
        raise GrooveFileError(f'groove file {str(path)!r} is missing {", ".join(missing)}')
    values = {}
    for key in GROOVE_KEYS:
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise GrooveFileError(f'groove file {str(path)!r}: {key}={value!r} must be a number')
        values[key] = float(value)
    try:
        return VGroove(**values)
    except GeometryError as exc:
        raise GrooveFileError(f'groove file {str(path)!r}: {exc}') from exc


def pass_rows(schedule: Schedule) -> list[dict[str, Any]]:
    """One dict per pass with the JSON/CSV field names (``pass``, ``layer``, ...).

    Args:
        schedule: The schedule.
    """
    rows = []
    for p in schedule.passes:
        x, y, z, a, b, c = p.start_pose.to_kuka()
        rows.append({
            'pass': p.index, 'layer': p.layer, 'pass_in_layer': p.pass_in_layer,
            'parameter_set': p.parameter_set,
            'wire_feed_mm_s': p.wire_feed_mm_s, 'travel_speed_mm_s': p.travel_speed_mm_s,
            'offset_mm': p.offset_mm, 'height_mm': p.height_mm,
            'work_angle_deg': p.work_angle_deg, 'weave_width_mm': p.weave_width_mm,
            'consumable_g': p.consumable_g, 'arc_time_s': p.arc_time_s,
            'current_a': p.current_a, 'voltage_v': p.voltage_v,
            'heat_input_kj_mm': p.heat_input_kj_mm, 'bead_area_mm2': p.bead_area_mm2,
            'bead_width_mm': p.bead_width_mm, 'bead_height_mm': p.bead_height_mm,
            'weave_frequency_hz': p.weave_frequency_hz, 'rescan_after': p.rescan_after,
            'start_pose_kuka': [x, y, z, a, b, c],
            'end_pose_kuka': list(p.end_pose.to_kuka()),
        })
    return rows


def schedule_to_dict(schedule: Schedule) -> dict[str, Any]:
    """The whole schedule as plain data (for JSON and YAML), mm / deg / g / s.

    Args:
        schedule: The schedule.
    """
    c = schedule.cost
    return {
        'procedure': schedule.procedure_name,
        'groove': {k: getattr(schedule.groove, k) for k in GROOVE_KEYS},
        'weights': asdict(schedule.weights),
        'completed_passes': schedule.completed_passes,
        'start_fill_z_mm': schedule.start_fill_z_mm,
        'target_area_mm2': schedule.target_area_mm2,
        'planned_area_mm2': schedule.planned_area_mm2,
        'reinforcement_area_mm2': schedule.reinforcement_area_mm2,
        'total_passes': len(schedule.passes),
        'total_consumable_g': schedule.total_consumable_g,
        'total_arc_time_s': schedule.total_arc_time_s,
        'cost': {'total': c.total, 'passes': c.cost_passes, 'consumable': c.cost_consumable,
                 'time': c.cost_time},
        'candidates_evaluated': schedule.candidates_evaluated,
        'runners_up': [r.summary() for r in schedule.runners_up],
        'layers': [asdict(layer) for layer in schedule.layers],
        'passes': pass_rows(schedule),
    }


def format_table(schedule: Schedule) -> str:
    """The schedule as a fixed-width text table in the paper's columns, with totals."""
    headers = [h for _, h, _ in COLUMNS]
    body = [[fmt.format(row[key]) for key, _, fmt in COLUMNS] for row in pass_rows(schedule)]
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h)
              for i, h in enumerate(headers)]
    lines = ['  '.join(h.rjust(w) for h, w in zip(headers, widths)),
             '  '.join('-' * w for w in widths)]
    lines += ['  '.join(v.rjust(w) for v, w in zip(r, widths)) for r in body]
    c = schedule.cost
    lines.append('')
    lines.append(f'{len(schedule.passes)} passes in {len(schedule.layers)} layers, '
                 f'{schedule.total_consumable_g:.1f} g wire, {schedule.total_arc_time_s:.0f} s arc; '
                 f'bead area {schedule.planned_area_mm2:.2f} of {schedule.target_area_mm2:.2f} mm^2')
    lines.append(f'cost C{tuple(round(v, 4) for v in asdict(schedule.weights).values())} = '
                 f'{c.total:.4f} (passes {c.cost_passes:.4f}, consumable {c.cost_consumable:.4f}, '
                 f'time {c.cost_time:.4f}) over {schedule.candidates_evaluated} candidates')
    for k, runner in enumerate(schedule.runners_up, start=1):
        lines.append(f'runner-up {k}: {runner.summary()}')
    return '\n'.join(lines)


def schedule_csv(schedule: Schedule) -> str:
    """The passes as CSV text (header row, then one row per pass)."""
    rows = pass_rows(schedule)
    keys = [k for k in rows[0] if not k.endswith('_kuka')] if rows else [k for k, _, _ in COLUMNS]
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=keys, extrasaction='ignore', lineterminator='\n')
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


write_atomic = write_text_atomic  # the shared atomic writer (weld_core.files)


def write_schedule_files(schedule: Schedule, folder: str | Path,
                         stem: str = 'schedule') -> tuple[Path, Path]:
    """Write ``<stem>.csv`` and ``<stem>.yaml`` atomically into a folder (created if needed).

    Returns:
        The CSV and YAML paths.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    csv_path = write_atomic(folder / f'{stem}.csv', schedule_csv(schedule))
    yaml_path = write_atomic(folder / f'{stem}.yaml',
                             yaml.safe_dump(schedule_to_dict(schedule), sort_keys=False))
    return csv_path, yaml_path
