"""The whole job end to end on the simulated cell (fast mode), checked against its ground truth.

One short, thin joint (config/scenes/short_joint.yaml) so that it takes minutes,
not an hour: every node in its own process, the real RSI UDP link, the bag,
the schedules, the report and the summary.
"""

import json
from pathlib import Path

import pytest
import yaml

from weld_bringup.bag import bag_info
from weld_bringup.demo import CONFIG_DIR, DemoOptions, run_job
from weld_scheduler.wps import load_procedure

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def short_job(tmp_path_factory):
    runs = tmp_path_factory.mktemp('runs')
    options = DemoOptions(
        scene_file=CONFIG_DIR / 'scenes' / 'short_joint.yaml', runs_dir=runs,
        job_timeout_s=1500.0,
        overrides=(('sequencer.capture_poses', [361.0, 149.0, 10.0, 0.0, 89.0, 0.0]),
                   ('sequencer.max_joint_length_mm', 220.0),
                   ('sequencer.inspection_back_mm', 80.0)))
    lines = []
    code, run_dir = run_job(options, say=lines.append)
    return code, run_dir, lines


def test_every_pass_welded_and_the_groove_filled(short_job):
    code, run_dir, lines = short_job
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert code == 0, '\n'.join(lines[-30:])
    assert summary['state'] == 'DONE'
    (joint,) = summary['joints']
    assert joint['success']
    assert joint['passes_completed'] == joint['passes_planned'] >= 3
    schedule = yaml.safe_load((run_dir / 'joint_1' / 'schedule.yaml').read_text())
    assert len(schedule['passes']) == joint['passes_planned']
    # The groove is full (the simulation's truth): more metal than the open
    # groove, and the fill at the seam middle stands at the top surface plus
    # the procedure's reinforcement, within 1 mm.
    fill = joint['fill']
    reinforcement_mm = load_procedure(CONFIG_DIR / 'wps' / 'paper_table_3_8.yaml').reinforcement_mm
    assert fill['deposited_area_mm2'] >= fill['groove_area_mm2']
    assert fill['fill_height_mm'] == pytest.approx(fill['thickness_mm'] + reinforcement_mm,
                                                   abs=1.0)


def test_measured_groove_close_to_the_truth(short_job):
    _, run_dir, _ = short_job
    summary = json.loads((run_dir / 'summary.json').read_text())
    errors = summary['joints'][0]['errors_vs_truth']['features']
    assert abs(errors['thickness_mm']['error']) < 0.3
    assert abs(errors['groove_angle_deg']['error']) < 1.0
    assert abs(errors['root_gap_mm']['error']) < 0.3
    assert abs(errors['root_face_mm']['error']) < 0.3


def test_no_rsi_timeout_and_a_readable_record(short_job):
    _, run_dir, _ = short_job
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['rsi']['rsi_stops'] == 0
    assert summary['rsi']['max_robot_delay'] < 100
    info = bag_info(run_dir / 'bag')
    assert info.state == 'closed'
    recorded = {topic.name for topic in info.topics}
    for topic in ('/job/status', '/job/joint_results', '/scancontrol_pointcloud',
                  '/rsi/state', '/planner/schedule', '/sim/ground_truth'):
        assert topic in recorded, topic
    report = (run_dir / 'report.html').read_text()
    assert report.count('data:image/png;base64,') >= 4
    assert 'http://' not in report and 'https://' not in report  # works offline
