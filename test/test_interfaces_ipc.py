"""The custom weld_interfaces types cross between two processes.

The server (ipc_interfaces_server.py) runs as a child with sys.executable on
this test's isolated domain; this process is the client: a WeldSchedule
message, a PlanSchedule service call and a MoveLinear action goal.
"""
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import child_env, isolated_ros_env

HERE = Path(__file__).resolve().parent
DISCOVERY_TIMEOUT_S = 20.0


def test_isolated_ros_env_sets_a_private_localhost_domain():
    env = isolated_ros_env({'ROS_LOCALHOST_ONLY': '1'})
    first = int(env['ROS_DOMAIN_ID'])
    assert 1 <= first <= 101
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in env
    second = int(isolated_ros_env({})['ROS_DOMAIN_ID'])
    assert second != first


def test_autouse_fixture_isolates_each_test(ros_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert ros_domain_id != 0
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.parametrize('kind', ['msg', 'srv', 'action'])
def test_every_definition_is_built_and_installed(kind):
    """Each .msg/.srv/.action in weld_interfaces/ imports from the venv.

    Fails when a definition was added but the venv was not rebuilt
    (`make` does that) or it is missing from CMakeLists.txt.
    """
    import importlib
    module = importlib.import_module(f'weld_interfaces.{kind}')
    names = sorted(p.stem for p in (HERE.parent / 'weld_interfaces' / kind).glob(f'*.{kind}'))
    assert names
    missing = [n for n in names if not hasattr(module, n)]
    assert not missing, f'not in the installed weld_interfaces.{kind}: {missing} (run make)'
    for name in names:
        cls = getattr(module, name)
        if kind == 'msg':
            cls()
        elif kind == 'srv':
            cls.Request(), cls.Response()
        else:
            cls.Goal(), cls.Result(), cls.Feedback()


@pytest.fixture
def ipc_server(tmp_path):
    ns = f'/ipc_{os.getpid()}'
    stderr = open(tmp_path / 'server.stderr', 'w+')
    proc = subprocess.Popen(
        [sys.executable, str(HERE / 'ipc_interfaces_server.py'), ns],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
        env=child_env(), text=True)
    try:
        deadline = time.monotonic() + 30.0
        line = ''
        while time.monotonic() < deadline and proc.poll() is None:
            ready, _, _ = select.select([proc.stdout], [], [], 0.2)
            if ready:
                line = proc.stdout.readline()
                break
        if line.strip() != 'READY':
            stderr.seek(0)
            pytest.fail(f'server did not start (exit {proc.poll()}):\n{stderr.read()}')
        yield ns
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        stderr.close()


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def test_message_service_and_action_cross_processes(ros_context, ipc_server):
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from weld_core.action_client import ThreadSafeActionClient
    from rclpy.node import Node
    from weld_interfaces.action import MoveLinear
    from weld_interfaces.msg import FeatureStatistic, GrooveFeatures, WeldPass, WeldSchedule
    from weld_interfaces.srv import PlanSchedule

    ns = ipc_server
    node = Node('ipc_interfaces_client', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        # --- message: WeldSchedule out and echoed back ---------------------
        received = []
        node.create_subscription(WeldSchedule, f'{ns}/schedule_out', received.append, 10)
        pub = node.create_publisher(WeldSchedule, f'{ns}/schedule_in', 10)
        sent = WeldSchedule(joint_sequence=3, procedure_name='wps-1', total_cost=1.25,
                            runners_up=['a', 'b'])
        sent.groove.root_gap = FeatureStatistic(value=0.002, spread=1e-4, samples=40, rejected=2)
        sent.passes = [WeldPass(index=1, layer=1, pass_in_layer=1, wire_feed_speed=0.1)]
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while not received and time.monotonic() < deadline:
            pub.publish(sent)
            _spin_until(executor, lambda: bool(received), 0.25)
        assert received, 'no WeldSchedule echo from the server process'
        echo = received[0]
        assert echo.procedure_name == 'echo:wps-1'
        assert echo.total_cost == pytest.approx(2.5)
        assert echo.joint_sequence == 3
        assert list(echo.runners_up) == ['a', 'b']
        assert echo.groove.root_gap.samples == 40
        assert echo.passes[0].wire_feed_speed == pytest.approx(0.1)

        # --- service: PlanSchedule ----------------------------------------
        client = node.create_client(PlanSchedule, f'{ns}/plan')
        assert _spin_until(executor, client.service_is_ready, DISCOVERY_TIMEOUT_S)
        request = PlanSchedule.Request(procedure_file='wps.yaml', completed_passes=2,
                                       groove=GrooveFeatures(joint_sequence=7))
        future = client.call_async(request)
        assert _spin_until(executor, future.done, 10.0), 'PlanSchedule call timed out'
        response = future.result()
        assert response.success
        assert response.schedule.joint_sequence == 7
        assert [p.index for p in response.schedule.passes] == [1, 2, 3]
        assert response.schedule.passes[2].travel_speed == pytest.approx(0.015)

        # --- action: MoveLinear goal, feedback and result ------------------
        action = ThreadSafeActionClient(node, MoveLinear, f'{ns}/move_linear')
        assert _spin_until(executor, action.server_is_ready, DISCOVERY_TIMEOUT_S)
        feedback = []
        target = PoseStamped()
        target.header.frame_id = 'base'
        target.pose.position.x = 0.4
        target.pose.position.z = 0.25
        goal = MoveLinear.Goal(target=target, speed=0.01, acceleration=0.5,
                               weave_pattern='sine', weave_width=0.004)
        send = action.send_goal_async(goal, feedback_callback=lambda m: feedback.append(m.feedback))
        assert _spin_until(executor, send.done, 10.0), 'goal not answered'
        handle = send.result()
        assert handle.accepted
        result_future = handle.get_result_async()
        assert _spin_until(executor, result_future.done, 10.0), 'no action result'
        result = result_future.result().result
        assert result.success
        assert 'sine' in result.message
        assert result.final_pose.header.frame_id == 'base'
        assert result.final_pose.pose.position.x == pytest.approx(0.4)
        # Feedback is best effort across processes; the last one may race the result.
        assert all(0.0 < f.progress <= 1.0 for f in feedback)
        action.destroy()
    finally:
        executor.shutdown()
        node.destroy_node()
