"""A job killed with SIGKILL mid-job leaves a readable bag, and no orphaned node."""

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from rosbags.rosbag2 import Reader

from conftest import child_env
from weld_bringup.bag import bag_info
from weld_bringup.demo import CONFIG_DIR

pytestmark = pytest.mark.slow


def _graph_pids(run_dir):
    """PIDs of node processes started for this run (their command names its params folder)."""
    out = subprocess.run(['pgrep', '-f', str(run_dir / 'logs' / 'params')], capture_output=True,
                         text=True)
    return [int(p) for p in out.stdout.split()]


def test_sigkill_mid_job_leaves_a_readable_bag(tmp_path):
    runs = tmp_path / 'runs'
    demo = subprocess.Popen(
        [sys.executable, '-m', 'weld_bringup.cli', 'demo', '--runs-dir', str(runs),
         '--scene', str(CONFIG_DIR / 'scenes' / 'short_joint.yaml'),
         '-p', 'sequencer.capture_poses:=[361.0, 149.0, 10.0, 0.0, 89.0, 0.0]',
         '-p', 'sequencer.max_joint_length_mm:=220.0',
         '-p', 'sequencer.inspection_back_mm:=80.0'],
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = []
    try:
        deadline = time.monotonic() + 400
        for line in demo.stdout:
            seen.append(line)
            if 'TOUCH_SENSING' in line or time.monotonic() > deadline:
                break
        assert any('TOUCH_SENSING' in line for line in seen), ''.join(seen[-20:])
        # mid-job, once the bag has a finished file (a split, every 10 s): what rosbags
        # reads of a bag whose last file was cut
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not any(
                (yaml.safe_load(path.read_text()) or {}).get('rosbag2_bagfile_information', {})
                .get('message_count', 0) > 0 for path in runs.glob('*/bag/metadata.yaml')):
            time.sleep(0.5)
        time.sleep(1.5)  # and at least one flush of the open file after this point
        demo.send_signal(signal.SIGKILL)
        demo.wait(timeout=10)
    finally:
        if demo.poll() is None:
            demo.kill()
    (run_dir,) = list(runs.iterdir())
    # the nodes follow their supervisor (SIGINT on its death) and exit
    deadline = time.monotonic() + 40
    while _graph_pids(run_dir) and time.monotonic() < deadline:
        time.sleep(0.5)
    leftover = _graph_pids(run_dir)
    for pid in leftover:
        os.kill(pid, signal.SIGKILL)
    assert not leftover, f'orphaned node processes: {leftover}'

    bag = run_dir / 'bag'
    info = bag_info(bag)
    assert info.state != 'closed'
    assert info.message_count > 0 and '/job/status' in {t.name for t in info.topics}
    result = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', 'bag', 'info', str(bag)],
                            env=child_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    with Reader(bag) as reader:  # rosbags reads the finished files as they are
        assert reader.message_count > 0
        assert '/job/status' in {c.topic for c in reader.connections}
