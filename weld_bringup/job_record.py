"""Read a job's record from its bag: the conversion from messages to :mod:`weld_bringup.record`.

A job's record is its bag: every topic the graph published. This module reads
the topics the report needs and turns the messages into the frozen dataclasses
of :mod:`weld_bringup.record`, in welding units (mm, deg, s).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message

from weld_bringup.bag import bag_info, read_bag
from weld_bringup.introspection import import_message_type
from weld_bringup.record import (FillRecord, JobRecord, JobRecordError, JointRecord,
                                 MeasuredFeature, PlanRecord, ProfileSample, RsiRecord,
                                 welded_layers)
from weld_core.conversions import (ConversionError, msg_to_point, msg_to_pose,
                                   pointcloud2_to_profile)
from weld_core.frames import Pose
from weld_scheduler.conversions import groove_from_features

FEATURE_TOPICS = ('/job/joint_results', '/job/status', '/sim/ground_truth', '/rsi/state',
                  '/laser/profile_features', '/planner/schedule', '/localization/joints')
PROFILE_TOPIC = '/scancontrol_pointcloud'
#: The controller's default Timeout (late packets in a row that stop RSI).
RSI_TIMEOUT_PACKETS = 100


_TO_DEG = math.degrees(1.0)
_FEATURE_FIELDS = (('thickness', 'thickness_mm', 1e3), ('groove_angle', 'groove_angle_deg', _TO_DEG),
                   ('root_gap', 'root_gap_mm', 1e3), ('root_face', 'root_face_mm', 1e3),
                   ('root_offset', 'root_offset_mm', 1e3))


def _measured(groove_msg) -> dict[str, MeasuredFeature]:
    out = {}
    for field_name, key, scale in _FEATURE_FIELDS:
        stat = getattr(groove_msg, field_name)
        if stat.samples > 0 and math.isfinite(stat.value):
            out[key] = MeasuredFeature(stat.value * scale, stat.spread * scale, stat.samples)
    return out


def _pose_or_none(msg) -> Pose | None:
    q = msg.orientation
    if q.x == 0.0 and q.y == 0.0 and q.z == 0.0 and q.w == 0.0:
        return None
    return msg_to_pose(msg)


def read_job_record(bag_path: Path | str) -> JobRecord:
    """Read a job's record from its bag.

    Args:
        bag_path: The job's bag folder.

    Raises:
        JobRecordError: The bag holds no job status.
        weld_bringup.bag.BagError: The bag cannot be read.
    """
    bag_path = Path(bag_path)
    types: dict[str, type] = {}
    statuses, results, states, profiles, schedules = [], [], [], [], []
    truths, schedule_stamps = [], []
    truth = None
    first_ns = last_ns = None
    for message in read_bag(bag_path, topics=FEATURE_TOPICS):
        cls = types.get(message.msgtype)
        if cls is None:
            cls = types[message.msgtype] = import_message_type(message.msgtype)
        msg = deserialize_message(bytes(message.data), cls)
        first_ns = message.stamp_ns if first_ns is None else min(first_ns, message.stamp_ns)
        last_ns = message.stamp_ns if last_ns is None else max(last_ns, message.stamp_ns)
        if message.topic == '/job/status':
            statuses.append(msg)
        elif message.topic == '/job/joint_results':
            results.append(msg)
        elif message.topic == '/rsi/state':
            states.append((message.stamp_ns, msg))
        elif message.topic == '/sim/ground_truth':
            truth = json.loads(msg.data)
            truths.append((message.stamp_ns, truth))
        elif message.topic == '/laser/profile_features':
            profiles.append(msg)
        elif message.topic == '/planner/schedule':
            schedules.append(msg)
            schedule_stamps.append(message.stamp_ns)
    if not statuses:
        raise JobRecordError(f'{bag_path}: no /job/status in the bag: not a job record')
    final = statuses[-1]
    clouds = _profile_clouds(bag_path, results, profiles)
    joints = []
    latest: dict[int, object] = {}
    for result in results:
        latest[result.joint_sequence] = result
    for sequence in sorted(latest):
        result = latest[sequence]
        features = result.groove
        joints.append(JointRecord(
            sequence=sequence, success=result.success, message=result.message,
            marker_pose=_pose_or_none(result.marker_pose),
            seam_frame=_pose_or_none(result.seam_frame),
            compensation_deg=(math.degrees(result.error_about_x),
                              math.degrees(result.error_about_y),
                              math.degrees(result.error_about_z)),
            measured=_measured(features), length_mm=features.length * 1e3,
            start_mm=msg_to_point(features.start_point), end_mm=msg_to_point(features.end_point),
            passes_planned=result.passes_planned, passes_completed=result.passes_completed,
            arc_time_s=result.arc_time,
            schedule_passes=tuple(len(s.passes) for s in schedules
                                  if s.joint_sequence == sequence),
            profile=clouds.get(sequence),
            layers=welded_layers(_plans(schedules, schedule_stamps, sequence),
                                 _fills(truths, sequence))))
    rsi = _rsi_record(states, first_ns)
    info = bag_info(bag_path)
    return JobRecord(bag_path=bag_path, final_state=final.state, final_message=final.message,
                     errors=tuple(final.errors),
                     sim_duration_s=((last_ns - first_ns) * 1e-9 if first_ns is not None else 0.0),
                     joints=tuple(joints), truth=truth, rsi=rsi,
                     message_count=info.message_count)


def _plans(schedules: list, stamps: list[int], sequence: int) -> list[PlanRecord]:
    """A joint's plans (WeldSchedule messages) as the layer heights need them."""
    plans = []
    for stamp_ns, schedule in zip(stamps, schedules):
        if schedule.joint_sequence != sequence:
            continue
        try:
            groove = groove_from_features(schedule.groove)
        except ConversionError:
            continue                  # a plan of no valid groove: no heights from it
        plans.append(PlanRecord(stamp_ns, groove, schedule.groove.root_offset.value * 1e3,
                                tuple((int(p.layer), p.bead_area * 1e6)
                                      for p in schedule.passes)))
    return plans


def _fills(truths: list[tuple[int, dict]], sequence: int) -> list[FillRecord]:
    """A joint's true fill after each bead (from /sim/ground_truth), mm."""
    fills = []
    for stamp_ns, truth in truths:
        for fill in truth.get('fill', []):
            if fill.get('sequence') == sequence:
                fills.append(FillRecord(stamp_ns, float(fill['deposited_area_mm2_mean']),
                                        float(fill.get('fill_height_mm_centre_mean') or 0.0)))
    return fills


def _rsi_record(states: list, first_ns: int | None) -> RsiRecord | None:
    if not states:
        return None
    origin = states[0][0] if first_ns is None else first_ns
    t = np.array([(stamp - origin) * 1e-9 for stamp, _ in states])
    delay = np.array([s.robot_delay for _, s in states], dtype=float)
    late = np.array([s.late_replies for _, s in states], dtype=float)
    connected = np.array([s.connected for _, s in states])
    # The controller stops RSI (KSS29002) when its late-packet counter reaches Timeout;
    # a gap in the robot's packets past the bridge's watchdog is counted apart.
    stopped = delay >= RSI_TIMEOUT_PACKETS
    rsi_stops = int(np.count_nonzero(~stopped[:-1] & stopped[1:])) + int(stopped[0])
    gaps = int(np.count_nonzero(connected[:-1] & ~connected[1:])) if connected.size > 1 else 0
    return RsiRecord(time_s=t, robot_delay=delay, late_replies=late,
                     max_robot_delay=int(delay.max()), rsi_stops=rsi_stops, link_gaps=gaps,
                     malformed_packets=int(states[-1][1].malformed_packets))


def _profile_clouds(bag_path: Path, results: list, profiles: list,
                    candidates: int = 50) -> dict[int, ProfileSample]:
    """Pick, per joint, a valid profile near the middle of its measuring scan, with its cloud.

    The nearest profile whose cloud the bag holds wins (a recorder on a loaded
    machine may have lost the cloud of the very nearest one).
    """
    wanted: dict[int, list[tuple[float, int, object]]] = {}
    for result in results:
        if not result.groove.confidence and not result.groove.thickness.samples:
            continue
        start = msg_to_point(result.groove.start_point)
        end = msg_to_point(result.groove.end_point)
        middle = 0.5 * (start + end)
        near = []
        for profile in profiles:
            if not profile.valid:
                continue
            distance = float(np.linalg.norm(msg_to_point(profile.seam_point) - middle))
            if distance < 20.0:
                stamp = profile.header.stamp
                near.append((distance, stamp.sec * 1_000_000_000 + stamp.nanosec, profile))
        if near:
            wanted[result.joint_sequence] = sorted(near, key=lambda item: item[0])[:candidates]
    if not wanted:
        return {}
    stamps = {stamp for near in wanted.values() for _, stamp, _ in near}
    cloud_type = import_message_type('sensor_msgs/msg/PointCloud2')
    clouds = {}
    for message in read_bag(bag_path, topics=[PROFILE_TOPIC]):
        cloud = deserialize_message(bytes(message.data), cloud_type)
        stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
        if stamp in stamps:
            clouds[stamp] = cloud
    out = {}
    for sequence, near in wanted.items():
        found = next(((stamp, profile) for _, stamp, profile in near if stamp in clouds), None)
        if found is None:
            continue
        stamp, profile = found
        x_mm, z_mm = pointcloud2_to_profile(clouds[stamp])
        out[sequence] = ProfileSample(
            x_mm=x_mm, z_mm=z_mm, seam_x_mm=profile.seam_x * 1e3, seam_z_mm=profile.seam_z * 1e3,
            features={'thickness_mm': profile.thickness * 1e3,
                      'groove_angle_deg': math.degrees(profile.groove_angle),
                      'root_gap_mm': profile.root_gap * 1e3,
                      'root_face_mm': profile.root_face * 1e3,
                      'confidence': profile.confidence})
    return out
