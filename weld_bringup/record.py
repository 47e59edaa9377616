"""The job record as plain data: what the report and the summary show (pure module).

:mod:`weld_bringup.job_record` fills these from a job's bag; the report
(:mod:`weld_bringup.report`) draws them. Welding units: mm, deg, s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from weld_core.errors import WeldError
from weld_core.frames import Pose
from weld_core.groove import VGroove


class JobRecordError(WeldError):
    """A bag does not hold a job's record (no job status, no joint results)."""


@dataclass(frozen=True)
class MeasuredFeature:
    """One aggregated groove feature: robust mean, spread and sample count (mm or deg)."""

    value: float
    spread: float
    samples: int


@dataclass(frozen=True)
class ProfileSample:
    """One laser profile with its extracted key points, for the report's profile plot.

    Attributes:
        x_mm: Profile x across the laser line, profiler frame, mm.
        z_mm: Distance from the sensor, mm (NaN invalid).
        seam_x_mm: Extracted root middle x, mm.
        seam_z_mm: Extracted root middle z, mm.
        features: Extracted features of this profile (mm, deg).
    """

    x_mm: np.ndarray
    z_mm: np.ndarray
    seam_x_mm: float
    seam_z_mm: float
    features: dict[str, float]


@dataclass(frozen=True)
class JointRecord:
    """What the job found and did for one joint.

    Attributes:
        sequence: The joint's sequence number.
        success: Whether the joint was welded.
        message: The sequencer's word on it.
        marker_pose: {W} from vision, base, mm.
        seam_frame: {S} after compensation, base, mm (None if not reached).
        compensation_deg: Corrections about X, Y, Z of the joint frame, deg.
        measured: Groove features from the measuring scan, mm / deg.
        length_mm: Measured joint length, mm.
        start_mm: Measured seam start, base, mm.
        end_mm: Measured seam end, base, mm.
        passes_planned: Passes in the (last) schedule.
        passes_completed: Passes welded.
        arc_time_s: Arc-on time, s (sim time).
        schedule_passes: Pass count of every schedule published for the joint.
        profile: A profile from the middle of the measuring scan, if recorded.
    """

    sequence: int
    success: bool
    message: str
    marker_pose: Pose | None
    seam_frame: Pose | None
    compensation_deg: tuple[float, float, float]
    measured: dict[str, MeasuredFeature]
    length_mm: float
    start_mm: np.ndarray
    end_mm: np.ndarray
    passes_planned: int
    passes_completed: int
    arc_time_s: float
    schedule_passes: tuple[int, ...] = ()
    profile: ProfileSample | None = None

    def measured_groove(self) -> VGroove | None:
        """The measured groove as the groove model, or None when not measured."""
        try:
            return VGroove(self.measured['thickness_mm'].value,
                           self.measured['groove_angle_deg'].value,
                           max(self.measured['root_gap_mm'].value, 0.0),
                           max(self.measured['root_face_mm'].value, 0.0),
                           length_mm=self.length_mm if self.length_mm > 0 else 300.0)
        except (KeyError, WeldError, ValueError):
            return None


@dataclass(frozen=True)
class RsiRecord:
    """RSI link health over the job.

    Attributes:
        time_s: Sample times, s from the job start (sim time).
        robot_delay: The controller's late-packet counter at each sample.
        late_replies: The bridge's count of late or missed replies.
        max_robot_delay: Largest late-packet counter seen.
        rsi_stops: Times RSI stopped (KSS29002 after Timeout late packets, or a limit).
        link_gaps: Times the robot's packets paused past the bridge's watchdog.
        malformed_packets: Malformed datagrams counted by the bridge.
    """

    time_s: np.ndarray
    robot_delay: np.ndarray
    late_replies: np.ndarray
    max_robot_delay: int
    rsi_stops: int
    link_gaps: int
    malformed_packets: int


@dataclass(frozen=True)
class JobRecord:
    """Everything the report shows, read from a job's bag.

    Attributes:
        bag_path: The bag folder.
        final_state: The last JobStatus state.
        final_message: Its message.
        errors: Errors the sequencer reported.
        sim_duration_s: Sim time from the first to the last message, s.
        joints: One record per joint the job reached, in sequence order.
        truth: The simulation's ground truth (scene and fill), or None on a real cell.
        rsi: RSI link health, or None when /rsi/state was not recorded.
        message_count: Messages in the bag.
    """

    bag_path: Path
    final_state: str
    final_message: str
    errors: tuple[str, ...]
    sim_duration_s: float
    joints: tuple[JointRecord, ...]
    truth: dict | None
    rsi: RsiRecord | None
    message_count: int = 0
    extra: dict = field(default_factory=dict)

    def truth_for(self, sequence: int) -> dict | None:
        """The ground-truth entry of one joint (scene joint dict), or None."""
        if not self.truth:
            return None
        for joint in self.truth.get('joints', []):
            if joint.get('sequence') == sequence:
                return joint
        return None

    def fill_for(self, sequence: int) -> dict | None:
        """The simulated fill summary of one joint, or None."""
        if not self.truth:
            return None
        for fill in self.truth.get('fill', []):
            if fill.get('sequence') == sequence:
                return fill
        return None
