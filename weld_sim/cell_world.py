"""The simulated cell's one world: scene, deposits, true TCP, one clock (pure).

The controller's RSI thread calls :meth:`CellWorld.cycle` once per RSI cycle
with the true TCP its datagram reports; at that instant of sim time the world
steps the welder (deposit, arc break, touch input) and takes the profiler's
and the camera's samples that fall due. Requests from the graph (profile
transfer, a camera trigger, an injected arc drop) take the world's lock and act
at the TCP of the latest cycle, so nothing can move between a check and its
effect. The welder is reached only through its I/O channels
(:mod:`weld_rsi_bridge.welder_channels`), as on a real cell, and they come with
the cycle itself (:class:`WiredCell`): the outputs of the reply the controller
applied last strike or stop the arc and switch touch sensing at the instant of
the datagram about to go out, and :attr:`CellWorld.inputs` (arc established,
wire touch) is what that datagram reports.

What the world does must not depend on how long the graph took between two
motions (in fast mode the rests last what the graph's latencies last). So the
samples are in step with the motion: each motion start (the first moving
cycle after a rest) re-phases the profiler's trigger, as a controller's
motion-synchronous trigger output does, and the deposit steps; and every random
draw comes from a generator keyed by the scene seed, the device and the
sample's place in that sequence (the motion's number and the profile's in it,
the camera's exposure count), never by sim time or arrival order.

Units: mm, deg, s; poses in the base frame.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from weld_core.frames import Pose, homogeneous
from weld_rsi_bridge.welder_channels import NO_OUTPUTS, WelderChannels, WelderInputs, WelderOutputs
from weld_sim.calibration import CellCalibration
from weld_sim.camera_model import CameraRenderer, CameraSpec
from weld_sim.errors import ArcRefusedError
from weld_sim.profiler_model import Profile, ProfilerModel, ProfilerSpec
from weld_sim.scene import Scene
from weld_sim.welder_model import WelderModel, WelderSpec

# salts of the per-sample generators: one stream per device
_PROFILER_SALT = 2910
_CAMERA_SALT = 5000


@dataclass(frozen=True)
class CellSettings:
    """How the devices sample the world.

    Attributes:
        cycle_s: RSI cycle, s (the world's time step).
        profile_rate_hz: Profiler rate in sim time, Hz.
        camera_rate_hz: Free-running camera rate in sim time, Hz (0: triggered only).
        deposit_every_n_cycles: A deposit step every N cycles while the arc burns.
        arc_break_distance_mm: The arc breaks when the wire tip is farther than
            this from the work, mm.
    """

    cycle_s: float = 0.004
    profile_rate_hz: float = 25.0
    camera_rate_hz: float = 0.0
    deposit_every_n_cycles: int = 10
    arc_break_distance_mm: float = 15.0

    def __post_init__(self) -> None:
        for name in ('cycle_s', 'profile_rate_hz', 'arc_break_distance_mm'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name}={getattr(self, name)!r} must be > 0')
        if not self.camera_rate_hz >= 0:
            raise ValueError(f'camera_rate_hz={self.camera_rate_hz!r} must be >= 0')
        if self.deposit_every_n_cycles < 1:
            raise ValueError(f'deposit_every_n_cycles={self.deposit_every_n_cycles!r} must be >= 1')


@dataclass(frozen=True)
class ArcSettings:
    """What the power source welds with while the arc burns.

    Attributes:
        wire_feed_mm_s: Wire feed speed, mm/s.
        current_a: Current, A.
        voltage_v: Voltage, V.
    """

    wire_feed_mm_s: float
    current_a: float
    voltage_v: float


@dataclass(frozen=True)
class WelderStatus:
    """The welder's state at one instant of sim time.

    Attributes:
        sim_time_s: When, s.
        touching: The wire-touch input (live only with touch sensing on and no arc).
        arc: The arc's settings while it burns, else None.
        touch_sensing: The touch-sensing input is switched on.
    """

    sim_time_s: float
    touching: bool
    arc: ArcSettings | None
    touch_sensing: bool


@dataclass(frozen=True)
class ProfileSample:
    """One laser profile, at the instant it was taken.

    Attributes:
        sim_time_s: Its instant, s.
        profile: The profile (scancontrol frame, mm, NaN invalid).
    """

    sim_time_s: float
    profile: Profile


@dataclass(frozen=True)
class FrameCapture:
    """One camera exposure: what the renderer needs, taken at its instant.

    Attributes:
        sim_time_s: The exposure's instant, s.
        camera_pose: True optical frame in base, mm.
        index: The exposure's number since the start (keys its noise).
    """

    sim_time_s: float
    camera_pose: Pose
    index: int


class FrameRequest:
    """A software trigger waiting for its exposure (filled by the next cycle)."""

    def __init__(self) -> None:
        self.done = threading.Event()          # set once the frame is published


@dataclass
class CycleEvents:
    """What one cycle produced for the node to publish.

    Attributes:
        profile: A profile taken in this cycle.
        frame: A camera exposure taken in this cycle, with the triggers it answers.
        deposits_changed: A bead ended (arc off, or the arc broke): publish the deposits.
        messages: Things to log (a refused strike, an arc that broke or was dropped).
    """

    profile: ProfileSample | None = None
    frame: tuple[FrameCapture, tuple[FrameRequest, ...]] | None = None
    deposits_changed: bool = False
    messages: tuple[str, ...] = ()


def sample_rng(seed: int, salt: int, *index: int) -> np.random.Generator:
    """The generator of one sample of one device: the same draws for the same sample, always."""
    return np.random.default_rng([int(seed), int(salt), *(int(i) for i in index)])


class CellWorld:
    """The one world every simulated device reads (see the module docstring).

    Args:
        scene: The scene (true joints, grooves, QR codes).
        truth: The TRUE cell calibration (camera, hand-eye, hand-laser, wire tip).
        seed: Seed of every random draw.
        settings: Sampling of the devices.
        welder_spec: The welder and wire.
        profiler_spec: The laser profiler.
        camera_spec: The camera's rendering.
    """

    def __init__(self, scene: Scene, truth: CellCalibration, seed: int,
                 settings: CellSettings | None = None, welder_spec: WelderSpec | None = None,
                 profiler_spec: ProfilerSpec | None = None,
                 camera_spec: CameraSpec | None = None) -> None:
        self.scene = scene
        self.truth = truth
        self.seed = int(seed)
        self.settings = settings or CellSettings()
        self.welder = WelderModel(scene, welder_spec or WelderSpec(
            wire_diameter_mm=truth.wire_diameter_mm, stickout_mm=truth.stickout_mm),
            truth.wire_tip_offset_mm)
        self.profiler = ProfilerModel(scene, profiler_spec)
        self.camera = CameraRenderer(scene, truth.camera, camera_spec or CameraSpec(), seed)
        self.lock = threading.Lock()
        self.sim_time_s: float | None = None       # of the latest cycle
        self._rotation: np.ndarray | None = None
        self._position_mm: np.ndarray | None = None
        self._pose: Pose | None = None             # built from the latest cycle when asked
        self._arc: ArcSettings | None = None
        self._cycles_since_deposit = 0
        self._touch_sensing = False
        self._touching = False
        self._transfer = False
        self._profile_period_s = 1.0 / self.settings.profile_rate_hz
        # the profiler's trigger: profile k of motion m at phase_s + k * period
        self._was_moving = False
        self._motion = 0
        self._phase_s = 0.0
        self._next_profile = 0
        self._next_frame = 0
        self._exposures = 0
        self._frame_requests: list[FrameRequest] = []
        self._pending_messages: list[str] = []
        self._deposits_changed = False
        self._outputs = NO_OUTPUTS
        self.inputs = WelderInputs(process_ready=True)

    # --- the clock: one call per RSI cycle ----------------------------------------

    def cycle(self, sim_time_s: float, rotation: np.ndarray, position_mm: np.ndarray,
              moving: bool = True, outputs: WelderOutputs | None = None) -> CycleEvents | None:
        """Step the world to one RSI cycle's instant, at the true TCP of that cycle.

        Args:
            sim_time_s: The cycle's sim time, s.
            rotation: True TCP rotation in base (3x3).
            position_mm: True TCP position in base, mm.
            moving: Whether the TCP moved since the previous cycle (a resting torch's
                touch input cannot change).
            outputs: The welder's outputs of the reply the controller applied
                last, None when they did not change.

        Returns:
            What to publish, or None when nothing happened.
        """
        s = self.settings
        with self.lock:
            self.sim_time_s = sim_time_s
            if moving and not self._was_moving:
                self._start_motion(sim_time_s)      # at the rest's pose, before the move
            self._was_moving = moving
            if moving or self._pose is None:
                self._rotation, self._position_mm = rotation, position_mm
                self._pose = None
            if outputs is not None and outputs != self._outputs:
                self._apply_outputs(outputs)
            events = None
            if self._arc is not None:
                self._cycles_since_deposit += 1
                if self._cycles_since_deposit >= s.deposit_every_n_cycles:
                    self._deposit(self._cycles_since_deposit)
            elif self._touch_sensing and moving:
                self._touching = self.welder.touching(self.tcp_pose())
            if self._transfer and sim_time_s >= self._profile_due_s() - 1e-9:
                events = events or CycleEvents()
                events.profile = self._take_profile(sim_time_s)
            frame = self._take_frame(sim_time_s)
            if frame is not None:
                events = events or CycleEvents()
                events.frame = frame
            burning = self._arc is not None
            if burning != self.inputs.arc_established or self._touching != self.inputs.wire_touch:
                self.inputs = WelderInputs(burning, True, self._touching)
            if self._deposits_changed or self._pending_messages:
                events = events or CycleEvents()
                events.deposits_changed = self._deposits_changed
                events.messages = tuple(self._pending_messages)
                self._deposits_changed = False
                self._pending_messages.clear()
            return events

    def _start_motion(self, sim_time_s: float) -> None:
        """A motion starts: the rest's metal goes in where it rested, the triggers take its phase."""
        if self._arc is not None and self._cycles_since_deposit > 0 and self._rotation is not None:
            self._deposit(self._cycles_since_deposit)
        self._motion += 1
        self._phase_s = sim_time_s
        self._next_profile = 0

    def tcp_pose(self) -> Pose:
        """The true TCP of the latest cycle (base, mm); call with the lock held.

        Raises:
            ArcRefusedError: No cycle ran yet (the controller is not cycling).
        """
        if self._pose is None:
            if self._rotation is None:
                raise ArcRefusedError('no RSI cycle yet: the controller is not cycling')
            self._pose = Pose.from_matrix(homogeneous(self._rotation, self._position_mm))
        return self._pose

    # --- welder ---------------------------------------------------------------------

    def _strike(self, arc: ArcSettings) -> int:
        sequence = self.welder.check_arc_on(self.tcp_pose(), arc.wire_feed_mm_s,
                                            arc.current_a, arc.voltage_v)
        if self._arc is None:
            self.welder.reset_path()
            self._cycles_since_deposit = 0
        self._arc = arc
        self._touching = False          # the touch input is dead under the arc
        return sequence

    def _apply_outputs(self, outputs: WelderOutputs) -> None:
        """The power source follows the controller's outputs (edges act, levels hold)."""
        previous, self._outputs = self._outputs, outputs
        arc = ArcSettings(outputs.wire_feed_m_min * 1000.0 / 60.0, outputs.current_a,
                          outputs.voltage_v)
        if outputs.arc_on and not previous.arc_on:
            try:
                self._strike(arc)
            except ArcRefusedError as exc:
                self._pending_messages.append(f'arc on output: {exc}')
        elif outputs.arc_on and self._arc is not None and arc != self._arc:
            self._arc = arc                 # the set-points followed while it burns
        elif not outputs.arc_on and previous.arc_on:
            self._stop_arc(None)
        if outputs.touch_sense != previous.touch_sense:
            self._touch_sensing = outputs.touch_sense
            self._touching = outputs.touch_sense and self._arc is None and \
                self.welder.touching(self.tcp_pose())

    def drop_arc(self, reason: str) -> bool:
        """The arc goes out now whatever the outputs say (an injected fault); True if it burned.

        The arc-on output stays as it is: the power source strikes again only on
        its next rising edge.
        """
        with self.lock:
            return self._stop_arc(reason)

    def status(self) -> WelderStatus:
        """The welder's state now."""
        with self.lock:
            return self._status()

    def _status(self) -> WelderStatus:
        return WelderStatus(self.sim_time_s if self.sim_time_s is not None else 0.0,
                            self._touching, self._arc, self._touch_sensing)

    def _deposit(self, cycles: int) -> None:
        """One deposit step over ``cycles`` RSI cycles at the TCP now; the arc may break."""
        self._cycles_since_deposit = 0
        pose = self.tcp_pose()
        distance, _ = self.welder.tip_distance_to_work_mm(pose)
        if distance > self.settings.arc_break_distance_mm:
            self._stop_arc(f'arc broke: wire tip {distance:.1f} mm from the work', deposit=False)
            return
        self.welder.deposit_step(pose, self._arc.wire_feed_mm_s, cycles * self.settings.cycle_s)

    def _stop_arc(self, reason: str | None, deposit: bool = True) -> bool:
        if self._arc is None:
            return False
        if deposit and self._cycles_since_deposit > 0 and self._rotation is not None:
            self._deposit(self._cycles_since_deposit)
        if self._arc is None:             # it broke in that last step
            return True
        self._arc = None
        if self._touch_sensing:           # the touch input lives again without the arc
            self._touching = self.welder.touching(self.tcp_pose())
        self._deposits_changed = True     # the node publishes the bead from the cycle
        if reason:
            self._pending_messages.append(reason)
        return True

    # --- profiler -------------------------------------------------------------------

    def set_transfer(self, on: bool) -> None:
        """Start or stop the profile transfer (profiles on the trigger's phase)."""
        with self.lock:
            self._transfer = bool(on)
            if self._transfer and self.sim_time_s is not None:
                self._skip_past(self.sim_time_s)

    @property
    def transfer(self) -> bool:
        """Whether the profile transfer is on."""
        return self._transfer

    def set_profile_rate(self, rate_hz: float) -> None:
        """Change the profile rate (from the next profile on), Hz."""
        if not rate_hz > 0:
            raise ValueError(f'profile rate {rate_hz!r} Hz must be > 0')
        with self.lock:
            self._profile_period_s = 1.0 / rate_hz
            if self.sim_time_s is not None:
                self._skip_past(self.sim_time_s)

    @property
    def profile_period_s(self) -> float:
        """The profile period in sim time, s."""
        return self._profile_period_s

    def _profile_due_s(self) -> float:
        return self._phase_s + self._next_profile * self._profile_period_s

    def _skip_past(self, sim_time_s: float) -> None:
        """The next profile is the trigger's first instant after ``sim_time_s`` (already gone)."""
        self._next_profile = max(0, math.floor(
            (sim_time_s - self._phase_s) / self._profile_period_s + 1e-9) + 1)

    def _take_profile(self, sim_time_s: float) -> ProfileSample:
        index = self._next_profile
        self._skip_past(sim_time_s)
        # each trigger instant once, however the instants round
        self._next_profile = max(self._next_profile, index + 1)
        sensor = self.tcp_pose() @ self.truth.hand_laser
        profile = self.profiler.render(
            sensor, self.welder.deposits,
            sample_rng(self.seed, _PROFILER_SALT, self._motion, index))
        return ProfileSample(sim_time_s, profile)

    # --- camera ---------------------------------------------------------------------

    def request_frame(self) -> FrameRequest:
        """A software trigger: the next cycle takes the exposure."""
        request = FrameRequest()
        with self.lock:
            self._frame_requests.append(request)
        return request

    def render_frame(self, capture: FrameCapture) -> np.ndarray:
        """The image of an exposure (heavy; outside the lock: the scene it draws is fixed)."""
        return self.camera.render(capture.camera_pose,
                                  sample_rng(self.seed, _CAMERA_SALT, capture.index))

    def _take_frame(self, sim_time_s: float) -> tuple[FrameCapture, tuple] | None:
        rate = self.settings.camera_rate_hz
        due = rate > 0 and sim_time_s >= self._next_frame / rate - 1e-9
        if not (due or self._frame_requests):
            return None
        if due:
            self._next_frame = math.floor(sim_time_s * rate + 1e-9) + 1
        self._exposures += 1
        capture = FrameCapture(sim_time_s, self.tcp_pose() @ self.truth.hand_eye,
                               self._exposures)
        requests = tuple(self._frame_requests)
        self._frame_requests.clear()
        return capture, requests

    # --- truth ------------------------------------------------------------------------

    def ground_truth(self) -> dict:
        """The scene's truth and the deposits' fill (JSON-ready)."""
        with self.lock:
            truth = self.scene.ground_truth()
            truth['fill'] = self.welder.fill_summary()
            return truth


class WiredCell:
    """The world wired to the simulated controller's I/O through the welder's channels.

    :meth:`sample` is the world's step for one datagram: the outputs of the
    reply the controller applied last (decoded only when they changed), the
    world's cycle at the TCP the datagram reports, and the inputs it then
    carries (written only when they changed).

    Args:
        world: The world.
        channels: The welder's channels (None: no I/O; the world is stepped alone).
    """

    def __init__(self, world: CellWorld, channels: WelderChannels | None) -> None:
        self.world = world
        self.channels = channels
        self._fields = channels.output_fields if channels is not None else ()
        self._values: tuple | None = None
        self._inputs: WelderInputs | None = None     # as the robot's datagrams carry them

    def sample(self, robot, sim_time_s: float) -> CycleEvents | None:
        """Step the world for the datagram ``robot`` is about to send (a weld_sim.rsi_robot.RsiRobot).

        Returns:
            What the cycle produced, as :meth:`CellWorld.cycle`.
        """
        world, channels = self.world, self.channels
        outputs = None
        if channels is not None:
            received = robot.received
            values = tuple(received.get(k) for k in self._fields)
            if values != self._values:
                self._values = values
                outputs = channels.decode_outputs(received)
        events = world.cycle(sim_time_s, robot.rotation, robot.position_mm, robot.moved, outputs)
        if channels is not None and world.inputs is not self._inputs:
            self._inputs = world.inputs
            robot.set_inputs(channels.encode_inputs(self._inputs))
        return events
