"""The job report: one HTML page that works offline, and the summary (pure module).

From a :class:`weld_bringup.record.JobRecord` (and the schedules re-derived from
the measured grooves) it draws: the localisation map, the pose corrections, a
groove profile with its fitted features per joint, the cross-section with the
planned beads and the deposited fill, RSI timing, and every measured value
beside the simulation's truth where there is one. Plots are PNGs embedded as
base64, so the page needs no network and no other file.
"""

from __future__ import annotations

import base64
import html
import io
import math
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from weld_bringup.record import JobRecord, JointRecord  # noqa: E402
from weld_core.frames import Pose  # noqa: E402
from weld_scheduler.planner import Schedule  # noqa: E402
from weld_scheduler.plotting import plot_cross_section  # noqa: E402

FEATURE_KEYS = (('thickness_mm', 'thickness', 'mm'), ('groove_angle_deg', 'groove angle', 'deg'),
                ('root_gap_mm', 'root gap', 'mm'), ('root_face_mm', 'root face', 'mm'))


# --- comparisons with the truth ------------------------------------------------------

def _truth_pose(entry: dict, prefix: str) -> Pose:
    return Pose(np.array(entry[f'{prefix}_position_mm']), np.array(entry[f'{prefix}_quaternion_xyzw']))


def joint_errors(record: JobRecord, joint: JointRecord) -> dict[str, Any]:
    """Measured-minus-true figures of one joint (mm, deg); empty without ground truth.

    Keys: ``marker_translation_mm``, ``marker_rotation_deg`` (vision only),
    ``seam_start_mm``, ``seam_end_mm`` (distance of the measured seam ends from
    the true ones), ``seam_direction_deg`` (angle between measured and true seam
    lines), ``features`` (per feature: measured, true, error) and ``length``.
    """
    truth = record.truth_for(joint.sequence)
    if truth is None:
        return {}
    out: dict[str, Any] = {}
    if joint.marker_pose is not None:
        qr = truth['qr']
        true_marker = Pose(np.array(qr['pose_position_mm']), np.array(qr['pose_quaternion_xyzw']))
        out['marker_translation_mm'] = joint.marker_pose.translation_error_mm(true_marker)
        out['marker_rotation_deg'] = joint.marker_pose.rotation_error_deg(true_marker)
    if joint.measured:
        true_start = np.array(truth['seam_start_mm'])
        true_end = np.array(truth['seam_end_mm'])
        out['seam_start_mm'] = float(np.linalg.norm(joint.start_mm - true_start))
        out['seam_end_mm'] = float(np.linalg.norm(joint.end_mm - true_end))
        measured_dir = joint.end_mm - joint.start_mm
        true_dir = true_end - true_start
        if np.linalg.norm(measured_dir) > 1e-6:
            cos = measured_dir @ true_dir / (np.linalg.norm(measured_dir) * np.linalg.norm(true_dir))
            out['seam_direction_deg'] = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
        groove = truth['groove']
        features = {}
        for key, _, _ in FEATURE_KEYS:
            if key in joint.measured and key in groove:
                measured = joint.measured[key].value
                features[key] = {'measured': measured, 'true': groove[key],
                                 'error': measured - groove[key]}
        out['features'] = features
        out['length'] = {'measured': joint.length_mm, 'true': groove['length_mm'],
                         'error': joint.length_mm - groove['length_mm']}
    return out


def summary(record: JobRecord, wall_time_s: float | None = None) -> dict[str, Any]:
    """The job's summary as plain data (what summary.json holds), mm / deg / s."""
    joints = []
    for joint in record.joints:
        fill = record.fill_for(joint.sequence)
        truth = record.truth_for(joint.sequence)
        entry = {'sequence': joint.sequence, 'success': joint.success, 'message': joint.message,
                 'passes_planned': joint.passes_planned,
                 'passes_completed': joint.passes_completed, 'arc_time_s': joint.arc_time_s,
                 'compensation_deg': dict(zip(('about_x', 'about_y', 'about_z'),
                                              joint.compensation_deg)),
                 'measured': {k: v.value for k, v in joint.measured.items()},
                 'length_mm': joint.length_mm, 'errors_vs_truth': joint_errors(record, joint),
                 'layers': [{'layer': layer.layer, 'passes': layer.passes,
                             'planned_height_mm': layer.planned_height_mm,
                             'deposited_height_mm': layer.deposited_height_mm}
                            for layer in joint.layers]}
        if fill is not None and truth is not None:
            groove_area = truth['groove']['area_mm2']
            entry['fill'] = {'deposited_area_mm2': fill['deposited_area_mm2_mean'],
                             'groove_area_mm2': groove_area,
                             'fill_fraction': fill['fill_fraction_mean'],
                             'fill_fraction_welded': fill.get('fill_fraction_welded_median'),
                             'welded_length_mm': fill.get('deposited_length_mm'),
                             'joint_length_mm': truth['groove'].get('length_mm'),
                             'fill_height_mm': fill.get('fill_height_mm_centre_mean'),
                             'thickness_mm': truth['groove']['thickness_mm']}
        joints.append(entry)
    rsi = record.rsi
    out = {'state': record.final_state, 'message': record.final_message,
           'errors': list(record.errors), 'sim_time_s': record.sim_duration_s,
           'joints': joints, 'messages_recorded': record.message_count,
           'rsi': None if rsi is None else {'max_robot_delay': rsi.max_robot_delay,
                                            'late_replies': int(rsi.late_replies[-1]),
                                            'rsi_stops': rsi.rsi_stops,
                                            'link_gaps': rsi.link_gaps,
                                            'malformed_packets': rsi.malformed_packets}}
    if wall_time_s is not None:
        out['wall_time_s'] = wall_time_s
        out['sim_over_wall'] = record.sim_duration_s / wall_time_s if wall_time_s > 0 else None
    return out


# --- figures -------------------------------------------------------------------------

def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=110)
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode('ascii')


def _img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def localisation_map(record: JobRecord) -> str:
    """Top view (base X-Y): true seams, measured seams, marker frames; base64 PNG."""
    fig, ax = plt.subplots(figsize=(7, 6))
    for joint in record.joints:
        truth = record.truth_for(joint.sequence)
        if truth is not None:
            start, end = np.array(truth['seam_start_mm']), np.array(truth['seam_end_mm'])
            ax.plot([start[0], end[0]], [start[1], end[1]], color='0.6', lw=6, alpha=0.6,
                    label='true seam' if joint is record.joints[0] else None)
        if joint.measured:
            ax.plot([joint.start_mm[0], joint.end_mm[0]], [joint.start_mm[1], joint.end_mm[1]],
                    color='tab:red', lw=1.5,
                    label='measured seam' if joint is record.joints[0] else None)
        if joint.marker_pose is not None:
            origin = joint.marker_pose.position_mm
            axis_y = joint.marker_pose.rotation[:, 1] * 40.0
            ax.annotate('', xy=(origin[0] + axis_y[0], origin[1] + axis_y[1]),
                        xytext=(origin[0], origin[1]),
                        arrowprops={'arrowstyle': '->', 'color': 'tab:blue'})
            ax.text(origin[0], origin[1], f' W{joint.sequence}', color='tab:blue', fontsize=8)
    ax.set_aspect('equal')
    ax.set_xlabel('base X, mm')
    ax.set_ylabel('base Y, mm')
    ax.set_title('Localisation: marker frames {W} (Y axis) and seams')
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc='best', fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig)


def profile_plot(joint: JointRecord) -> str | None:
    """One laser profile with its extracted root middle; base64 PNG or None."""
    sample = joint.profile
    if sample is None:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.5))
    valid = np.isfinite(sample.z_mm)
    ax.plot(sample.x_mm[valid], sample.z_mm[valid], '.', ms=1.5, color='0.3', label='profile')
    ax.plot([sample.seam_x_mm], [sample.seam_z_mm], 'x', color='tab:red', ms=10, mew=2,
            label='root middle')
    text = ', '.join(f'{label} {sample.features[key]:.2f} {unit}'
                     for key, label, unit in FEATURE_KEYS if key in sample.features)
    ax.set_title(f'joint {joint.sequence}: profile mid-seam — {text}', fontsize=8)
    ax.invert_yaxis()   # z grows away from the sensor
    ax.set_xlabel('x across the laser line, mm (scancontrol)')
    ax.set_ylabel('distance from the sensor z, mm')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig)


def cross_section_plot(record: JobRecord, joint: JointRecord, schedule: Schedule | None) -> str | None:
    """Planned beads on the measured groove, with the simulated fill level; base64 PNG or None."""
    if schedule is None:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_cross_section(ax, schedule, f'joint {joint.sequence}: {len(schedule.passes)} planned '
                                     f'passes, {joint.passes_completed} welded')
    fill = record.fill_for(joint.sequence)
    if fill is not None and fill.get('fill_height_mm_centre_mean') is not None:
        level = fill['fill_height_mm_centre_mean']
        ax.axhline(level, color='tab:red', lw=1.2, ls='--',
                   label=f'deposited: mean fill {level:.2f} mm, '
                         f'{100 * fill["fill_fraction_mean"]:.0f} % of the groove area')
        ax.legend(fontsize=7, loc='lower right')
    return _png(fig)


def rsi_plot(record: JobRecord) -> str | None:
    """The controller's late-packet counter and the bridge's late replies over time; PNG."""
    rsi = record.rsi
    if rsi is None or rsi.time_s.size == 0:
        return None
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.step(rsi.time_s, rsi.robot_delay, where='post', label='controller Delay (late in a row)')
    ax.step(rsi.time_s, rsi.late_replies, where='post', label='late replies (total)')
    ax.set_xlabel('sim time, s')
    ax.set_ylabel('packets')
    ax.set_title(f'RSI link: max Delay {rsi.max_robot_delay}, '
                 f'{int(rsi.late_replies[-1])} late replies, {rsi.rsi_stops} RSI stops, '
                 f'{rsi.link_gaps} packet gaps',
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig)


# --- HTML ----------------------------------------------------------------------------

def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return '—'
    if isinstance(value, float):
        return f'{value:.{digits}f}' if math.isfinite(value) else '—'
    return html.escape(str(value))


def _table(headers: list[str], rows: list[list[Any]]) -> str:
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in headers)
    body = ''.join('<tr>' + ''.join(f'<td>{_fmt(v)}</td>' for v in row) + '</tr>' for row in rows)
    return f'<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


_STYLE = """
body{font-family:sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
td,th{border:1px solid #bbb;padding:3px 8px;text-align:right;font-size:13px}
th{background:#eee}
h2{border-bottom:2px solid #444;padding-bottom:2px;margin-top:1.6em}
img{max-width:100%;border:1px solid #ddd;margin:4px 0}
.ok{color:#080;font-weight:bold}.bad{color:#b00;font-weight:bold}
"""


def render_html(record: JobRecord, schedules: dict[int, Schedule],
                wall_time_s: float | None = None, title: str = 'Welding job report') -> str:
    """The whole report as one self-contained HTML page.

    Args:
        record: The job record.
        schedules: Per joint sequence, the schedule drawn in the cross-section.
        wall_time_s: Wall time of the job, s, if known.
        title: Page title.
    """
    facts = summary(record, wall_time_s)
    state_class = 'ok' if record.final_state == 'DONE' else 'bad'
    parts = [f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}'
             f'</title><style>{_STYLE}</style></head><body>',
             f'<h1>{html.escape(title)}</h1>',
             f'<p>Job state: <span class="{state_class}">{html.escape(record.final_state)}'
             f'</span> — {html.escape(record.final_message)}<br>Sim time {_fmt(facts["sim_time_s"], 1)} s'
             + (f', wall time {_fmt(wall_time_s, 1)} s' if wall_time_s else '')
             + f'; {record.message_count} messages recorded in <code>'
             f'{html.escape(str(record.bag_path.name))}</code>.</p>']
    if record.errors:
        parts.append('<p class="bad">Errors:</p><ul>' + ''.join(
            f'<li>{html.escape(e)}</li>' for e in record.errors) + '</ul>')
    parts.append('<h2>Joints</h2>')
    parts.append(_table(
        ['joint', 'result', 'passes planned', 'passes welded', 'arc time s', 'message'],
        [[j.sequence, 'welded' if j.success else 'FAILED', j.passes_planned, j.passes_completed,
          j.arc_time_s, j.message] for j in record.joints]))

    parts.append('<h2>Localisation and pose corrections</h2>')
    parts.append(_img(localisation_map(record), 'localisation map'))
    rows = []
    for joint in record.joints:
        errors = joint_errors(record, joint)
        rows.append([joint.sequence, errors.get('marker_translation_mm'),
                     errors.get('marker_rotation_deg'), *joint.compensation_deg,
                     errors.get('seam_start_mm'), errors.get('seam_end_mm'),
                     errors.get('seam_direction_deg')])
    parts.append(_table(['joint', 'vision pose error mm', 'vision rotation error deg',
                         'correction about X deg', 'about Y deg', 'about Z deg',
                         'seam start error mm', 'seam end error mm', 'seam direction error deg'],
                        rows))

    parts.append('<h2>Groove features: measured against the truth</h2>')
    rows = []
    for joint in record.joints:
        errors = joint_errors(record, joint).get('features', {})
        for key, label, unit in FEATURE_KEYS:
            measured = joint.measured.get(key)
            if measured is None:
                continue
            entry = errors.get(key, {})
            rows.append([joint.sequence, f'{label} ({unit})', measured.value, measured.spread,
                         measured.samples, entry.get('true'), entry.get('error')])
        length = joint_errors(record, joint).get('length')
        if length:
            rows.append([joint.sequence, 'length (mm)', length['measured'], None, None,
                         length['true'], length['error']])
    parts.append(_table(['joint', 'feature', 'measured', 'spread', 'samples', 'true', 'error'],
                        rows))

    for joint in record.joints:
        parts.append(f'<h2>Joint {joint.sequence}</h2>')
        profile = profile_plot(joint)
        if profile:
            parts.append(_img(profile, f'joint {joint.sequence} profile'))
        section = cross_section_plot(record, joint, schedules.get(joint.sequence))
        if section:
            parts.append(_img(section, f'joint {joint.sequence} cross-section'))
        schedule = schedules.get(joint.sequence)
        if schedule is not None:
            parts.append(_table(
                ['pass', 'layer', 'in layer', 'wire feed mm/s', 'travel mm/s', 'offset mm',
                 'height mm', 'work angle deg', 'weave mm', 'consumable g', 'arc time s'],
                [[p.index, p.layer, p.pass_in_layer, p.wire_feed_mm_s, p.travel_speed_mm_s,
                  p.offset_mm, p.height_mm, p.work_angle_deg, p.weave_width_mm, p.consumable_g,
                  p.arc_time_s] for p in schedule.passes]))
        if joint.layers:
            parts.append(_table(
                ['layer', 'passes', 'planned height mm', 'deposited height mm (true, centre)',
                 'deposited - planned mm'],
                [[layer.layer, layer.passes, layer.planned_height_mm, layer.deposited_height_mm,
                  layer.deposited_height_mm - layer.planned_height_mm]
                 for layer in joint.layers]))
        fill = facts['joints'][record.joints.index(joint)].get('fill')
        if fill:
            parts.append(_table(['deposited area mm² (seam mean)', 'groove area mm²',
                                 'fill fraction (seam mean)', 'fill fraction (welded, median)',
                                 'welded length mm', 'joint length mm',
                                 'fill height mm (centre)', 'plate thickness mm'],
                                [[fill['deposited_area_mm2'], fill['groove_area_mm2'],
                                  fill['fill_fraction'], fill.get('fill_fraction_welded'),
                                  fill.get('welded_length_mm'), fill.get('joint_length_mm'),
                                  fill['fill_height_mm'], fill['thickness_mm']]]))

    parts.append('<h2>RSI timing</h2>')
    rsi = rsi_plot(record)
    parts.append(_img(rsi, 'RSI timing') if rsi else '<p>No /rsi/state recorded.</p>')
    parts.append('</body></html>')
    return '\n'.join(parts)
