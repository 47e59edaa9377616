"""The main job: bring up a cell, run the whole welding job, and write its record and report.

``weld demo`` runs it on the simulated cell with the reference paper's three
joints in fast mode. It writes ``runs/<stamp>/``:

* ``bag/``: the rosbag2 MCAP bag of every topic (crash-safe: readable after a kill);
* ``joint_<n>/schedule.csv`` and ``schedule.yaml``: each joint's schedule;
* ``report.html``: one offline page with every plot;
* ``summary.json``: the figures of the job (also printed at the end);
* ``logs/``: one log per node.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from weld_core.errors import WeldError

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO_ROOT / 'config'


class DemoError(WeldError):
    """The job could not be run (the graph did not come up, the job was refused)."""


@dataclass(frozen=True)
class DemoOptions:
    """What ``weld demo`` runs.

    Attributes:
        graph: Graph description (YAML path).
        scene_file: Scene of the simulated cell.
        runs_dir: Folder where ``<stamp>/`` is created.
        procedure_file: WPS YAML.
        first_joint: Sequence number to start from (0: the first).
        ready_timeout_s: Wall time allowed for the graph to come up, s.
        job_timeout_s: Wall time allowed for the whole job, s (a safety net: every
            step has its own timeout; three hours, as the paper's three joints
            take about 26 min on the 2-core VM, bench/RESULTS.md).
        overrides: Extra parameter overrides (``node.param`` or ``param``).
        echo_nodes: Print the nodes' output too (else it goes to logs/ only).
    """

    graph: Path = CONFIG_DIR / 'graphs' / 'sim.yaml'
    scene_file: Path = CONFIG_DIR / 'scenes' / 'paper_three_joints.yaml'
    runs_dir: Path = Path('runs')
    procedure_file: Path = CONFIG_DIR / 'wps' / 'paper_table_3_8.yaml'
    first_joint: int = 0
    ready_timeout_s: float = 180.0
    job_timeout_s: float = 10800.0
    overrides: tuple[tuple[str, object], ...] = ()
    echo_nodes: bool = False


def new_run_dir(runs_dir: Path) -> Path:
    """Create ``runs_dir/<UTC stamp>`` (with a suffix if taken) and return it."""
    stamp = time.strftime('%Y%m%d-%H%M%S', time.gmtime())
    runs_dir.mkdir(parents=True, exist_ok=True)
    for suffix in [''] + [f'-{i}' for i in range(1, 100)]:
        path = runs_dir / f'{stamp}{suffix}'
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise DemoError(f'cannot create a run folder under {runs_dir}')


def free_udp_port() -> int:
    """A UDP port on the loopback that nothing holds right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def run_job(options: DemoOptions, say=print) -> tuple[int, Path]:
    """Bring up the graph, run the job, record it, and write schedules, report and summary.

    Args:
        options: What to run.
        say: Progress output (a print-like callable).

    Returns:
        (exit code: 0 when every joint was welded, 1 otherwise; the run folder).

    Raises:
        DemoError: The graph did not come up or the job could not start.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from weld_bringup.job_client import start_job
    from weld_bringup.recorder import BagRecorder
    from weld_bringup.supervisor import Supervisor, SupervisorError
    from weld_interfaces.action import RunJob

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    run_dir = new_run_dir(options.runs_dir)
    say(f'weld demo: run folder {run_dir}')
    graph_log = open(run_dir / 'graph.log', 'w', encoding='utf-8')
    rsi_port = free_udp_port()
    overrides = {'scene_file': str(options.scene_file),
                 # a port of its own, so that a second cell on this machine cannot clash
                 'rsi_bridge.port': rsi_port, 'sim_cell.pc_port': rsi_port,
                 'sequencer.procedure_file': str(options.procedure_file),
                 'multipass_planner.procedure_file': str(options.procedure_file)}
    overrides.update(dict(options.overrides))
    supervisor = Supervisor(options.graph, overrides=overrides, log_dir=run_dir / 'logs',
                            output=sys.stdout if options.echo_nodes else graph_log)
    started = time.monotonic()
    context = None
    recorder = None
    executor = None
    spin_thread = None
    outcome = {'result': None, 'error': None}
    try:
        say(f'weld demo: bringing up {supervisor.graph.name} '
            f'({len(supervisor.graph.nodes)} nodes, each in its own process)')
        supervisor.start()
        try:
            supervisor.wait_until_ready(timeout_s=options.ready_timeout_s)
        except SupervisorError as error:
            raise DemoError(str(error)) from None
        say(f'weld demo: graph up after {time.monotonic() - started:.1f} s')

        context = rclpy.context.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('weld_demo', context=context,
                                 parameter_overrides=[Parameter('use_sim_time', value=True)])
        # the recorder takes every topic of the cell (~100 messages a second of sim time):
        # single-threaded, as rclpy's multi-threaded executor costs twice the CPU per
        # message (bench/RESULTS.md) and every callback here is short
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin_thread = threading.Thread(target=executor.spin, daemon=True)
        spin_thread.start()
        recorder = BagRecorder(node, run_dir / 'bag')
        recorder.start()
        time.sleep(1.0)  # let the recorder subscribe to the latched topics first
        job = start_job(node, RunJob.Goal(first_joint=options.first_joint,
                                          procedure_file=str(options.procedure_file)), say)
        if job is None:
            raise DemoError('the sequencer does not serve /sequencer/run_job')
        deadline = time.monotonic() + options.job_timeout_s
        while not job.done.wait(0.5):
            for event in supervisor.poll():
                say(f'weld demo: {event.describe()}')
            if supervisor.failed is not None:
                outcome['error'] = f'node {supervisor.failed.name} died during the job'
                break
            if time.monotonic() > deadline:
                outcome['error'] = f'the job did not end within {options.job_timeout_s:.0f} s'
                break
        outcome['error'] = outcome['error'] or job.error
        if outcome['error'] is not None:
            say(f'weld demo: {outcome["error"]}')
            if supervisor.failed is None or supervisor.failed.name != 'sequencer':
                job.cancel(lambda text: say(f'weld demo: {text}'))
        else:
            _wait_for_final_status(recorder)
        outcome['result'] = job.result
        time.sleep(1.0)  # the last joint records travel on their own topic
    except KeyboardInterrupt:
        outcome['error'] = 'interrupted'
        say('weld demo: interrupted; stopping the cell')
    finally:
        if recorder is not None:
            info = recorder.stop()
            say(f'weld demo: recorded {info.message_count} messages on '
                f'{len(info.topics)} topics')
        if executor is not None:
            executor.shutdown()
        if context is not None:
            rclpy.try_shutdown(context=context)
        supervisor.stop()
        graph_log.close()
    wall_time_s = time.monotonic() - started
    result = outcome['result']
    if result is not None:
        say(f'weld demo: job ended: {result.message}')
    code = write_outputs(run_dir, options, wall_time_s, say)
    ok = result is not None and result.success and code == 0
    return (0 if ok else 1), run_dir


def _wait_for_final_status(recorder, timeout_s: float = 60.0) -> bool:
    """Wait until the bag holds a JobStatus in an end state (a loaded machine delays it)."""
    from rclpy.serialization import deserialize_message
    from weld_bringup.job import JobState
    from weld_interfaces.msg import JobStatus

    final = {JobState.DONE.value, JobState.FAULT.value, JobState.ABORTED.value}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        data = recorder.last_message('/job/status')
        if data is not None and deserialize_message(data, JobStatus).state in final:
            return True
        time.sleep(0.1)
    return False


def write_outputs(run_dir: Path, options: DemoOptions, wall_time_s: float | None,
                  say=print) -> int:
    """Schedules, report and summary of a run folder, from its bag.

    Returns:
        0 when they were written, 1 when the bag holds no job record.
    """
    from weld_bringup.job_record import read_job_record
    from weld_bringup.record import JobRecordError
    from weld_bringup.report import render_html, summary
    from weld_scheduler.planner import plan_schedule
    from weld_scheduler.schedule_io import write_atomic, write_schedule_files
    from weld_scheduler.wps import load_procedure

    try:
        record = read_job_record(run_dir / 'bag')
    except JobRecordError as error:
        say(f'weld demo: no report: {error}')
        return 1
    procedure = load_procedure(options.procedure_file)
    schedules = {}
    for joint in record.joints:
        groove = joint.measured_groove()
        if groove is None:
            continue
        try:
            schedule = plan_schedule(groove, procedure)
        except WeldError as error:
            say(f'weld demo: joint {joint.sequence}: no schedule drawn: {error}')
            continue
        schedules[joint.sequence] = schedule
        write_schedule_files(schedule, run_dir / f'joint_{joint.sequence}')
    facts = summary(record, wall_time_s)
    facts['run_dir'] = str(run_dir)
    for entry in facts['joints']:
        schedule = schedules.get(entry['sequence'])
        entry['schedule_passes_rederived'] = None if schedule is None else len(schedule.passes)
    write_atomic(run_dir / 'summary.json', json.dumps(facts, indent=2, default=float))
    write_atomic(run_dir / 'report.html', render_html(record, schedules, wall_time_s))
    say(format_summary(facts))
    say(f'weld demo: report {run_dir / "report.html"}')
    return 0


def format_summary(facts: dict) -> str:
    """The summary as a few lines of text."""
    lines = [f'job {facts["state"]}: {facts["message"]}',
             f'sim time {facts["sim_time_s"]:.0f} s'
             + (f', wall {facts["wall_time_s"]:.0f} s (x{facts["sim_over_wall"]:.1f})'
                if facts.get('wall_time_s') else '')]
    for joint in facts['joints']:
        errors = joint['errors_vs_truth'].get('features', {})
        # 'root_gap_mm' -> 'root gap mm': the unit stays, two 'root' features stay apart
        text = ', '.join(f'{key.replace("_", " ")} {value["error"]:+.3f}'
                         for key, value in errors.items())
        fill = joint.get('fill')
        fill_text = (f'; fill {100 * fill["fill_fraction"]:.0f} % of the groove '
                     f'({100 * (fill.get("fill_fraction_welded") or 0.0):.0f} % where welded, '
                     f'{fill.get("welded_length_mm") or 0.0:.0f} of '
                     f'{fill.get("joint_length_mm") or 0.0:.0f} mm welded)' if fill else '')
        lines.append(f'  joint {joint["sequence"]}: {"welded" if joint["success"] else "FAILED"}'
                     f', {joint["passes_completed"]}/{joint["passes_planned"]} passes'
                     f'{fill_text}; feature errors vs truth: {text or "n/a"}')
    if facts.get('rsi'):
        rsi = facts['rsi']
        lines.append(f'  RSI: max Delay {rsi["max_robot_delay"]}, {rsi["late_replies"]} late '
                     f'replies, {rsi["rsi_stops"]} RSI stops, {rsi["link_gaps"]} packet gaps')
    return '\n'.join(lines)
