"""Message conversions of weld_localization: JointEstimate <-> JointLocation."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from weld_interfaces.msg import JointLocation, JointLocationArray

from weld_core.conversions import pose_to_msg
from weld_core.units import MM_PER_M
from weld_localization.localization import JointEstimate


def joint_to_msg(joint: JointEstimate, stamp: Time, frame_id: str = 'base') -> JointLocation:
    """A located joint (mm) to weld_interfaces/JointLocation (m)."""
    msg = JointLocation(sequence_number=int(joint.sequence_number), name=joint.name,
                        marker_type=joint.marker_type,
                        marker_size=joint.marker_size_mm / MM_PER_M,
                        pose=pose_to_msg(joint.joint_in_base),
                        reprojection_error_px=float(joint.reprojection_error_px))
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.corners_px = [float(v) for v in joint.corners_px.reshape(-1)[:8]]
    return msg


def joints_to_array(joints: list[JointEstimate], stamp: Time,
                    frame_id: str = 'base') -> JointLocationArray:
    """Located joints to weld_interfaces/JointLocationArray, in the given (sequence) order."""
    msg = JointLocationArray(joints=[joint_to_msg(j, stamp, frame_id) for j in joints])
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg
