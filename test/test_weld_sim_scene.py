"""Scene model: the paper's joints, QR placement, seeds, random scenes and bad scene files."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from weld_core.frames import Pose
from weld_sim.errors import SceneError
from weld_sim.scene import load_scene, random_scene, scene_from_dict
from weld_sim.workpiece import wall_height_mm

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / 'config' / 'scenes' / 'paper_three_joints.yaml'


def paper_data():
    return yaml.safe_load(PAPER.read_text())


def test_paper_scene_has_the_papers_three_joints_in_reach_within_ten_degrees():
    scene = load_scene(PAPER)
    features = [(j.groove.thickness_mm, j.groove.groove_angle_deg, j.groove.root_gap_mm,
                 j.groove.root_face_mm, j.groove.length_mm) for j in scene.joints]
    assert features == [(15.28, 87.60, 2.09, 1.80, 300.0), (15.10, 86.81, 2.10, 1.57, 300.0),
                        (9.87, 91.60, 2.22, 2.06, 300.0)]
    for joint in scene.joints:
        _, _, _, a, b, c = joint.seam_pose.to_kuka()
        assert max(abs(a), abs(b), abs(c)) <= 10.0
        for end in joint.seam_line_base_mm():
            assert np.linalg.norm(end) <= 541.0
        assert joint.qr_edge_mm == pytest.approx(60.1)
        assert joint.qr_payload == f'weldjoint:{joint.sequence}:joint_{joint.sequence}'


def test_qr_error_is_within_the_configured_bounds_and_reproducible_by_seed():
    a, b = load_scene(PAPER, seed=11), load_scene(PAPER, seed=11)
    c = load_scene(PAPER, seed=12)
    for ja, jb, jc in zip(a.joints, b.joints, c.joints):
        assert ja.qr_error == jb.qr_error
        assert ja.qr_error != jc.qr_error
        ideal = ja.seam_pose @ ja.ideal_qr_in_seam()
        true = ja.qr_pose()
        assert true.translation_error_mm(ideal) <= 3.0 + 1e-9
        assert true.rotation_error_deg(ideal) <= 3.0 + 1e-9
        # the marker stays flat on the plate: its Z is the plate normal
        assert np.dot(true.rotation[:, 2], ja.seam_pose.rotation[:, 2]) == pytest.approx(1.0)


def test_stepping_minus_x_of_w_from_w1_drops_into_the_groove_within_two_steps():
    # Algorithm 1 starts at the {W} origin and steps -5 mm in X of {W}
    for seed in range(20):
        scene = load_scene(PAPER, seed=seed)
        for joint in scene.joints:
            s_w = joint.qr_in_seam()
            top = s_w.position_mm[2]
            heights = []
            for k in range(4):
                p = s_w.transform_points(np.array([[-5.0 * k, 0.0, 0.0]]))[0]
                heights.append(float(wall_height_mm(joint, p[0], p[1])))
            assert heights[0] == pytest.approx(top, abs=0.2)      # W1 lies on the plate
            drops = [top - h for h in heights]
            assert max(drops[1:3]) > 2.0                           # the paper's threshold


def test_explicit_qr_error_in_the_file_is_used():
    data = paper_data()
    data['joints'][0]['qr'].update(offset_x_mm=1.0, offset_y_mm=-2.0, angle_deg=2.5)
    scene = scene_from_dict(data)
    j = scene.joints[0]
    delta = j.ideal_qr_in_seam().inverse() @ j.qr_in_seam()
    np.testing.assert_allclose(delta.position_mm, [1.0, -2.0, 0.0], atol=1e-9)
    assert delta.to_kuka()[3] == pytest.approx(2.5)


@pytest.mark.parametrize('path, value, needle', [
    (('joints', 0, 'groove', 'thickness_mm'), 25.0, 'joints[0].groove.thickness_mm=25.0'),
    (('joints', 1, 'groove', 'groove_angle_deg'), 130.0, 'joints[1].groove.groove_angle_deg'),
    (('joints', 2, 'groove', 'root_gap_mm'), -0.5, 'joints[2].groove.root_gap_mm'),
    (('joints', 0, 'groove', 'root_face_mm'), 'two', 'joints[0].groove.root_face_mm'),
    (('joints', 0, 'pose', 'b_deg'), 15.0, 'tilt'),
    (('joints', 0, 'plate_width_mm'), 40.0, 'joints[0].plate_width_mm'),
    (('scene', 'qr_max_offset_mm'), 50.0, 'scene.qr_max_offset_mm'),
])
def test_out_of_range_values_name_the_field(path, value, needle):
    data = paper_data()
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert needle in str(info.value)


def test_missing_and_unknown_fields_are_named():
    data = paper_data()
    del data['joints'][1]['groove']['root_face_mm']
    with pytest.raises(SceneError, match=r'joints\[1\]\.groove\.root_face_mm: missing'):
        scene_from_dict(data)
    data = paper_data()
    data['joints'][0]['groove']['thicknes_mm'] = 10.0
    with pytest.raises(SceneError, match=r"unknown field\(s\) \['thicknes_mm'\]"):
        scene_from_dict(data)


def test_overlapping_joints_are_refused(tmp_path):
    data = paper_data()
    data['joints'][1]['pose'].update(x_mm=340.0, y_mm=-100.0)
    path = tmp_path / 'overlap.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SceneError, match=r'joints\[0\] \(joint_1\) and joints\[1\] \(joint_2\) '
                                         r'overlap'):
        load_scene(path)


def test_unreadable_yaml_missing_file_and_out_of_reach(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('joints: [ {sequence: 1\n')
    with pytest.raises(SceneError, match='not valid YAML'):
        load_scene(bad)
    with pytest.raises(SceneError, match='cannot read scene file'):
        load_scene(tmp_path / 'missing.yaml')
    data = paper_data()
    data['joints'][0]['pose']['x_mm'] = 900.0
    with pytest.raises(SceneError, match=r'joints\[0\]\.pose: seam end .* beyond the reach'):
        scene_from_dict(data)


def test_random_scenes_are_valid_reproducible_and_within_ten_degrees():
    for seed in range(15):
        a = random_scene(seed, n_joints=2, taper=True, misalignment=True)
        b = random_scene(seed, n_joints=2, taper=True, misalignment=True)
        assert [j.seam_pose.to_kuka() for j in a.joints] == \
            [j.seam_pose.to_kuka() for j in b.joints]
        for j in a.joints:
            assert max(abs(v) for v in j.seam_pose.to_kuka()[3:]) <= 10.0 + 1e-9
            g = j.groove
            assert 8.0 <= g.thickness_mm <= 20.0 and 60.0 <= g.groove_angle_deg <= 120.0
            assert abs(g.misalignment_mm) <= 1.0


def test_ground_truth_is_json_ready_and_matches_the_joints():
    import json
    scene = load_scene(PAPER)
    truth = json.loads(json.dumps(scene.ground_truth()))
    assert [j['sequence'] for j in truth['joints']] == [1, 2, 3]
    j = truth['joints'][0]
    np.testing.assert_allclose(j['qr']['corners_mm'], scene.joints[0].qr_corners_base_mm())
    pose = Pose(np.array(j['seam_pose_position_mm']), np.array(j['seam_pose_quaternion_xyzw']))
    assert pose.translation_error_mm(scene.joints[0].seam_pose) < 1e-9
    assert j['groove']['area_mm2'] == pytest.approx(scene.joints[0].groove.area_mm2())
    assert math.isclose(j['seam_end_mm'][1] - j['seam_start_mm'][1], 300.0, rel_tol=0.01)


def test_cli_validates_a_scene_and_reports_a_bad_one(tmp_path, capsys):
    import argparse
    from weld_sim.cli import register
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(['sim-scene', str(PAPER)])
    assert args.func(args) == 0
    assert 'joint_3' in capsys.readouterr().out
    bad = tmp_path / 'bad.yaml'
    data = paper_data()
    data['joints'][2]['groove']['length_mm'] = 600.0
    bad.write_text(yaml.safe_dump(data))
    args = parser.parse_args(['sim-scene', str(bad)])
    assert args.func(args) == 2
    assert 'joints[2].groove.length_mm=600.0' in capsys.readouterr().err
