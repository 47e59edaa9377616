"""The whole job end to end on the simulated cell (fast mode), checked against its ground truth.

One short, thin joint (config/scenes/short_joint.yaml) so that it takes minutes,
not an hour: every node in its own process, the real RSI UDP link, the bag,
the schedules, the report and the summary.
"""

import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from weld_bringup.bag import bag_info, read_bag
from weld_bringup.demo import CONFIG_DIR
from weld_scheduler.wps import load_procedure
from weld_sim.scene import load_scene

from conftest import run_demo_job

# the whole job runs in the first test's fixture: minutes, more on a loaded
# machine, where sim time waits for the simulated sensors (weld_sim.pacing)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


@pytest.fixture(scope='module')
def short_job(tmp_path_factory):
    return run_demo_job(tmp_path_factory.mktemp('runs'), 'short_joint.yaml',
                        (('sequencer.capture_poses', [361.0, 149.0, 10.0, 0.0, 89.0, 0.0]),
                         ('sequencer.max_joint_length_mm', 220.0),
                         ('sequencer.inspection_back_mm', 80.0)), 1500.0)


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
    # The job closed its loop: the re-scans after the first passes measured the
    # fill and the planner planned the rest again (one schedule per plan).
    plans = sum(1 for _ in read_bag(run_dir / 'bag', topics=['/planner/schedule']))
    assert plans >= 2, f'{plans} schedule(s): no re-plan after a re-scan'
    # The groove is full (the simulation's truth): no cross-section of the welded
    # stretch under-filled (the median section holds at least the open groove), and
    # the excess weld metal within ISO 5817 (imperfection 1.9, butt welds: level C
    # h <= 1 mm + 0.15 b, level B 1 mm + 0.1 b, at most 5 mm; b the weld width, here
    # the groove's top width, which is smaller). Level C, not B: on this thin joint
    # the paper's procedure cannot cap closer than its nominal beads (two cap beads
    # of 14.5 mm^2, no travel-speed trim inside its limits, over ~20 mm^2 left open):
    # 2.3 mm measured with every re-plan working, against the procedure's 1 mm.
    fill = joint['fill']
    reinforcement_mm = load_procedure(CONFIG_DIR / 'wps' / 'paper_table_3_8.yaml').reinforcement_mm
    weld_width_mm = load_scene(CONFIG_DIR / 'scenes' / 'short_joint.yaml').joint(1).groove \
        .top_width_mm()
    level_c_mm = min(1.0 + 0.15 * weld_width_mm, 5.0)
    excess_mm = fill['fill_height_mm'] - fill['thickness_mm']
    print(f"excess weld metal {excess_mm:.2f} mm (procedure's target {reinforcement_mm} mm, "
          f"level C limit {level_c_mm:.2f} mm), {plans} plans, "
          f"{fill['fill_fraction_welded']:.2f} of the groove where welded")
    assert fill['fill_fraction_welded'] >= 1.0
    assert 0.0 <= excess_mm <= level_c_mm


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


CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')
_DATA_IMAGE = re.compile(r'src="data:image/png;base64,[A-Za-z0-9+/=]+"')


def _screenshot(html: Path, png: Path, profile: Path) -> np.ndarray:
    """Render a page in headless Chromium (the probe's flags) and load the screenshot."""
    subprocess.run([CHROMIUM, '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                    '--no-first-run', '--disable-background-networking',
                    '--disable-component-update', '--disable-sync', '--hide-scrollbars',
                    f'--user-data-dir={profile}', '--window-size=1280,8000',
                    f'--screenshot={png}', html.as_uri()],
                   check=True, capture_output=True, timeout=240)
    image = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert image is not None, f'{png} is not a readable PNG'
    return image


@pytest.mark.skipif(CHROMIUM is None, reason='Debian chromium not installed (.ci/run installs it)')
def test_the_report_renders_its_plots_in_headless_chromium(short_job, tmp_path):
    _, run_dir, _ = short_job
    report = (run_dir / 'report.html').read_text()
    plots = len(_DATA_IMAGE.findall(report))
    assert plots >= 4
    # the same page with every plot's data removed: what is left is text and tables
    blank = tmp_path / 'blank.html'
    blank.write_text(_DATA_IMAGE.sub('src=""', report))
    shot = _screenshot(run_dir / 'report.html', tmp_path / 'report.png', tmp_path / 'profile')
    shot_blank = _screenshot(blank, tmp_path / 'blank.png', tmp_path / 'profile')
    # coloured pixels (plot lines, bead fills, markers): text and tables are grey
    saturation = cv2.cvtColor(shot, cv2.COLOR_BGR2HSV)[..., 1]
    saturation_blank = cv2.cvtColor(shot_blank, cv2.COLOR_BGR2HSV)[..., 1]
    coloured = int((saturation > 80).sum())
    coloured_blank = int((saturation_blank > 80).sum())
    ink = int((shot.min(axis=2) < 200).sum())
    ink_blank = int((shot_blank.min(axis=2) < 200).sum())
    print(f'{plots} plots: coloured pixels {coloured} (blank page {coloured_blank}), '
          f'ink {ink} (blank page {ink_blank})')
    # a broken-image icon is 16x16 px; a rendered plot has axes, labels and lines
    assert coloured - coloured_blank > 300 * plots
    assert ink - ink_blank > 5000 * plots
