"""The welding job as pure data and geometry: states, settings, and the poses of each step.

The sequencer node (``sequencer_node.py``) does the talking; this module says
where the torch goes. Poses are :class:`weld_core.frames.Pose` in the base
frame, mm. The seam frame {S} is the one of docs/ARCHITECTURE.md: origin at the
root middle at the seam start, Y along the seam, Z up out of the plates.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import Pose


class JobState(str, enum.Enum):
    """States of the job, as published in JobStatus.state."""

    IDLE = 'IDLE'
    LOCALIZING = 'LOCALIZING'
    TOUCH_SENSING = 'TOUCH_SENSING'
    COMPENSATING = 'COMPENSATING'
    SCANNING = 'SCANNING'
    PLANNING = 'PLANNING'
    WELDING = 'WELDING'
    RETRACTING = 'RETRACTING'
    DONE = 'DONE'
    FAULT = 'FAULT'
    ABORTED = 'ABORTED'


class JobError(WeldError):
    """A step of the job failed; the message says which and why.

    Attributes:
        step: The state the job was in.
        joint_fatal: True when the job cannot go on with the next joint
            (a lost RSI link, a node that stopped answering): the cell is
            made safe and the job ends.
    """

    def __init__(self, step: JobState, message: str, joint_fatal: bool = False) -> None:
        super().__init__(f'{step.value}: {message}')
        self.step = step
        self.joint_fatal = joint_fatal


@dataclass(frozen=True)
class JobSettings:
    """Motion and inspection settings of the job (welding units).

    Attributes:
        move_speed_mm_s: Speed of free moves (approach, retract), mm/s.
        move_acceleration_mm_s2: Acceleration of every move, mm/s^2.
        clearance_mm: Height above the joint's top surface for free moves, mm.
        retract_mm: Retract distance along the wire axis after a pass, mm.
        inspection_speed_mm_s: Speed of the inspection scan along the marker axis, mm/s.
        scan_speed_mm_s: Speed of the measuring scan along the corrected seam, mm/s.
        profile_spacing_mm: Distance between the profiles used, mm.
        overscan_mm: Scan beyond each end of the joint, mm.
        rescan_inset_mm: A re-scan of the fill stays this far inside each end of
            the joint, mm (off the specimen a flat plate reads as a full groove).
        max_joint_length_mm: Length searched for the joint's end in the inspection, mm.
        weave_frequency_hz: Weave frequency when the pass weaves, Hz.
    """

    move_speed_mm_s: float = 50.0
    move_acceleration_mm_s2: float = 200.0
    clearance_mm: float = 40.0
    retract_mm: float = 30.0
    inspection_speed_mm_s: float = 10.0
    scan_speed_mm_s: float = 5.0
    profile_spacing_mm: float = 1.0
    overscan_mm: float = 15.0
    rescan_inset_mm: float = 10.0
    max_joint_length_mm: float = 520.0
    weave_frequency_hz: float = 1.0


def translate_in_frame(pose: Pose, frame: Pose, offset_mm: np.ndarray) -> Pose:
    """Translate a pose by an offset given in another frame's axes.

    Args:
        pose: Pose in base, mm.
        frame: The frame whose axes the offset is expressed in (base, mm).
        offset_mm: Offset (3,), mm, in ``frame`` axes.

    Returns:
        The translated pose (orientation unchanged).
    """
    return Pose(pose.position_mm + frame.rotation @ np.asarray(offset_mm, dtype=float),
                pose.quaternion_xyzw)


def along_wire(pose: Pose, distance_mm: float) -> Pose:
    """Move a TCP pose along its own X axis (the wire): negative retracts the torch.

    Args:
        pose: TCP pose in base, mm.
        distance_mm: Distance along the wire, mm.
    """
    return Pose(pose.position_mm + pose.rotation[:, 0] * distance_mm, pose.quaternion_xyzw)


def above(pose: Pose, frame: Pose, height_mm: float) -> Pose:
    """The same pose raised along a frame's Z axis (the joint's surface normal)."""
    return translate_in_frame(pose, frame, np.array([0.0, 0.0, height_mm]))


def pass_poses_in_base(seam_frame: Pose, start_in_seam: Pose, end_in_seam: Pose) -> tuple[Pose, Pose]:
    """Torch poses of a pass in base from the planner's poses in the seam frame.

    Args:
        seam_frame: {S} in base, mm.
        start_in_seam: Torch pose at the pass start in {S}.
        end_in_seam: Torch pose at the pass end in {S}.
    """
    return seam_frame @ start_in_seam, seam_frame @ end_in_seam


def seam_frame_from_line(start_mm: np.ndarray, end_mm: np.ndarray, normal_hint: np.ndarray) -> Pose:
    """A seam frame with Y along a measured seam line and Z as close as possible to a normal.

    Args:
        start_mm: Seam start point in base, mm (becomes the origin).
        end_mm: Seam end point in base, mm.
        normal_hint: Approximate plate normal in base (e.g. {W}'s Z).

    Raises:
        JobError: The start and end points coincide.
    """
    start = np.asarray(start_mm, dtype=float)
    y_axis = np.asarray(end_mm, dtype=float) - start
    length = np.linalg.norm(y_axis)
    if length < 1e-6:
        raise JobError(JobState.COMPENSATING, 'seam start and end coincide')
    y_axis /= length
    z_axis = np.asarray(normal_hint, dtype=float)
    z_axis = z_axis - y_axis * (z_axis @ y_axis)
    z_axis /= np.linalg.norm(z_axis)
    x_axis = np.cross(y_axis, z_axis)
    rotation = np.column_stack([x_axis, y_axis, z_axis])
    return Pose.from_matrix(np.block([[rotation, start[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))


def job_progress(joint_index: int, joint_count: int, pass_index: int, pass_count: int) -> float:
    """Fraction of the job done, 0..1, counting each joint equally.

    Args:
        joint_index: 0-based index of the current joint.
        joint_count: Joints in the job.
        pass_index: Passes of the current joint completed.
        pass_count: Passes planned for the current joint (0 before planning).
    """
    if joint_count <= 0:
        return 0.0
    within = pass_index / pass_count if pass_count > 0 else 0.0
    return min(1.0, (joint_index + within) / joint_count)
