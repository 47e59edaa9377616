"""The weld CLI: run a node in its own process, echo and hz from others, clear errors."""

import json
import subprocess
import sys
import time

import pytest

from weld_bringup.cli import build_parser, main, node_command, package_nodes, CliError
from weld_bringup.introspection import (IntrospectionError, RateMeter, import_message_type,
                                        message_to_yaml)
from conftest import child_env

WELD = [sys.executable, '-m', 'weld_bringup.cli']


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit):
        main(['--help'])
    text = capsys.readouterr().out
    for command in ('run', 'node', 'topic'):
        assert command in text
    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices
    assert {'run', 'node', 'topic'} <= set(choices)


def test_package_nodes_are_the_declared_console_scripts():
    nodes = package_nodes()
    assert {'talker', 'rsi_bridge', 'sim_cell', 'sequencer'} <= set(nodes)
    assert not {'sim_robot', 'sim_camera', 'sim_profiler', 'sim_welder'} & set(nodes)
    assert 'weld' not in nodes
    command = node_command('talker', ['--ros-args', '-p', 'rate_hz:=5.0'])
    assert command[0] == sys.executable and command[-3:] == ['--ros-args', '-p', 'rate_hz:=5.0']


def test_unknown_node_is_a_clear_error(capsys):
    with pytest.raises(CliError, match="unknown node 'no_such_node'.*talker"):
        node_command('no_such_node', [])
    assert main(['run', 'no_such_node']) == 2
    assert "unknown node 'no_such_node'" in capsys.readouterr().err


def test_import_message_type_and_errors():
    assert import_message_type('std_msgs/msg/String').__name__ == 'String'
    assert import_message_type('weld_interfaces/msg/RobotState').__name__ == 'RobotState'
    with pytest.raises(IntrospectionError, match='unknown type'):
        import_message_type('std_msgs/msg/NoSuchType')
    with pytest.raises(IntrospectionError, match='malformed'):
        import_message_type('String')


def test_message_to_yaml_shortens_long_sequences():
    from sensor_msgs.msg import PointCloud2
    from weld_interfaces.msg import JointLocationArray, JointLocation
    cloud = PointCloud2(width=3000)
    cloud.data = bytes(3000)
    text = message_to_yaml(cloud)
    assert 'width: 3000' in text and '# 3000 items' in text
    joints = JointLocationArray(joints=[JointLocation(sequence_number=2, name='J2')])
    text = message_to_yaml(joints)
    assert 'sequence_number: 2' in text and "name: 'J2'" in text


def test_rate_meter_statistics():
    meter = RateMeter(window=100)
    assert meter.statistics() is None
    for i in range(201):
        meter.add(i * 0.01)
    stats = meter.statistics()
    assert stats.window == 100
    assert stats.rate_hz == pytest.approx(100.0)
    assert stats.std_period_s == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
def test_run_echo_and_hz_across_processes():
    env = child_env()
    talker = subprocess.Popen([*WELD, 'run', 'talker', '--ros-args', '-p', 'rate_hz:=20.0'],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    try:
        echo = subprocess.run([*WELD, 'topic', 'echo', '/chatter', '--once', '--timeout', '20'],
                              env=env, capture_output=True, text=True, timeout=60)
        assert echo.returncode == 0, echo.stderr
        assert "data: 'weld cell alive" in echo.stdout
        hz = subprocess.run([*WELD, 'topic', 'hz', '/chatter', '--duration', '4', '--json',
                             '--timeout', '20'],
                            env=env, capture_output=True, text=True, timeout=60)
        assert hz.returncode == 0, hz.stderr
        figures = json.loads(hz.stdout.strip().splitlines()[-1])
        # Generous: this is a shared VM; the precise figure lives in bench/.
        assert figures['rate_hz'] == pytest.approx(20.0, rel=0.25)
        listing = subprocess.run([*WELD, 'topic', 'list', '--spin-time', '3'], env=env,
                                 capture_output=True, text=True, timeout=60)
        assert '/chatter [std_msgs/msg/String]' in listing.stdout
        nodes = subprocess.run([*WELD, 'node', 'list', '--spin-time', '3'], env=env,
                               capture_output=True, text=True, timeout=60)
        assert '/talker' in nodes.stdout.split()
    finally:
        talker.send_signal(2)
        try:
            out, _ = talker.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            talker.kill()
            out, _ = talker.communicate()
    assert 'Traceback' not in out
    assert talker.returncode == 0


@pytest.mark.slow
def test_unknown_topic_is_a_clear_error():
    result = subprocess.run([*WELD, 'topic', 'echo', '/no_such_topic', '--timeout', '1'],
                            env=child_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "topic '/no_such_topic' not found" in result.stderr
    assert 'Traceback' not in result.stderr
