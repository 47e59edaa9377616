"""Partly filled grooves as weld_sim renders them: beads laid by the welder model,
profiles rendered by the profiler model, measured with the empty groove as reference.

The truth is the welder model's: the deposited cross-section per bin (the fill
height of a flat layer, the equivalent flat fill of an uneven one, the open area left).
"""
import numpy as np
import pytest

from conftest import REPO_ROOT
from weld_core.frames import Pose
from weld_laser.laser_profiler_node import laser_lead_mm
from weld_laser.profile_features import extract_profile_batch, extract_profile_features
from weld_laser.seam_scan import cross_section_profile
from weld_sim.calibration import CellCalibration
from weld_sim.profiler_model import ProfilerModel
from weld_sim.scene import load_scene
from weld_sim.welder_model import WelderModel

SCENE = REPO_ROOT / 'config' / 'scenes' / 'paper_three_joints.yaml'
TCP_IN_SEAM = Pose.from_kuka(0.0, 0.0, 30.0, 90.0, 80.0, 0.0)
# beads per layer (lateral positions, mm) and bead area, mm^2: a root pass, two
# beads side by side, then a layer of four (uneven until it flows flat)
LAYERS = [[0.0], [-1.5, 1.5], [-4.0, -1.3, 1.3, 4.0]]
BEAD_MM2 = 20.0


def _profiles(joint, welder, model, hand, rng, ys):
    lead = laser_lead_mm(TCP_IN_SEAM, hand)
    xs, zs = [], []
    for y in ys:
        tcp = joint.seam_pose @ Pose(np.array([0.0, y - lead, 0.0])) @ TCP_IN_SEAM
        prof = model.render(tcp @ hand, welder.deposits, rng)
        x, z = cross_section_profile(prof.x_mm, prof.z_mm,
                                     joint.seam_pose.inverse() @ tcp @ hand)
        xs.append(x)
        zs.append(z)
    return np.array(xs), np.array(zs)


@pytest.mark.parametrize('sequence', [1, 2, 3])
def test_fill_after_each_layer_matches_the_welder_model(sequence):
    scene = load_scene(SCENE)
    joint = scene.joint(sequence)
    g = joint.groove
    welder, model = WelderModel(scene), ProfilerModel(scene)
    hand = CellCalibration().hand_laser
    grid = welder.deposits[sequence]
    rng = np.random.default_rng(sequence)
    ys = np.linspace(0.3, 0.7, 5) * g.length_mm
    for layer, beads in enumerate(LAYERS, start=1):
        for x_mm in beads:
            welder.deposit_volume(sequence, 0.0, g.length_mm, x_mm, BEAD_MM2 * g.length_mm)
        xs, zs = _profiles(joint, welder, model, hand, rng, ys)
        # without the empty groove a filled profile has no root offset ...
        plain = extract_profile_features(xs[0], zs[0])
        assert not (plain.valid and np.isfinite(plain.root_offset_mm))
        # ... with it, every profile measures the fill
        batch = extract_profile_batch(xs, zs, reference=g)
        assert batch.valid.all(), [f.reason for f in batch]
        for i, y in enumerate(ys):
            f = batch[i]
            b = int(grid.y_index(y))
            deposited = float(grid.area_mm2[b])
            open_truth = max(g.area_mm2() - deposited, 0.0)
            height_truth = (g.fill_height_for_area_mm(deposited) if open_truth > 0
                            else g.lower_top_mm())
            assert f.kind == 'filled'
            assert f.feature_confidence.root_offset > 0.5
            assert f.remaining_area_mm2 == pytest.approx(open_truth, abs=1.0 + 0.02 * open_truth)
            assert f.root_offset_mm == pytest.approx(height_truth, abs=0.25), (layer, i)
            row = grid.top_mm[b][np.isfinite(grid.top_mm[b])]
            if np.ptp(row) < 0.05:       # a flat layer: its level is the fill height
                assert f.root_offset_mm == pytest.approx(float(row.mean()), abs=0.2)
            assert abs(f.seam_x_mm) < 60.0 and np.isfinite(f.seam_z_mm)
        assert batch[0].root_offset_mm == pytest.approx(
            extract_profile_features(xs[0], zs[0], reference=g).root_offset_mm, abs=1e-9)


def test_an_empty_groove_is_unchanged_by_a_reference():
    scene = load_scene(SCENE)
    joint = scene.joint(1)
    welder, model = WelderModel(scene), ProfilerModel(scene)
    xs, zs = _profiles(joint, welder, model, CellCalibration().hand_laser,
                       np.random.default_rng(0), [100.0])
    a = extract_profile_features(xs[0], zs[0])
    b = extract_profile_features(xs[0], zs[0], reference=joint.groove)
    assert a.valid and a.kind == 'empty' and b.kind == 'empty'
    assert b.thickness_mm == a.thickness_mm and b.root_gap_mm == a.root_gap_mm
    assert b.root_offset_mm == 0.0
