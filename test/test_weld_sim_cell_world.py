"""CellWorld, the simulated cell's one world (pure, no rclpy).

The world is stepped as the simulated controller's RSI thread steps it: one
``cycle()`` per RSI cycle with the cycle's sim time, the true TCP and the
welder's outputs of the reply the controller applied last (the welder is
driven only through them, as on a real cell). Checked: profiles only while
the transfer is on, at multiples of the profile period from the latest motion
start and keyed by their place in that sequence (not by the order or number of
other calls), on the true surfaces; the same motion giving the same profiles
and bead after rests of any length; arc-on output refusals (reported in the
cycle's messages, no arc); the deposited volume as the integral of the wire
feed over the cycles' sim time (moving and resting torch, the remainder at the
arc-on output's falling edge); every arc stop publishing the deposits from its
cycle; the arc breaking away from the work; an injected arc drop; the
wire-touch input switching in the cycle the wire meets the plate; software
triggers; the settings' validation.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from conftest import REPO_ROOT
from weld_core.frames import Pose, homogeneous
from weld_rsi_bridge.welder_channels import WelderOutputs
from weld_sim.calibration import config_dir, load_cell
from weld_sim.cell_world import ArcSettings, CellSettings, CellWorld, sample_rng
from weld_sim.profiler_model import ProfilerSpec
from weld_sim.scene import load_scene
from weld_sim.welder_model import bead_area_mm2
from weld_sim.workpiece import surface_height_mm

SCENE = REPO_ROOT / 'config' / 'scenes' / 'short_joint.yaml'
CYCLE_S = 0.004
T0 = 1.0                      # sim time of the first cycle, s (sim_cell's sim_start_time_s)
ARC = ArcSettings(wire_feed_mm_s=76.63, current_a=144.0, voltage_v=21.9)
NOISE_FREE = ProfilerSpec(depth_noise_mm=0.0, dropout_probability=0.0, outlier_probability=0.0)


def arc_outputs(arc: ArcSettings, touch_sense: bool = False) -> WelderOutputs:
    """The outputs that strike (rising edge) or hold an arc with these settings (gas on)."""
    return WelderOutputs(arc_on=True, gas=True, touch_sense=touch_sense,
                         wire_feed_m_min=arc.wire_feed_mm_s * 0.06,
                         current_a=arc.current_a, voltage_v=arc.voltage_v)


ARC_ON = arc_outputs(ARC)
ARC_OFF = WelderOutputs()             # every output off: the falling edge stops the arc

# The torch pointing down in {S} (tool X = -Z of {S}, the wire), travelling along
# the seam (tool Z = +Y of {S}, the laser line 30 mm ahead, across the groove).
TORCH_IN_SEAM = np.array([[0.0, -1.0, 0.0],
                          [0.0, 0.0, 1.0],
                          [-1.0, 0.0, 0.0]])


@pytest.fixture(scope='module')
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope='module')
def truth():
    return load_cell(config_dir() / 'cell' / 'sim_truth')


@pytest.fixture(scope='module')
def joint(scene):
    return scene.joints[0]


def tcp_at(joint, x_mm: float, y_mm: float, z_mm: float) -> Pose:
    """The TCP at a point of {S} (mm), the torch pointing down, travelling along +Y of {S}."""
    return Pose.from_matrix(joint.seam_pose.to_matrix()
                            @ homogeneous(TORCH_IN_SEAM, [x_mm, y_mm, z_mm]))


class Driver:
    """Steps a world as the RSI thread does: cycle k at sim time T0 + k * cycle_s."""

    def __init__(self, world: CellWorld, t0: float = T0):
        self.world = world
        self.t0 = t0
        self.k = 0
        self.last_pose: Pose | None = None

    @property
    def next_time_s(self) -> float:
        # rounded, so that worlds of different cycles meet at bit-identical instants
        return round(self.t0 + self.k * self.world.settings.cycle_s, 9)

    def step(self, pose: Pose, outputs: WelderOutputs | None = None):
        """One cycle at ``pose`` with the welder's outputs (None: unchanged); (t, events)."""
        t = self.next_time_s
        self.k += 1
        moving = self.last_pose is None or not np.array_equal(pose.to_matrix(),
                                                              self.last_pose.to_matrix())
        self.last_pose = pose
        return t, self.world.cycle(t, pose.rotation, pose.position_mm, moving, outputs)


def make_world(scene, truth, seed: int = 7, **settings) -> CellWorld:
    profiler_spec = settings.pop('profiler_spec', None)
    return CellWorld(scene, truth, seed, CellSettings(**settings), profiler_spec=profiler_spec)


def deposited_volume_mm3(world: CellWorld, joint) -> float:
    grid = world.welder.deposits[joint.sequence]
    return float(grid.area_mm2.sum() * grid.dy_mm)


def melt_rate_mm3_s(world: CellWorld, wire_feed_mm_s: float) -> float:
    spec = world.welder.spec
    return spec.wire_area_mm2 * wire_feed_mm_s * spec.deposition_coefficient


# --- profiler ------------------------------------------------------------------------


def _weld_and_scan_after_rest(scene, truth, joint, rest_cycles: int):
    """A rest of ``rest_cycles`` with the transfer and the arc on, then one motion."""
    world = make_world(scene, truth, profile_rate_hz=25.0)
    drive = Driver(world)
    start = tcp_at(joint, 0.0, 20.0, 3.0)
    drive.step(start)
    world.set_transfer(True)
    for i in range(rest_cycles):                 # the graph's latency before the pass moves
        drive.step(start, ARC_ON if i == 0 else None)       # struck in the first, burning
    samples = []
    for k in range(1, 301):                      # 6 mm/s along the seam for 1.2 s
        t, events = drive.step(tcp_at(joint, 0.0, 20.0 + 6.0 * CYCLE_S * k, 3.0))
        if events is not None and events.profile is not None:
            samples.append((round(t - drive.t0, 9), events.profile.profile))
    # arc off where the pass ended: the metal since the last deposit step goes in there
    _, events = drive.step(drive.last_pose, ARC_OFF)
    assert events.deposits_changed and world.status().arc is None
    return world, samples


def test_a_motion_gives_the_same_samples_after_any_rest(scene, truth, joint):
    # in fast mode a rest lasts what the graph's latency lasts: the motion after it,
    # its profiles (places and noise) and its bead must not depend on it
    runs = [_weld_and_scan_after_rest(scene, truth, joint, rest) for rest in (3, 17, 40)]
    rate = melt_rate_mm3_s(runs[0][0], ARC.wire_feed_mm_s)
    (world_a, samples_a), *others = runs
    positions_a = [t - samples_a[0][0] for t, _ in samples_a]
    for (world_b, samples_b), rest in zip(others, (17, 40)):
        assert [t - samples_b[0][0] for t, _ in samples_b] == pytest.approx(positions_a)
        for (_, pa), (_, pb) in zip(samples_a, samples_b):
            assert np.array_equal(pa.z_mm, pb.z_mm, equal_nan=True)
        grid_a = world_a.welder.deposits[joint.sequence]
        grid_b = world_b.welder.deposits[joint.sequence]
        # the bead along the motion is the same; only the rest's metal, in the one bin
        # under the resting wire tip, differs
        extra_mm3 = (rest - 3) * CYCLE_S * rate
        differ = np.flatnonzero(np.abs(grid_b.area_mm2 - grid_a.area_mm2) > 1e-9)
        assert differ.size == 1
        assert (grid_b.area_mm2 - grid_a.area_mm2)[differ[0]] * grid_b.dy_mm == \
            pytest.approx(extra_mm3, rel=1e-9)



def test_profiles_only_with_transfer_on_at_multiples_of_the_period(scene, truth, joint):
    world = make_world(scene, truth, profile_rate_hz=25.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 40.0, 3.0)
    world.set_transfer(False)
    for _ in range(100):
        _, events = drive.step(pose)
        assert events is None or events.profile is None
    world.set_transfer(True)
    assert world.transfer
    stamps = []
    for _ in range(250):                      # 1 s of sim time
        t, events = drive.step(pose)
        if events is not None and events.profile is not None:
            assert events.profile.sim_time_s == t       # taken in this cycle
            stamps.append(t)
    period = 1.0 / 25.0
    assert len(stamps) == 25
    assert np.allclose(np.array(stamps) / period, np.round(np.array(stamps) / period), atol=1e-6)
    assert np.allclose(np.diff(stamps), period, atol=1e-9)
    # switched off: none from the next cycle on
    world.set_transfer(False)
    for _ in range(50):
        _, events = drive.step(pose)
        assert events is None or events.profile is None


@pytest.mark.parametrize('switch', ['transfer', 'rate'])
def test_switched_on_right_after_a_due_cycle_the_first_profile_waits_for_the_next_multiple(
        scene, truth, joint, switch):
    # the cycle at 1.2 s (a multiple of 40 ms) has run when the transfer is switched on
    # (or the rate changed): that instant is gone, the first profile is the one at 1.24 s
    world = make_world(scene, truth, profile_rate_hz=25.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 40.0, 3.0)
    if switch == 'rate':
        world.set_transfer(True)
    for _ in range(51):                       # the last at 1.2 s
        drive.step(pose)
    assert world.sim_time_s == pytest.approx(1.2)
    if switch == 'transfer':
        world.set_transfer(True)
    else:
        world.set_profile_rate(25.0)
    stamps = []
    for _ in range(30):
        t, events = drive.step(pose)
        if events is not None and events.profile is not None:
            stamps.append(t)
    assert stamps[:3] == pytest.approx([1.24, 1.28, 1.32], abs=1e-9)


def test_a_rate_off_the_cycle_grid_keeps_its_mean_and_takes_the_next_cycle(scene, truth, joint):
    # 30 Hz: the profile due at k/30 s is taken in the first RSI cycle at or after it
    world = make_world(scene, truth, profile_rate_hz=30.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 40.0, 3.0)
    world.set_transfer(True)
    stamps = []
    for _ in range(500):                      # 2 s
        t, events = drive.step(pose)
        if events is not None and events.profile is not None:
            stamps.append(t)
    assert len(stamps) in (60, 61)
    index = np.floor(np.array(stamps) * 30.0 + 1e-6)          # the latest k/30 <= stamp
    assert np.all(np.diff(index) == 1)                          # none lost, none twice
    assert np.all(np.array(stamps) - index / 30.0 < CYCLE_S - 1e-9)


def test_profile_noise_is_keyed_by_the_sample_not_by_the_order_of_calls(scene, truth, joint):
    def pose_at(t):                           # moving along the seam at 10 mm/s
        return tcp_at(joint, 0.0, 30.0 + 10.0 * (t - T0), 3.0)

    def profiles(world, drive, n_cycles, extra=None):
        got = {}
        for i in range(n_cycles):
            outputs = extra(world, i) if extra is not None else None
            t, events = drive.step(pose_at(drive.next_time_s), outputs)
            if events is not None and events.profile is not None:
                got[round(t, 6)] = events.profile.profile
        return got

    a = make_world(scene, truth, seed=11)
    a.set_transfer(True)
    got_a = profiles(a, Driver(a), 300)

    # another world: 12 ms cycles, the transfer switched on late, triggers, status
    # queries and touch-sense outputs in between: other calls, another number of them
    b = make_world(scene, truth, seed=11, cycle_s=0.012)
    drive_b = Driver(b)
    profiles(b, drive_b, 13)

    def noise(world, i):
        """Other calls before cycle i; the outputs that cycle then carries."""
        if i % 3 == 0:
            world.request_frame()
        world.status()
        if i % 7 == 0:
            return WelderOutputs(touch_sense=i % 2 == 0)
        return None
    b.set_transfer(True)
    got_b = profiles(b, drive_b, 90, noise)

    common = sorted(set(got_a) & set(got_b))
    assert len(common) >= 5, (sorted(got_a), sorted(got_b))
    for t in common:
        pa, pb = got_a[t], got_b[t]
        np.testing.assert_array_equal(pa.x_mm, pb.x_mm)
        np.testing.assert_array_equal(pa.z_mm, pb.z_mm)
    # another seed: other noise at the same instant
    c = make_world(scene, truth, seed=12)
    c.set_transfer(True)
    got_c = profiles(c, Driver(c), 300)
    t = common[0]
    assert not np.array_equal(np.nan_to_num(got_a[t].z_mm), np.nan_to_num(got_c[t].z_mm))
    # and the generator itself: the same draws for the same sample
    assert sample_rng(11, 2910, 40).random() == sample_rng(11, 2910, 40).random()
    assert sample_rng(11, 2910, 40).random() != sample_rng(11, 2910, 41).random()


def _residuals(world, joint, pose, profile):
    """Heights of the valid points above the true surface (deposits included), and {S} points."""
    sensor = pose @ world.truth.hand_laser
    v = profile.valid
    pts = sensor.transform_points(np.stack([profile.x_mm[v], np.zeros(v.sum()),
                                            profile.z_mm[v]], axis=1))
    local = joint.seam_pose.inverse().transform_points(pts)
    h = surface_height_mm(joint, world.welder.deposits[joint.sequence], local[:, 0], local[:, 1])
    return local[:, 2] - h, local


def test_profile_points_lie_on_the_true_surfaces_and_the_deposits(scene, truth, joint):
    world = make_world(scene, truth, profiler_spec=NOISE_FREE)
    drive = Driver(world)
    world.set_transfer(True)
    pose = tcp_at(joint, 0.0, 40.0, 3.0)
    _, events = drive.step(pose)
    profile = events.profile.profile
    res, local = _residuals(world, joint, pose, profile)
    assert profile.valid.sum() > 1000
    on_face = np.abs(np.abs(local[:, 0]) - joint.groove.root_gap_mm / 2.0) < 1e-6
    assert np.abs(res[~on_face]).max() < 1e-6
    assert np.any(np.abs(local[:, 2]) < 1e-6)            # the backing, through the gap
    # the laser line crosses the groove 30 mm ahead of the TCP
    assert np.ptp(local[:, 0]) > joint.groove.top_width_mm()
    assert np.allclose(local[:, 1], 40.0 + 30.0, atol=1e-6)

    # weld 40 mm at 5 mm/s (struck in the first cycle of the pass), then look at the bead
    world.set_transfer(False)
    for k in range(int(40.0 / 5.0 / CYCLE_S)):
        drive.step(tcp_at(joint, 0.0, 40.0 + 5.0 * CYCLE_S * (k + 1), 3.0),
                   ARC_ON if k == 0 else None)
    drive.step(drive.last_pose, ARC_OFF)                   # off at the pass's end
    assert world.status().arc is None
    back = tcp_at(joint, 0.0, 20.0, 3.0)                  # the laser on the bead (y 50)
    drive.step(back)
    world.set_transfer(True)
    events = None
    for _ in range(int(world.profile_period_s / CYCLE_S) + 1):   # the next multiple
        _, events = drive.step(back)
        if events is not None and events.profile is not None:
            break
    profile = events.profile.profile
    res, local = _residuals(world, joint, back, profile)
    assert np.abs(res[np.abs(np.abs(local[:, 0]) - 0.75) > 1e-6]).max() < 1e-6
    bottom = local[np.abs(local[:, 0]) < 0.5, 2]
    area = bead_area_mm2(truth.wire_diameter_mm, ARC.wire_feed_mm_s, 5.0)
    assert bottom.min() == pytest.approx(
        joint.groove.at(float(np.median(local[:, 1]))).fill_height_for_area_mm(area), abs=0.3)


def test_noisy_profile_points_lie_on_the_surfaces_within_the_noise(scene, truth, joint):
    world = make_world(scene, truth)                  # the default profiler: 0.02 mm noise
    drive = Driver(world)
    world.set_transfer(True)
    pose = tcp_at(joint, 0.0, 40.0, 3.0)
    _, events = drive.step(pose)
    res, _ = _residuals(world, joint, pose, events.profile.profile)
    inliers = np.abs(res) < 5 * 0.02 * 1.1
    assert inliers.mean() > 0.99
    assert np.std(res[inliers]) == pytest.approx(0.02, rel=0.25)


# --- welder: arc on -----------------------------------------------------------------


def test_arc_on_output_is_refused_away_from_the_work_and_out_of_range(scene, truth, joint):
    # a refusal does not raise: the cycle's messages say why, and no arc burns
    world = make_world(scene, truth)
    assert world.status().arc is None
    drive = Driver(world)
    # the very first cycle carries the rising edge, the wire tip ~40 mm above
    _, events = drive.step(tcp_at(joint, 0.0, 60.0, 40.0), ARC_ON)
    assert len(events.messages) == 1
    assert re.fullmatch(r'arc on output: the wire tip is \d+\.\d mm above the work.*',
                        events.messages[0]), events.messages
    assert not events.deposits_changed
    assert world.status().arc is None and not world.inputs.arc_established
    # the output held on at the work strikes nothing: only a rising edge strikes
    near = tcp_at(joint, 0.0, 60.0, 3.0)
    _, events = drive.step(near, ARC_ON)
    assert events is None or not events.messages
    assert world.status().arc is None and not world.inputs.arc_established
    _, events = drive.step(near, ARC_OFF)
    assert events is None or not (events.deposits_changed or events.messages)  # it did not burn
    # a set-point out of range
    _, events = drive.step(near, arc_outputs(ArcSettings(5000.0, 144.0, 21.9)))
    assert len(events.messages) == 1
    assert events.messages[0].startswith('arc on output: wire feed speed 5000 ')
    assert world.status().arc is None and not world.inputs.arc_established
    drive.step(near, ARC_OFF)
    # at the work with good settings: it burns from that cycle, on the joint under the wire
    _, events = drive.step(near, ARC_ON)
    assert events is None or not events.messages
    arc = world.status().arc
    assert arc is not None and world.inputs.arc_established
    assert (arc.wire_feed_mm_s, arc.current_a, arc.voltage_v) == pytest.approx(
        (ARC.wire_feed_mm_s, ARC.current_a, ARC.voltage_v), rel=1e-12)
    _, events = drive.step(near, ARC_OFF)
    assert events.deposits_changed                        # it burned
    assert world.status().arc is None and not world.inputs.arc_established
    assert deposited_volume_mm3(world, joint) > 0.0       # in the joint under the wire
    _, events = drive.step(near, ARC_OFF)
    assert events is None or not events.deposits_changed
    assert world.drop_arc('nothing burns') is False


def test_a_touch_sense_output_in_the_very_first_cycle_works(scene, truth, joint):
    # the outputs come with a cycle, so there is a TCP to sense at
    world = make_world(scene, truth)
    assert not world.status().touch_sensing and not world.inputs.wire_touch
    drive = Driver(world)
    plate = tcp_at(joint, -30.0, 60.0, joint.groove.thickness_mm - 0.5)
    assert world.welder.touching(plate)
    drive.step(plate, WelderOutputs(touch_sense=True))
    status = world.status()
    assert status.touch_sensing and status.touching and world.inputs.wire_touch
    # switched off: dead in the next cycle
    drive.step(plate, ARC_OFF)
    assert not world.status().touch_sensing and not world.status().touching
    assert not world.inputs.wire_touch


# --- welder: deposits -------------------------------------------------------------


@pytest.mark.parametrize('speed_mm_s, wfs_mm_s', [(5.0, 76.63), (8.0, 120.0)])
def test_deposited_area_along_the_seam_matches_the_bead_model(scene, truth, joint, speed_mm_s,
                                                              wfs_mm_s):
    world = make_world(scene, truth)
    drive = Driver(world)
    y0, length = 20.0, 60.0
    drive.step(tcp_at(joint, 0.0, y0, 3.0))
    arc = arc_outputs(ArcSettings(wfs_mm_s, 150.0, 22.0))
    n = int(round(length / speed_mm_s / CYCLE_S))
    for k in range(1, n + 1):                 # struck in the first cycle of the pass
        _, events = drive.step(tcp_at(joint, 0.0, y0 + speed_mm_s * CYCLE_S * k, 3.0),
                               arc if k == 1 else None)
        assert events is None or not events.messages
        assert world.inputs.arc_established, k
    _, events = drive.step(drive.last_pose, ARC_OFF)      # off where the pass ended
    assert events.deposits_changed and not events.messages
    grid = world.welder.deposits[joint.sequence]
    # the true wire tip is 1.03 mm behind the TCP along the seam (the TCP error)
    y = np.arange(grid.area_mm2.size) * grid.dy_mm
    middle = (y > y0 + 5.0) & (y < y0 + length - 5.0)
    expected = bead_area_mm2(truth.wire_diameter_mm, wfs_mm_s, speed_mm_s)
    np.testing.assert_allclose(grid.area_mm2[middle], expected, rtol=0.03)
    # all the metal melted in n cycles went in (n * cycle_s of sim time)
    assert deposited_volume_mm3(world, joint) == pytest.approx(
        melt_rate_mm3_s(world, wfs_mm_s) * n * CYCLE_S, rel=1e-9)


def test_a_resting_torch_deposits_for_the_cycles_sim_time_and_arc_off_adds_the_rest(
        scene, truth, joint):
    world = make_world(scene, truth, deposit_every_n_cycles=10)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 3.0)
    drive.step(pose)
    rate = melt_rate_mm3_s(world, ARC.wire_feed_mm_s)
    for i in range(257):                      # resting: moving=False every cycle
        drive.step(pose, ARC_ON if i == 0 else None)       # struck in the first, burning
    # 25 deposit steps of 10 cycles so far; the 7 cycles since wait for the next
    assert deposited_volume_mm3(world, joint) == pytest.approx(rate * 250 * CYCLE_S, rel=1e-9)
    # the falling edge puts them in at the start of its cycle (which burns no more)
    _, events = drive.step(pose, ARC_OFF)
    assert events.deposits_changed
    assert deposited_volume_mm3(world, joint) == pytest.approx(rate * 257 * CYCLE_S, rel=1e-9)
    # sim time, not wall time: the same cycles spread over a 12 ms cycle weigh 3 times more
    slow = make_world(scene, truth, cycle_s=0.012)
    drive = Driver(slow)
    drive.step(pose)
    for i in range(257):
        drive.step(pose, ARC_ON if i == 0 else None)
    drive.step(pose, ARC_OFF)
    assert deposited_volume_mm3(slow, joint) == pytest.approx(rate * 257 * 0.012, rel=1e-9)
    # all of it in the bin under the tip
    grid = slow.welder.deposits[joint.sequence]
    assert np.count_nonzero(grid.area_mm2) == 1


def test_every_arc_stop_publishes_the_deposits_from_its_cycle(scene, truth, joint):
    # the cycle of the falling edge asks the node to publish the deposits, complete
    # (the remainder in), not before and not again after
    world = make_world(scene, truth, deposit_every_n_cycles=10)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 3.0)
    drive.step(pose)
    rate = melt_rate_mm3_s(world, ARC.wire_feed_mm_s)
    for i in range(23):
        _, events = drive.step(pose, ARC_ON if i == 0 else None)
        assert events is None or not events.deposits_changed
    _, events = drive.step(pose, ARC_OFF)
    assert events.deposits_changed and not events.messages
    assert world.status().arc is None and not world.inputs.arc_established
    assert deposited_volume_mm3(world, joint) == pytest.approx(rate * 23 * CYCLE_S, rel=1e-9)
    for outputs in (None, ARC_OFF, None):
        _, events = drive.step(pose, outputs)
        assert events is None or not events.deposits_changed


def test_the_arc_breaks_when_the_tip_leaves_the_work(scene, truth, joint):
    world = make_world(scene, truth, arc_break_distance_mm=15.0, deposit_every_n_cycles=10)
    drive = Driver(world)
    drive.step(tcp_at(joint, 0.0, 60.0, 3.0))
    broke_at = beyond_at = None
    messages = []
    for k in range(1, 200):
        pose = tcp_at(joint, 0.0, 60.0, 3.0 + 0.2 * k)    # lifting 0.2 mm per cycle
        distance, _ = world.welder.tip_distance_to_work_mm(pose)
        if beyond_at is None and distance > 15.0:
            beyond_at = k
        _, events = drive.step(pose, ARC_ON if k == 1 else None)   # struck in the first
        if events is not None and events.messages:
            messages.extend(events.messages)
            assert events.deposits_changed
            broke_at = k
            break
        assert world.status().arc is not None, k
    assert broke_at is not None and beyond_at is not None
    # checked at each deposit step: within deposit_every_n_cycles after it went too far
    assert beyond_at <= broke_at < beyond_at + 10
    assert len(messages) == 1 and messages[0].startswith('arc broke: wire tip')
    distance = float(messages[0].split('wire tip ')[1].split(' mm')[0])
    assert distance > 15.0
    assert world.status().arc is None and not world.inputs.arc_established
    # already out: the output's falling edge has no bead left to publish
    _, events = drive.step(drive.last_pose, ARC_OFF)
    assert events is None or not (events.deposits_changed or events.messages)
    assert world.drop_arc('already out') is False


def test_drop_arc_puts_out_a_burning_arc_until_the_next_rising_edge(scene, truth, joint):
    # an injected fault: the arc goes out whatever the outputs say
    world = make_world(scene, truth, deposit_every_n_cycles=10)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 3.0)
    drive.step(pose)
    rate = melt_rate_mm3_s(world, ARC.wire_feed_mm_s)
    for i in range(15):
        drive.step(pose, ARC_ON if i == 0 else None)
    assert world.inputs.arc_established
    assert world.drop_arc('x') is True
    assert world.status().arc is None
    # the metal since the last deposit step went in at once
    assert deposited_volume_mm3(world, joint) == pytest.approx(rate * 15 * CYCLE_S, rel=1e-9)
    # the next cycle reports it (the arc-on output still on)
    _, events = drive.step(pose, ARC_ON)
    assert events.messages == ('x',) and events.deposits_changed
    assert not world.inputs.arc_established
    # the arc stays out while the output stays on, set-points changed or not
    other = arc_outputs(ArcSettings(100.0, 160.0, 23.0))
    for outputs in (None, ARC_ON, other, None):
        _, events = drive.step(pose, outputs)
        assert events is None or not (events.deposits_changed or events.messages)
        assert world.status().arc is None and not world.inputs.arc_established
    assert deposited_volume_mm3(world, joint) == pytest.approx(rate * 15 * CYCLE_S, rel=1e-9)
    assert world.drop_arc('y') is False                   # nothing burns
    _, events = drive.step(pose)
    assert events is None or not (events.deposits_changed or events.messages)
    # the falling edge finds no arc; the next rising edge strikes again
    _, events = drive.step(pose, ARC_OFF)
    assert events is None or not (events.deposits_changed or events.messages)
    _, events = drive.step(pose, ARC_ON)
    assert events is None or not events.messages
    assert world.status().arc is not None and world.inputs.arc_established


# --- welder: touch input ------------------------------------------------------------


def _lower_onto_the_plate(world, drive, joint, sensing: bool):
    """Lower the wire onto the left plate 0.05 mm per cycle; (first touching cycle, inputs).

    The touch-sense output (on with ``sensing``) comes with the cycle above the
    plate; ``inputs`` has (cycle, wire-touch input, status touching) of each cycle.
    """
    top = joint.groove.thickness_mm
    drive.step(tcp_at(joint, -30.0, 60.0, top + 3.0), WelderOutputs(touch_sense=sensing))
    assert world.status().touch_sensing == sensing
    assert not world.inputs.wire_touch and not world.status().touching
    first = None
    inputs = []
    for k in range(1, 160):
        pose = tcp_at(joint, -30.0, 60.0, top + 3.0 - 0.05 * k)
        if first is None and world.welder.touching(pose):
            first = k
        drive.step(pose)
        inputs.append((k, world.inputs.wire_touch, world.status().touching))
    return first, inputs


def test_touch_input_switches_in_the_cycle_the_wire_meets_the_plate(scene, truth, joint):
    world = make_world(scene, truth)
    drive = Driver(world)
    first, inputs = _lower_onto_the_plate(world, drive, joint, sensing=True)
    assert first is not None
    assert all(wire == touching for _, wire, touching in inputs)
    switched = [k for k, wire, _ in inputs if wire]
    assert switched and switched[0] == first                # in that very cycle
    assert all(not wire for k, wire, _ in inputs if k < first)
    assert world.inputs.wire_touch and world.status().touching
    # the arc kills the touch input (touch sensing held on), and it comes back after arc off
    here = drive.last_pose
    drive.step(here, arc_outputs(ARC, touch_sense=True))
    assert world.inputs.arc_established
    assert not world.inputs.wire_touch and not world.status().touching
    drive.step(here)
    assert not world.inputs.wire_touch and not world.status().touching
    _, events = drive.step(here, WelderOutputs(touch_sense=True))
    assert events.deposits_changed and not world.inputs.arc_established
    assert world.inputs.wire_touch and world.status().touching
    # switched off: dead in that cycle
    drive.step(here, ARC_OFF)
    assert not world.inputs.wire_touch and not world.status().touching


def test_touch_input_is_never_live_with_touch_sensing_off(scene, truth, joint):
    world = make_world(scene, truth)
    drive = Driver(world)
    first, inputs = _lower_onto_the_plate(world, drive, joint, sensing=False)
    assert first is not None                                  # the wire did touch
    assert inputs and not any(wire or touching for _, wire, touching in inputs)
    assert not world.status().touching and not world.status().touch_sensing


# --- camera ---------------------------------------------------------------------------


def test_a_software_trigger_is_answered_by_the_next_cycle(scene, truth, joint):
    world = make_world(scene, truth, camera_rate_hz=0.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 50.0)
    for _ in range(5):
        _, events = drive.step(pose)
        assert events is None or events.frame is None       # triggered only
    first, second = world.request_frame(), world.request_frame()
    moved = tcp_at(joint, 2.0, 62.0, 50.0)
    t, events = drive.step(moved)
    capture, requests = events.frame
    assert requests == (first, second)
    assert capture.sim_time_s == t
    assert capture.index == 1                 # the first exposure
    assert capture.camera_pose.translation_error_mm(moved @ truth.hand_eye) < 1e-9
    assert not first.done.is_set()               # set once the node published the frame
    _, events = drive.step(moved)
    assert events is None or events.frame is None


def test_a_free_running_camera_exposes_at_multiples_of_its_period(scene, truth, joint):
    world = make_world(scene, truth, camera_rate_hz=5.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 50.0)
    stamps = []
    for _ in range(500):                        # 2 s
        t, events = drive.step(pose)
        if events is not None and events.frame is not None:
            stamps.append(t)
    assert len(stamps) == 10
    assert np.allclose(np.diff(stamps), 0.2, atol=1e-9)
    assert np.allclose(np.array(stamps) * 5.0, np.round(np.array(stamps) * 5.0), atol=1e-6)


# --- settings ---------------------------------------------------------------------


@pytest.mark.parametrize('field, value', [
    ('cycle_s', 0.0), ('cycle_s', float('nan')), ('profile_rate_hz', -25.0),
    ('arc_break_distance_mm', 0.0), ('camera_rate_hz', -1.0),
    ('deposit_every_n_cycles', 0)])
def test_cell_settings_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f'^{field}='):
        CellSettings(**{field: value})


def test_profile_rate_changes_take_the_next_profile_and_reject_bad_rates(scene, truth, joint):
    world = make_world(scene, truth, profile_rate_hz=25.0)
    drive = Driver(world)
    pose = tcp_at(joint, 0.0, 60.0, 3.0)
    world.set_transfer(True)
    for _ in range(37):
        drive.step(pose)
    world.set_profile_rate(50.0)
    assert world.profile_period_s == pytest.approx(0.02)
    stamps = []
    for _ in range(100):
        t, events = drive.step(pose)
        if events is not None and events.profile is not None:
            stamps.append(t)
    assert np.allclose(np.diff(stamps), 0.02, atol=1e-9)
    assert math.isclose(stamps[0] * 50.0, round(stamps[0] * 50.0), abs_tol=1e-6)
    with pytest.raises(ValueError, match='profile rate'):
        world.set_profile_rate(0.0)


# --- welder: the I/O channels -------------------------------------------------------


def test_the_outputs_strike_and_stop_the_arc_and_the_inputs_report_it(scene, truth, joint):
    world = make_world(scene, truth)
    drive = Driver(world)
    arc = ARC_ON
    # away from the work the arc-on output strikes nothing, and says why
    far = tcp_at(joint, 0.0, 60.0, 40.0)
    drive.step(far)
    events = world.cycle(drive.next_time_s, far.rotation, far.position_mm, False, arc)
    assert events.messages and 'mm above the work' in events.messages[0]
    assert not world.inputs.arc_established and world.inputs.process_ready
    off = WelderOutputs(wire_feed_m_min=arc.wire_feed_m_min)
    world.cycle(drive.next_time_s, far.rotation, far.position_mm, False, off)
    # at the work: established in that cycle, with the set-points
    near = tcp_at(joint, 0.0, 60.0, 3.0)
    drive.step(near)
    world.cycle(drive.next_time_s, near.rotation, near.position_mm, False, arc)
    assert world.inputs.arc_established
    assert world.status().arc.wire_feed_mm_s == pytest.approx(ARC.wire_feed_mm_s)
    # unchanged outputs (None) leave it burning; the falling edge stops it
    world.cycle(drive.next_time_s, near.rotation, near.position_mm, False, None)
    assert world.status().arc is not None
    events = world.cycle(drive.next_time_s, near.rotation, near.position_mm, False, off)
    assert world.status().arc is None and not world.inputs.arc_established
    assert events.deposits_changed                 # the bead is published from the cycle
    assert deposited_volume_mm3(world, joint) > 0.0
    # the touch-sense output switches the wire-touch input, live at the plate
    top = joint.groove.thickness_mm
    plate = tcp_at(joint, -30.0, 60.0, top - 0.5)
    drive.step(plate)
    sense = WelderOutputs(touch_sense=True, wire_feed_m_min=arc.wire_feed_m_min)
    world.cycle(drive.next_time_s, plate.rotation, plate.position_mm, False, sense)
    assert world.inputs.wire_touch
    world.cycle(drive.next_time_s, plate.rotation, plate.position_mm, False, off)
    assert not world.inputs.wire_touch


def test_each_trigger_instant_gives_one_profile_whatever_the_rounding_of_sim_time(
        scene, truth, joint):
    # sim time as a running float sum from 0 drifts: 160 s on, a trigger instant computed
    # from it fell a hair before its cycle, and the same profile came again a cycle later.
    # Every profile of the motion once, one period apart.
    world = make_world(scene, truth, profile_rate_hz=25.0)
    world.set_transfer(True)
    t = 0.0
    for _ in range(40025):
        t += CYCLE_S
    stamps = []
    for k in range(12000):
        pose = tcp_at(joint, 0.0, 20.0 + 0.005 * k, 3.0)
        events = world.cycle(t, pose.rotation, pose.position_mm, True)
        if events is not None and events.profile is not None:
            stamps.append(t)
        t += CYCLE_S
    assert len(stamps) == 1200
    assert np.allclose(np.diff(stamps), 0.04, atol=1e-6)
