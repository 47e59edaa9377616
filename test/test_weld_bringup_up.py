"""weld up: the graph description's validation, and a supervised graph of real processes."""

import io
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT, child_env
from weld_bringup.cli import package_nodes
from weld_bringup.graph import (GraphError, apply_overrides, load_graph, node_arguments,
                                parse_override)
from weld_bringup.supervisor import Supervisor, SupervisorError

WELD = [sys.executable, '-m', 'weld_bringup.cli']


def _graph(tmp_path, text, name='g.yaml'):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


TWO_TALKERS = """
    graph: two
    parameters: {{rate_hz: 20.0}}
    ready: {{topics: [/a/chatter, /b/chatter]}}
    nodes:
      - name: talker_a
        executable: talker
        remappings: {{chatter: /a/chatter}}
        parameter_files: [{params}]
        parameters: {{text: inline wins}}
        required: {required}
      - name: talker_b
        executable: talker
        remappings: {{chatter: /b/chatter}}
        restart: {restart}
        restart_delay_s: 0.2
"""


def _params_file(tmp_path):
    path = tmp_path / 'talker_a.yaml'
    path.write_text('talker_a:\n  ros__parameters:\n    text: from the file\n    rate_hz: 25.0\n')
    return path


# --- validation ----------------------------------------------------------------------

@pytest.mark.parametrize('text, message', [
    ('nodes:\n  - {name: a, executable: no_such_node}\n',
     r"nodes\[0\]\.executable: unknown executable 'no_such_node' \(known: .*talker"),
    ('nodes:\n  - {name: a, executable: talker, parameter_files: [missing.yaml]}\n',
     r'nodes\[0\] \(a\)\.parameter_files\[0\]: parameter file .*missing\.yaml does not exist'),
    ('nodes:\n  - {name: a, executable: talker\n', r'not valid YAML at line \d+'),
    ('nodes:\n  - {name: a}\n', r'nodes\[0\]\.executable: missing'),
    ('nodes:\n  - {name: a, executable: talker, paramters: {}}\n',
     r"nodes\[0\]: unknown field\(s\) paramters"),
    ('nodes:\n  - {name: a, executable: talker}\n  - {name: a, executable: talker}\n',
     r'node name /a is used twice'),
    ('nodes:\n  - {name: a, executable: talker, parameters: {rate_hz: {x: 1}}}\n',
     r'nodes\[0\] \(a\)\.parameters\.rate_hz: nested mappings'),
    ('nodes:\n  - {name: a, executable: talker, parameters: {p: [1, two]}}\n',
     r'parameters\.p: a list parameter must hold values of one type'),
    ('nodes:\n  - {name: a, executable: talker, required: true, restart: true}\n',
     r'both required and restarted'),
    ('nodes:\n  - {name: 9a, executable: talker}\n', r"nodes\[0\]\.name: '9a' is not a valid"),
    ('nodes: []\n', r'nodes: expected a non-empty list'),
    ('graph: x\nnode: []\n', r"unknown field\(s\) node"),
    ('nodes:\n  - {name: a, executable: talker, parameters: {f: $(env WELD_NO_SUCH_VAR)}}\n',
     r"environment variable 'WELD_NO_SUCH_VAR' is not set"),
])
def test_invalid_graphs_name_the_field(tmp_path, text, message):
    path = _graph(tmp_path, text)
    with pytest.raises(GraphError, match=message):
        load_graph(path, executables=package_nodes())


def test_missing_graph_and_cli_errors(tmp_path):
    with pytest.raises(GraphError, match='does not exist'):
        load_graph(tmp_path / 'nope.yaml')
    bad = _graph(tmp_path, 'nodes:\n  - {name: a, executable: nosuch}\n')
    result = subprocess.run([*WELD, 'up', str(bad)], env=child_env(), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown executable 'nosuch'" in result.stderr and 'Traceback' not in result.stderr
    result = subprocess.run([*WELD, 'up', 'no_such_graph'], env=child_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and 'available:' in result.stderr and 'sim' in result.stderr


def test_shipped_graphs_are_valid_and_start_real_nodes():
    known = package_nodes()
    for name in ('sim', 'cell'):
        graph = load_graph(REPO_ROOT / 'config' / 'graphs' / f'{name}.yaml', executables=known)
        assert graph.name == name and graph.nodes
        for spec in graph.nodes:
            module = known[spec.executable].partition(':')[0]
            assert (REPO_ROOT / (module.replace('.', '/') + '.py')).is_file(), spec.executable
    sim = load_graph(REPO_ROOT / 'config' / 'graphs' / 'sim.yaml', executables=known)
    cell = sim.node('sim_cell')
    assert sim.node_parameters('sim_cell')['use_sim_time'] is False
    assert sim.node_parameters('laser_profiler')['use_sim_time'] is True  # the graph's value
    assert cell.parameters['fast_mode'] is True and cell.required
    # one simulated cell: the devices are parameters of sim_cell, not nodes of their own
    assert [n.executable for n in sim.nodes].count('sim_cell') == 1
    assert cell.parameters['profiler.transfer_on_start'] is False
    # an override splits node and parameter at the first dot: a dotted parameter name works
    assert parse_override('sim_cell.profiler.rate_hz:=20.0') == \
        ('sim_cell', 'profiler.rate_hz', 20.0)
    changed = apply_overrides(sim, {'sim_cell.profiler.rate_hz': 20.0,
                                    'sim_cell.camera.camera_info_file': '/x/camera_info.yaml'})
    assert changed.node('sim_cell').parameters['profiler.rate_hz'] == 20.0
    assert changed.node('sim_cell').parameters['camera.camera_info_file'] == \
        '/x/camera_info.yaml'
    assert 'profiler.rate_hz' not in changed.parameters
    assert Path(sim.parameters['scene_file']).is_file()


def test_overrides_and_arguments(tmp_path):
    graph = load_graph(_graph(tmp_path, TWO_TALKERS.format(params=_params_file(tmp_path),
                                                          required='true', restart='false')),
                       executables=package_nodes())
    assert parse_override('talker_a.rate_hz:=5.5') == ('talker_a', 'rate_hz', 5.5)
    assert parse_override('use_sim_time:=true') == (None, 'use_sim_time', True)
    with pytest.raises(GraphError, match='expected'):
        parse_override('rate_hz=5')
    changed = apply_overrides(graph, {'talker_b.text': 'b!', 'use_sim_time': False},
                              skip=['talker_a'])
    assert [n.name for n in changed.nodes] == ['talker_b']
    assert changed.node_parameters('talker_b') == {'rate_hz': 20.0, 'use_sim_time': False,
                                                   'text': 'b!'}
    with pytest.raises(GraphError, match="no node 'nobody'"):
        apply_overrides(graph, {'nobody.x': 1})
    with pytest.raises(GraphError, match="cannot skip 'nobody'"):
        apply_overrides(graph, skip=['nobody'])
    args = node_arguments(graph, graph.node('talker_a'), tmp_path / 'params')
    # graph-wide -p, then the node's files, then its inline file, then remappings
    assert args[:3] == ['--ros-args', '-r', '__node:=talker_a']
    files = [args[i + 1] for i, a in enumerate(args) if a == '--params-file']
    assert files[0].endswith('talker_a.yaml') and files[1].endswith('talker_a.params.yaml')
    assert args.index('rate_hz:=20.0') < args.index('--params-file')
    assert args[-2:] == ['-r', 'chatter:=/a/chatter']


# --- a supervised graph --------------------------------------------------------------

def _wait(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
def test_two_talkers_up_one_killed_is_reported_and_stop_is_clean(tmp_path):
    path = _graph(tmp_path, TWO_TALKERS.format(params=_params_file(tmp_path), required='false',
                                               restart='false'))
    out = io.StringIO()
    supervisor = Supervisor(path, log_dir=tmp_path / 'logs', output=out, env=child_env())
    with supervisor:
        supervisor.wait_until_ready(timeout_s=30)
        pids = supervisor.pids
        assert set(pids) == {'talker_a', 'talker_b'}
        echo = subprocess.run([*WELD, 'topic', 'echo', '/a/chatter', '--once'], env=child_env(),
                              capture_output=True, text=True, timeout=60)
        assert "data: 'inline wins" in echo.stdout, echo.stdout + echo.stderr
        os.kill(pids['talker_b'], signal.SIGKILL)
        assert _wait(lambda: bool(supervisor.poll() or supervisor.events), 10)
        event = supervisor.events[0]
        assert event.name == 'talker_b' and event.returncode == -signal.SIGKILL
        assert event.action == 'none' and supervisor.failed is None
        assert 'node talker_b exited with signal SIGKILL' in event.describe()
        assert supervisor.running() == ['talker_a']
        codes = supervisor.stop()
    assert codes['talker_a'] == 0            # SIGINT: rclpy's clean shutdown, exit 0
    assert not _alive(pids['talker_a'])
    text = out.getvalue()
    assert '[talker_a]' in text and '[weld up] started talker_b' in text
    # inline parameters beat the node's file, the file beats the graph-wide ones
    log = (tmp_path / 'logs' / 'talker_a.log').read_text()
    assert 'publishing /chatter at 25 Hz' in log


@pytest.mark.slow
def test_crash_report_has_stderr_and_required_node_stops_graph(tmp_path):
    path = _graph(tmp_path, """
        nodes:
          - {name: steady, executable: talker}
          - {name: broken, executable: talker, required: true, parameters: {rate_hz: 0.0}}
        """)
    supervisor = Supervisor(path, log_dir=tmp_path / 'logs', output=None, env=child_env())
    with supervisor:
        try:
            supervisor.wait_until_ready(timeout_s=40)
            # the broken node is in the ROS graph between its creation and its parameter
            # check, so "ready" can be seen then (1 run in 4 here): its death follows
            assert _wait(lambda: bool(supervisor.poll()) or supervisor.failed is not None, 20)
        except SupervisorError as exc:
            assert 'node broken died' in str(exc)
        event = supervisor.failed
        assert event.name == 'broken' and event.returncode != 0 and event.action == 'stop-graph'
        assert any('rate_hz' in line for line in event.stderr_tail), event.stderr_tail
    assert supervisor.running() == []


@pytest.mark.slow
def test_optional_node_is_restarted(tmp_path):
    path = _graph(tmp_path, TWO_TALKERS.format(params=_params_file(tmp_path), required='true',
                                               restart='true'))
    supervisor = Supervisor(path, log_dir=tmp_path / 'logs', output=None, env=child_env())
    with supervisor:
        supervisor.wait_until_ready(timeout_s=30)
        first = supervisor.pids['talker_b']
        os.kill(first, signal.SIGKILL)
        assert _wait(lambda: (supervisor.poll() or True) and
                     supervisor.pids.get('talker_b', first) != first, 15)
        assert supervisor.events[0].action == 'restart'
        supervisor.wait_until_ready(timeout_s=30)   # it is back in the graph
    assert supervisor.running() == []


@pytest.mark.slow
def test_weld_up_ctrl_c_stops_every_node(tmp_path):
    path = _graph(tmp_path, TWO_TALKERS.format(params=_params_file(tmp_path), required='true',
                                               restart='false'))
    process = subprocess.Popen([*WELD, 'up', str(path), '--log-dir', str(tmp_path / 'logs'),
                                '--ready-timeout', '40'], env=child_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in process.stdout:
            lines.append(line)
            if 'graph two is up' in line:
                break
        pids = [int(p) for p in re.findall(r'started \w+ \(talker, pid (\d+)\)', ''.join(lines))]
        assert len(pids) == 2, ''.join(lines)
        process.send_signal(signal.SIGINT)        # what Ctrl-C sends
        rest, _ = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, ''.join(lines) + rest
    assert 'stopped: talker_b (0), talker_a (0)' in rest
    assert not any(_alive(pid) for pid in pids)
