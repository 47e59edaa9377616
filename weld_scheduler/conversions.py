"""Message <-> pure conversions of the planner: GrooveFeatures, WeldPass, WeldSchedule, markers.

Messages are SI (m, rad, m/s, kg, J/m); the pure planner is mm, deg, mm/s, g,
kJ/mm. Poses go through :mod:`weld_core.conversions`.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray
from weld_interfaces.msg import FeatureStatistic, GrooveFeatures, WeldPass, WeldSchedule

from weld_core.conversions import ConversionError, msg_to_pose, pose_to_msg
from weld_core.errors import GeometryError
from weld_core.groove import VGroove
from weld_core.units import G_PER_KG, MM_PER_M
from weld_scheduler.planner import Pass, Schedule


def groove_from_features(msg: GrooveFeatures) -> VGroove:
    """GrooveFeatures (m, rad) to a VGroove (mm, deg).

    Raises:
        ConversionError: A feature is missing (zero / not finite) or the geometry is impossible.
    """
    values = {
        'thickness_mm': msg.thickness.value * MM_PER_M,
        'groove_angle_deg': math.degrees(msg.groove_angle.value),
        'root_gap_mm': msg.root_gap.value * MM_PER_M,
        'root_face_mm': msg.root_face.value * MM_PER_M,
        'length_mm': msg.length * MM_PER_M,
    }
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        raise ConversionError(f'groove features not finite: {", ".join(bad)}')
    try:
        return VGroove(**values)
    except GeometryError as exc:
        raise ConversionError(f'groove features are not a valid V-groove: {exc}') from exc


def features_from_groove(groove: VGroove, fill_height_mm: float = 0.0,
                         remaining_area_mm2: float = 0.0) -> GrooveFeatures:
    """A VGroove (mm, deg) to GrooveFeatures (m, rad), with one sample per feature.

    Args:
        groove: The groove.
        fill_height_mm: Fill above the root face (root_offset), mm.
        remaining_area_mm2: Open area left, mm^2 (0: not measured).
    """
    def stat(value: float) -> FeatureStatistic:
        return FeatureStatistic(value=float(value), spread=0.0, samples=1, rejected=0)

    msg = GrooveFeatures()
    msg.thickness = stat(groove.thickness_mm / MM_PER_M)
    msg.groove_angle = stat(math.radians(groove.groove_angle_deg))
    msg.root_gap = stat(groove.root_gap_mm / MM_PER_M)
    msg.root_face = stat(groove.root_face_mm / MM_PER_M)
    msg.root_offset = stat(fill_height_mm / MM_PER_M)
    msg.remaining_area = float(remaining_area_mm2) / MM_PER_M ** 2
    msg.length = groove.length_mm / MM_PER_M
    msg.confidence = 1.0
    return msg


def pass_to_msg(p: Pass) -> WeldPass:
    """A planned Pass (mm, deg, g) to WeldPass (m, rad, kg, J/m); poses in the seam frame."""
    return WeldPass(
        index=p.index, layer=p.layer, pass_in_layer=p.pass_in_layer,
        wire_feed_speed=p.wire_feed_mm_s / MM_PER_M, travel_speed=p.travel_speed_mm_s / MM_PER_M,
        current=p.current_a, voltage=p.voltage_v,
        heat_input=p.heat_input_kj_mm * 1e6,             # kJ/mm -> J/m
        lateral_offset=p.offset_mm / MM_PER_M, height=p.height_mm / MM_PER_M,
        work_angle=math.radians(p.work_angle_deg), weave_width=p.weave_width_mm / MM_PER_M,
        weave_frequency=p.weave_frequency_hz, bead_area=p.bead_area_mm2 / MM_PER_M ** 2,
        consumable_mass=p.consumable_g / G_PER_KG, arc_time=p.arc_time_s,
        start_pose=pose_to_msg(p.start_pose), end_pose=pose_to_msg(p.end_pose),
        rescan_after=p.rescan_after)


def msg_to_pass(msg: WeldPass, parameter_set: str = '') -> Pass:
    """WeldPass (SI) back to a Pass (mm, deg, g); bead width/height are not in the message (0)."""
    return Pass(
        index=msg.index, layer=msg.layer, pass_in_layer=msg.pass_in_layer,
        parameter_set=parameter_set, wire_feed_mm_s=msg.wire_feed_speed * MM_PER_M,
        travel_speed_mm_s=msg.travel_speed * MM_PER_M, current_a=msg.current,
        voltage_v=msg.voltage, heat_input_kj_mm=msg.heat_input * 1e-6,
        offset_mm=msg.lateral_offset * MM_PER_M, height_mm=msg.height * MM_PER_M,
        work_angle_deg=math.degrees(msg.work_angle), weave_width_mm=msg.weave_width * MM_PER_M,
        weave_frequency_hz=msg.weave_frequency, bead_area_mm2=msg.bead_area * MM_PER_M ** 2,
        bead_width_mm=0.0, bead_height_mm=0.0, consumable_g=msg.consumable_mass * G_PER_KG,
        arc_time_s=msg.arc_time, start_pose=msg_to_pose(msg.start_pose),
        end_pose=msg_to_pose(msg.end_pose), rescan_after=msg.rescan_after)


def schedule_to_msg(schedule: Schedule, groove_msg: GrooveFeatures | None = None,
                    joint_sequence: int = 0) -> WeldSchedule:
    """A Schedule to WeldSchedule (SI).

    Args:
        schedule: The schedule.
        groove_msg: The request's groove features to echo; built from the
            schedule's groove if omitted.
        joint_sequence: The joint's place in the job.
    """
    msg = WeldSchedule(joint_sequence=joint_sequence, procedure_name=schedule.procedure_name)
    msg.groove = groove_msg if groove_msg is not None else features_from_groove(schedule.groove)
    msg.passes = [pass_to_msg(p) for p in schedule.passes]
    msg.total_cost = schedule.cost.total
    msg.cost_passes = schedule.cost.cost_passes
    msg.cost_consumable = schedule.cost.cost_consumable
    msg.cost_time = schedule.cost.cost_time
    msg.total_consumable_mass = schedule.total_consumable_g / G_PER_KG
    msg.total_arc_time = schedule.total_arc_time_s
    msg.runners_up = [r.summary() for r in schedule.runners_up]
    return msg


_TORCH_COLOUR = ColorRGBA(r=1.0, g=0.1, b=0.1, a=1.0)


def _colour(fraction: float) -> ColorRGBA:
    # A blue-to-yellow ramp by layer.
    return ColorRGBA(r=float(fraction), g=float(0.3 + 0.6 * fraction),
                     b=float(1.0 - fraction), a=0.85)


def schedule_markers(schedule: Schedule, frame_id: str, stamp, y_mm: float = 0.0) -> MarkerArray:
    """MarkerArray of a schedule for RViz / Foxglove.

    Namespace ``beads``: one LINE_STRIP per pass, its slice of the layer drawn
    in the cross-section plane y = ``y_mm`` of the seam frame; namespace
    ``torch``: one ARROW per pass along the wire, ending at its aim point;
    the first marker is a DELETEALL so stale passes vanish on re-planning.

    Args:
        schedule: The schedule.
        frame_id: Frame of the markers (``seam_<n>`` or ``base``).
        stamp: builtin_interfaces/Time.
        y_mm: Position along the seam of the drawn cross-section, mm.
    """
    markers = [Marker(action=Marker.DELETEALL)]
    markers[0].header.frame_id = frame_id
    groove = schedule.groove
    top = groove.lower_top_mm()
    by_layer: dict[int, list[Pass]] = {}
    for p in schedule.passes:
        by_layer.setdefault(p.layer, []).append(p)
    n_layers = max(len(schedule.layers) - 1, 1)
    for k, layer in enumerate(schedule.layers):
        passes = by_layer.get(layer.number, [])
        centres = [p.offset_mm for p in passes]
        cuts = [-np.inf] + [0.5 * (a + b) for a, b in zip(centres[:-1], centres[1:])] + [np.inf]
        z = np.linspace(layer.base_z_mm, layer.top_z_mm, 8)
        left = np.asarray(groove.wall_x_mm(np.minimum(z, top), -1), dtype=float)
        right = np.asarray(groove.wall_x_mm(np.minimum(z, top), +1), dtype=float)
        if layer.kind == 'cap':
            left = np.where(z > top, layer.left_wall_mm, left)
            right = np.where(z > top, layer.right_wall_mm, right)
        for j, p in enumerate(passes):
            lo, hi = np.maximum(left, cuts[j]), np.minimum(right, cuts[j + 1])
            keep = hi > lo
            outline = np.vstack([np.column_stack([lo[keep], z[keep]]),
                                 np.column_stack([hi[keep], z[keep]])[::-1]])
            if outline.shape[0] < 2:
                continue
            outline = np.vstack([outline, outline[:1]])
            m = Marker(ns='beads', id=p.index, type=Marker.LINE_STRIP, action=Marker.ADD)
            m.header.frame_id = frame_id
            m.header.stamp = stamp
            m.pose.orientation.w = 1.0
            m.scale.x = 0.0003
            m.color = _colour(k / n_layers)
            m.points = [Point(x=float(x) / MM_PER_M, y=y_mm / MM_PER_M, z=float(zz) / MM_PER_M)
                        for x, zz in outline]
            markers.append(m)
    for p in schedule.passes:
        tip = p.start_pose.position_mm + np.array([0.0, y_mm, 0.0])
        wire = p.start_pose.rotation[:, 0]
        tail = tip - 8.0 * wire
        m = Marker(ns='torch', id=p.index, type=Marker.ARROW, action=Marker.ADD)
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = 0.0004, 0.0008, 0.0015
        m.color = _TORCH_COLOUR
        m.points = [Point(x=float(v[0]) / MM_PER_M, y=float(v[1]) / MM_PER_M,
                          z=float(v[2]) / MM_PER_M) for v in (tail, tip)]
        markers.append(m)
    return MarkerArray(markers=markers)


__all__ = ['groove_from_features', 'features_from_groove', 'pass_to_msg', 'msg_to_pass',
           'schedule_to_msg', 'schedule_markers']
