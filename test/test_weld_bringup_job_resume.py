"""An arc that drops mid-pass ends the pass safely, and a resume of that joint completes it.

The simulated cell's whole graph (config/graphs/sim.yaml, every node in its own
process) welds the short joint. While its second pass welds, the test puts the
arc out (``/sim/drop_arc``, an injected fault; the arc-on output stays on):
the bridge's RSI loop sees the arc-established input drop, stops the path on a
ramp with the arc off, the sequencer retracts and the job ends with the joint
failed after one pass. A resume (RunJob ``resume``) finishes the interrupted
pass from a little back of where it stopped, re-scans the joint's fill,
re-plans what is left and welds it: the joint is then full (the simulation's
truth).
"""

import json
import re
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String
from std_srvs.srv import Trigger

from conftest import child_env, wait_for
from weld_bringup.demo import CONFIG_DIR, free_udp_port
from weld_bringup.job_client import start_job
from weld_bringup.supervisor import Supervisor
from weld_core.qos import LATCHED_QOS, RECORD_QOS, STATE_QOS
from weld_interfaces.action import RunJob
from weld_interfaces.msg import JobStatus, JointResult, WelderState

pytestmark = [pytest.mark.slow, pytest.mark.timeout(2400)]


class Watch:
    """The job's status, joint records, the welder's state and the ground truth."""

    def __init__(self, node) -> None:
        self.status: JobStatus | None = None
        self.records: list[JointResult] = []
        self.welder: WelderState | None = None
        self.truth: dict | None = None
        node.create_subscription(JobStatus, '/job/status', self._set('status'), STATE_QOS)
        node.create_subscription(JointResult, '/job/joint_results', self.records.append,
                                 RECORD_QOS)
        node.create_subscription(WelderState, '/welder/state', self._set('welder'), STATE_QOS)
        node.create_subscription(String, '/sim/ground_truth',
                                 lambda m: setattr(self, 'truth', json.loads(m.data)),
                                 LATCHED_QOS)

    def _set(self, name):
        return lambda msg: setattr(self, name, msg)


def test_an_arc_dropped_mid_pass_stops_the_pass_and_a_resume_completes_the_joint(tmp_path):
    port = free_udp_port()
    overrides = {'scene_file': str(CONFIG_DIR / 'scenes' / 'short_joint.yaml'),
                 'rsi_bridge.port': port, 'sim_cell.pc_port': port,
                 'sequencer.capture_poses': [361.0, 149.0, 10.0, 0.0, 89.0, 0.0],
                 'sequencer.max_joint_length_mm': 220.0,
                 'sequencer.inspection_back_mm': 80.0}
    supervisor = Supervisor(CONFIG_DIR / 'graphs' / 'sim.yaml', overrides=overrides,
                            log_dir=tmp_path / 'logs', output=None, env=child_env())
    lines: list[str] = []
    with supervisor:
        supervisor.wait_until_ready(timeout_s=240)
        context = rclpy.context.Context()
        rclpy.init(context=context)
        executor = SingleThreadedExecutor(context=context)
        try:
            node = rclpy.create_node('resume_test', context=context)
            executor.add_node(node)
            threading.Thread(target=executor.spin, daemon=True).start()
            watch = Watch(node)
            drop = node.create_client(Trigger, '/sim/drop_arc')
            assert drop.wait_for_service(timeout_sec=30.0)

            job = start_job(node, RunJob.Goal(), lines.append)
            assert job is not None
            # the second pass burns: put its arc out
            assert wait_for(lambda: job.done.is_set() or (
                watch.status is not None and watch.status.state == 'WELDING'
                and watch.status.pass_index == 2 and watch.welder is not None
                and watch.welder.arc_on), 900.0), '\n'.join(lines[-20:])
            assert not job.done.is_set(), job.result
            time.sleep(1.0)
            future = drop.call_async(Trigger.Request())
            assert wait_for(future.done, 30.0)
            assert future.result().success, future.result().message
            assert job.done.wait(600.0), '\n'.join(lines[-20:])
            assert not job.result.success
            record = watch.records[-1]
            assert not record.success and record.passes_completed == 1
            assert 'arc lost after' in record.message and 'motion stopped, arc off' in \
                record.message, record.message
            assert wait_for(lambda: not watch.welder.arc_on, 10.0)
            planned_before = record.passes_planned

            # the resume, as the operator runs it: the interrupted pass finished, the
            # joint's fill re-scanned, the rest re-planned and welded
            run = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', 'job', 'run',
                                  '--resume'], env=child_env(), capture_output=True, text=True,
                                 timeout=1500)
            lines = run.stdout.splitlines()
            assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
            assert lines[-1].startswith('weld job run: 1 joint(s) welded'), lines[-1]
            assert any('resuming after 1 pass(es)' in line for line in lines)
            record = watch.records[-1]
            assert record.success and record.passes_completed == record.passes_planned > 1
            print(f'{planned_before} passes planned before the fault, '
                  f'{record.passes_planned} after the resume')
            # the interrupted pass was finished first, from a little back of where it stopped
            restart = [line for line in lines if 'pass 2 from' in line]
            assert restart, '\n'.join(lines[-20:])
            from_mm, stopped_mm = (float(v) for v in re.findall(r'(\d+) mm', restart[0])[:2])
            assert abs(from_mm - max(0.0, stopped_mm - 10.0)) <= 1.0      # printed to 1 mm
            # the joint is full where it was welded (the simulation's truth)
            assert wait_for(lambda: watch.truth is not None and
                            watch.truth['fill'][0]['fill_fraction_welded_median'] >= 1.0, 30.0), \
                watch.truth and watch.truth['fill'][0]
            # and a second resume has nothing to go on with
            again = start_job(node, RunJob.Goal(resume=True), lines.append)
            assert again.done.wait(120.0)
            assert not again.result.success
            assert 'nothing to resume' in again.result.message, again.result.message
        finally:
            executor.shutdown()
            rclpy.try_shutdown(context=context)
