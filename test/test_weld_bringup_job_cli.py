"""``weld job run`` without a graph: a clear error naming what is missing, nothing sent."""

import subprocess
import sys

from conftest import child_env


def test_job_run_without_a_sequencer_says_so():
    run = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', 'job', 'run',
                          '--server-timeout', '1'], env=child_env(), capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2, run.stdout + run.stderr
    assert 'no sequencer serves /sequencer/run_job' in run.stdout
    assert 'terminate called' not in run.stderr


def test_job_run_with_a_missing_procedure_file_is_refused():
    run = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', 'job', 'run', '--wps',
                          '/nonexistent/wps.yaml'], env=child_env(), capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2
    assert 'procedure file /nonexistent/wps.yaml does not exist' in run.stdout
