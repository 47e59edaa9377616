"""Message <-> dataclass conversion of the laser package (mm/deg <-> m/rad).

Built on :mod:`weld_core.conversions`; the only place where weld_laser's
dataclasses meet weld_interfaces messages.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path

from weld_core.conversions import point_to_msg, pose_to_msg
from weld_core.frames import Pose
from weld_core.units import MM_PER_M
from weld_interfaces.msg import FeatureStatistic, GrooveFeatures, GrooveProfile
from weld_laser.profile_features import ProfileFeatures
from weld_laser.seam_scan import FeatureStat, SeamScanResult, TaggedProfile

_MM2_PER_M2 = MM_PER_M * MM_PER_M


def _finite(value: float, scale: float = 1.0) -> float:
    """NaN stays NaN (unknown), finite values are scaled."""
    return float(value) * scale if math.isfinite(value) else math.nan


def profile_to_msg(tagged: TaggedProfile | None, features: ProfileFeatures, stamp: Time,
                   frame_id: str = 'scancontrol') -> GrooveProfile:
    """One profile's features (mm, deg) to weld_interfaces/GrooveProfile (m, rad).

    Args:
        tagged: The profile tagged with its TCP pose (None: pose fields left zero).
        features: The profile's features.
        stamp: The profile's stamp.
        frame_id: Profiler frame.
    """
    f = features
    msg = GrooveProfile(valid=bool(f.valid), failure_reason=f.reason)
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    mm = 1.0 / MM_PER_M
    msg.thickness = _finite(f.thickness_mm, mm)
    msg.groove_angle = _finite(math.radians(f.groove_angle_deg) if math.isfinite(
        f.groove_angle_deg) else math.nan)
    msg.root_gap = _finite(f.root_gap_mm, mm)
    msg.root_face = _finite(f.root_face_mm, mm)
    msg.root_offset = _finite(f.root_offset_mm, mm)
    msg.remaining_area = _finite(f.remaining_area_mm2, 1.0 / _MM2_PER_M2)
    msg.seam_x = _finite(f.seam_x_mm, mm)
    msg.seam_z = _finite(f.seam_z_mm, mm)
    msg.top_tilt = math.radians(f.top_tilt_deg) if math.isfinite(f.top_tilt_deg) else math.nan
    msg.confidence = float(f.confidence)
    if tagged is not None:
        msg.tcp_pose = pose_to_msg(tagged.tcp_pose)
        if np.all(np.isfinite(tagged.seam_point_mm)):
            msg.seam_point = point_to_msg(tagged.seam_point_mm)
        else:
            msg.seam_point = point_to_msg(np.full(3, math.nan))
    return msg


def stat_to_msg(stat: FeatureStat, scale: float) -> FeatureStatistic:
    """A feature statistic to FeatureStatistic, value and spread multiplied by ``scale``."""
    return FeatureStatistic(value=_finite(stat.value, scale), spread=_finite(stat.spread, scale),
                            samples=int(stat.samples), rejected=int(stat.rejected))


def scan_to_features_msg(result: SeamScanResult, joint_sequence: int,
                         stamp: Time) -> GrooveFeatures:
    """A seam scan result (mm, deg) to weld_interfaces/GrooveFeatures (m, rad), frame base."""
    msg = GrooveFeatures(joint_sequence=int(joint_sequence))
    msg.header.stamp = stamp
    msg.header.frame_id = 'base'
    mm = 1.0 / MM_PER_M
    deg = math.pi / 180.0
    s = result.features
    msg.thickness = stat_to_msg(s['thickness'], mm)
    msg.groove_angle = stat_to_msg(s['groove_angle'], deg)
    msg.root_gap = stat_to_msg(s['root_gap'], mm)
    msg.root_face = stat_to_msg(s['root_face'], mm)
    msg.root_offset = stat_to_msg(s['root_offset'], mm)
    msg.remaining_area = _finite(s['remaining_area'].value, 1.0 / _MM2_PER_M2)
    msg.length = result.length_mm * mm
    msg.start_point = point_to_msg(result.start_point_mm)
    msg.end_point = point_to_msg(result.end_point_mm)
    msg.top_tilt = _finite(result.top_tilt_about_y_deg, deg)
    msg.confidence = float(result.confidence)
    return msg


def seam_path_to_msg(points_mm: np.ndarray, orientation_pose: Pose, stamp: Time) -> Path:
    """Root middles along the seam (base, mm) to nav_msgs/Path (m) in base.

    Args:
        points_mm: (N, 3) points in base, mm.
        orientation_pose: Pose whose orientation every path pose takes (the seam frame).
        stamp: Header stamp.
    """
    path = Path()
    path.header.stamp = stamp
    path.header.frame_id = 'base'
    for p in np.asarray(points_mm, dtype=float).reshape(-1, 3):
        ps = PoseStamped()
        ps.header = path.header
        ps.pose = pose_to_msg(Pose(p, orientation_pose.quaternion_xyzw))
        path.poses.append(ps)
    return path
