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
class PlanRecord:
    """One plan the job made for a joint, as far as the layer heights need it.

    Attributes:
        stamp_ns: When it was published (the recorder's clock), ns.
        groove: The measured groove it was planned for, mm / deg.
        start_fill_mm: The fill level it starts from (0 before welding), mm above
            the back surface.
        passes: (layer, bead area mm^2) of each of its passes, in order.
    """

    stamp_ns: int
    groove: VGroove
    start_fill_mm: float
    passes: tuple[tuple[int, float], ...]


@dataclass(frozen=True)
class FillRecord:
    """The simulation's true fill of a joint after a bead ended (an arc off).

    Attributes:
        stamp_ns: When it was published (the recorder's clock), ns.
        area_mm2: Deposited cross-section, mean along the seam, mm^2.
        level_mm: Fill level at the seam centre, mean where welded, mm above the
            back surface (0 before any bead).
    """

    stamp_ns: int
    area_mm2: float
    level_mm: float


@dataclass(frozen=True)
class LayerRecord:
    """One welded layer: the rise of the fill the plans expected, and the true one.

    Attributes:
        layer: Layer number.
        passes: Passes welded in it.
        planned_height_mm: The rise of the fill level over the layer by the plans
            (their bead areas stacked in their measured groove; above the top,
            as a slab of the top width), mm.
        deposited_height_mm: The rise of the true fill level at the seam centre, mm.
    """

    layer: int
    passes: int
    planned_height_mm: float
    deposited_height_mm: float


def planned_level_mm(groove: VGroove, area_mm2: float) -> float:
    """The fill level a deposited area reaches in a groove (above the top: a slab of its width), mm."""
    total = groove.area_mm2()
    if area_mm2 <= total:
        return groove.fill_height_for_area_mm(max(area_mm2, 0.0))
    return groove.lower_top_mm() + (area_mm2 - total) / groove.top_width_mm()


def welded_layers(plans: list[PlanRecord], fills: list[FillRecord]) -> tuple[LayerRecord, ...]:
    """The layers one joint was welded in, planned against deposited height.

    Each bead that ended (a fill whose area grew) is the next pass of the plan
    in force then (the latest published before it).

    Args:
        plans: The joint's plans, any order.
        fills: The joint's true fill after each arc off, any order.
    """
    events = sorted([(p.stamp_ns, 0, p) for p in plans] + [(f.stamp_ns, 1, f) for f in fills],
                    key=lambda e: (e[0], e[1]))
    plan, index, area, last_area = None, 0, 0.0, 0.0
    welded: list[tuple[int, float, float, float]] = []   # layer, planned before/after, true after
    for _, _, event in events:
        if isinstance(event, PlanRecord):
            plan, index = event, 0
            start = min(max(event.start_fill_mm, 0.0), event.groove.lower_top_mm())
            area = event.groove.area_mm2(start)
            continue
        if plan is None or index >= len(plan.passes) or event.area_mm2 <= last_area + 1e-9:
            continue
        last_area = event.area_mm2
        layer, bead_area = plan.passes[index]
        index += 1
        planned_before = planned_level_mm(plan.groove, area)
        area += bead_area
        welded.append((layer, planned_before, planned_level_mm(plan.groove, area),
                       event.level_mm))
    layers: list[LayerRecord] = []
    true_before = 0.0
    k = 0
    while k < len(welded):
        layer = welded[k][0]
        end = k
        while end + 1 < len(welded) and welded[end + 1][0] == layer:
            end += 1
        layers.append(LayerRecord(layer, end - k + 1, welded[end][2] - welded[k][1],
                                  welded[end][3] - true_before))
        true_before = welded[end][3]
        k = end + 1
    return tuple(layers)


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
        layers: The layers welded, planned against deposited height (simulated cell).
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
    layers: tuple[LayerRecord, ...] = ()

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
