"""weld doctor on a live supervised graph: passes when all is up, names what is missing when not.

The graph: the simulated cell (its controller) and the RSI bridge over real
UDP in fast mode (graph time from sim_cell's /clock) and a talker. Doctor
passes; then sim_cell is killed: the node is missing, /clock,
/sim/tcp_pose_true and its devices' topics have no publisher, /rsi/tcp_pose
no new data, and the RSI link is not connected.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from weld_bringup.cli import main as weld_main
from weld_bringup.demo import free_udp_port
from weld_bringup.supervisor import Supervisor
from conftest import child_env

REPO = Path(__file__).resolve().parents[1]
RSI = REPO / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml'
WELDER_IO = REPO / 'config' / 'cell' / 'welder_io.yaml'

GRAPH = """
graph: doctor_live
parameters: {{use_sim_time: true}}
nodes:
  - name: sim_cell
    executable: sim_cell
    parameters: {{use_sim_time: false, fast_mode: true, max_real_time_factor: 1.0,
                 clock_every_n_cycles: 5, pose_every_n_cycles: 5, pc_port: {port},
                 rsi_config: {rsi}, profiler.transfer_on_start: false}}
  - name: rsi_bridge
    executable: rsi_bridge
    parameters: {{port: {port}, pose_publish_every_n: 5, rsi_config: {rsi},
                 welder_io_file: {welder}}}
  - name: talker
    executable: talker
    parameters: {{rate_hz: 20.0}}
"""

# A loaded shared 2-core VM: wall-clock rates may sag, lates may happen; the
# verdicts under test are presence, silence and the link, not the margins.
TOLERANT = ['--duration', '2', '--discovery', '8', '--min-rate-fraction', '0.5',
            '--max-late-fraction', '0.2', '--json']


def _wait_for_first_message(topic: str, timeout_s: float) -> None:
    """Block until ``topic`` (a transient-local String) delivers a message, or fail.

    The talker runs on graph time: it publishes only once sim_cell's /clock
    has reached it, which under load can come after the graph's publishers are
    all discovered (what ``wait_until_ready`` waits for).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from weld_core.qos import STATE_QOS

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f'first_message_probe_{os.getpid()}', context=context,
                             enable_rosout=False, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = []
    node.create_subscription(String, topic, received.append, STATE_QOS)
    try:
        deadline = time.monotonic() + timeout_s
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert received, f'{topic}: no message in {timeout_s:.0f} s of wall time'


def _doctor(path: Path, capsys, *extra: str) -> tuple[int, dict]:
    code = weld_main(['doctor', str(path), *TOLERANT, *extra])
    report = json.loads(capsys.readouterr().out)
    return code, {c['name']: c for c in report['checks']}


@pytest.mark.slow
def test_doctor_passes_on_a_live_graph_and_names_a_missing_node(tmp_path, capsys):
    path = tmp_path / 'graphs' / 'doctor_live.yaml'
    path.parent.mkdir()
    path.write_text(GRAPH.format(port=free_udp_port(), rsi=RSI, welder=WELDER_IO))
    # The PC side first, as on a cell: a controller whose first 100 datagrams go
    # unanswered stops RSI (KSS29002), and the bridge takes seconds to start here.
    pc_side = Supervisor(path, log_dir=tmp_path / 'logs', output=None, env=child_env(),
                         skip=['sim_cell'])
    supervisor = Supervisor(path, log_dir=tmp_path / 'logs', output=None, env=child_env(),
                            skip=['rsi_bridge', 'talker'])
    with pc_side:
        pc_side.wait_until_ready(topics=['/rsi/state', '/chatter'], timeout_s=30)
        with supervisor:
            supervisor.wait_until_ready(topics=['/rsi/tcp_pose'], timeout_s=30)
            _wait_for_first_message('/chatter', timeout_s=30)
            code, checks = _doctor(path, capsys)
            assert code == 0, json.dumps(checks, indent=1)
            for name in ('/sim_cell', '/rsi_bridge', '/talker', '/clock', '/sim/tcp_pose_true',
                         '/rsi/tcp_pose', '/rsi/state', '/chatter', '/rsi/welder_io',
                         '/sim/ground_truth', '/sim/deposits', '/scancontrol_pointcloud',
                         '/camera/image_raw', '/camera/camera_info'):
                assert checks[name]['status'] == 'ok', checks[name]
            # the live parameters: the welder's I/O with the bridge's state every 5
            # cycles of 4 ms, the camera triggered only, the profiles only during a transfer
            assert '(50 expected)' in checks['/rsi/welder_io']['detail']
            assert 'on demand (sim_cell: camera.rate_hz = 0' in checks['/camera/image_raw']['detail']
            assert 'profiler.transfer_on_start = False' in \
                checks['/scancontrol_pointcloud']['detail']
            # a late reply now and then is a warning
            assert checks['RSI link']['status'] in ('ok', 'warn'), checks['RSI link']
            assert '(50 expected)' in checks['/rsi/tcp_pose']['detail']
            assert '(20 expected)' in checks['/rsi/state']['detail']    # the bridge's own value
            assert checks['RSI link']['detail'].startswith('connected')

            os.kill(supervisor.pids['sim_cell'], signal.SIGKILL)
            deadline = time.monotonic() + 10
            while 'sim_cell' in supervisor.running() and time.monotonic() < deadline:
                time.sleep(0.1)
            code, checks = _doctor(path, capsys, '--discovery', '4')   # it will not appear
            assert code == 1
            assert checks['/sim_cell']['status'] == 'fail'
            assert checks['/sim_cell']['detail'].startswith('not running')
            assert checks['/rsi_bridge']['status'] == 'ok'
            assert checks['/rsi/tcp_pose']['status'] == 'fail'
            # Without a robot the bridge has no new poses: silent, or (a bridge that
            # republishes its last pose) messages while graph time stands still.
            pose = checks['/rsi/tcp_pose']
            assert pose['detail'].startswith(('silent', 'graph time not advancing')), pose
            assert checks['/sim/tcp_pose_true']['detail'] == 'no publisher'
            assert checks['/clock']['detail'] == 'no publisher'
            assert checks['RSI link']['status'] == 'fail'
            assert 'not connected' in checks['RSI link']['detail']
            # /chatter runs on graph time, which stopped with /clock: its verdict is not the point
