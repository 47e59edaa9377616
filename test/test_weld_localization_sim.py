"""Localisation and touch sensing against the simulated cell (real processes, sim time).

The whole loop: ``sim_cell`` (the controller, its camera and welder) + ``rsi_bridge``
over RSI UDP in fast mode, with ``qr_localizer`` (triggering the camera, as in
config/graphs/sim.yaml) and ``touch_sensing`` as processes. (A stand-in robot that
published ``/sim/tcp_pose_true`` for separate camera and welder nodes ran here
before: in sim_cell the devices read the controller's true TCP directly.)

The camera looks down at the paper's three joints; ``localize`` must find them in
sequence near the true marker poses (the nodes get the nominal calibration while
the simulation renders with the true one), and touch sensing from each joint's
initial torch pose must end in that joint's groove.
"""

import threading

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from weld_interfaces.action import MoveLinear, TouchSense
from weld_interfaces.srv import Localize

from conftest import REPO_ROOT, child_env, stop_spinning
from weld_bringup.supervisor import Supervisor
from weld_core.conversions import msg_to_pose, pose_to_msg, pose_to_stamped
from weld_core.frames import Pose, homogeneous, kuka_abc_to_matrix
from weld_localization.hand_eye import read_hand_eye
from weld_localization.torch_pose import TorchPoseParameters, approach_poses
from weld_sim.scene import load_scene
from weld_core.action_client import ThreadSafeActionClient

pytestmark = pytest.mark.slow

SCENE = REPO_ROOT / 'config' / 'scenes' / 'paper_three_joints.yaml'
RSI_CONFIG = str(REPO_ROOT / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml')
CAMERA_DISTANCE_MM = 520.0


def overview_pose(scene) -> Pose:
    """A TCP pose whose camera (nominal hand-eye) looks down at the middle of the codes."""
    centres = np.array([j.qr_corners_base_mm().mean(axis=0) for j in scene.joints])
    middle = centres.mean(axis=0)
    rotation = kuka_abc_to_matrix(90.0, 80.0, 0.0)         # the torch pose over a flat joint
    g_h_e = read_hand_eye(REPO_ROOT / 'config' / 'cell' / 'hand_eye.yaml').to_matrix()
    camera_axis = rotation @ g_h_e[:3, :3][:, 2]             # optical axis in base
    camera_position = middle - CAMERA_DISTANCE_MM * camera_axis
    return Pose.from_matrix(homogeneous(rotation, camera_position - rotation @ g_h_e[:3, 3]))


def graph_file(tmp_path, start: Pose) -> str:
    nodes = [
        {'name': 'sim_cell', 'executable': 'sim_cell', 'required': True,
         'parameters': {'use_sim_time': False, 'fast_mode': True, 'rsi_config': RSI_CONFIG,
                        'correction_mode': 'relative',
                        'start_pose': [float(v) for v in start.to_kuka()],
                        'profiler.transfer_on_start': False}},      # no scans here
        # as in the sim graph: poses stamped from the IPOC (sim time), not from a
        # /clock that may not have reached the bridge yet (stamped 0 at the start)
        {'name': 'rsi_bridge', 'executable': 'rsi_bridge', 'required': True,
         'parameters': {'rsi_config': RSI_CONFIG, 'correction_mode': 'relative',
                        'use_sim_time': False, 'stamp_from_ipoc': True,
                        # touch sensing's guarded probes switch the welder's sensing
                        'welder_io_file': str(REPO_ROOT / 'config' / 'cell' / 'welder_io.yaml')}},
        {'name': 'qr_localizer', 'executable': 'qr_localizer', 'required': True,
         'parameters': {'camera_trigger_service': '/camera/trigger'}},
        {'name': 'touch_sensing', 'executable': 'touch_sensing', 'required': True}]
    graph = {
        'graph': 'localization_sim',
        'parameters': {'use_sim_time': True, 'scene_file': str(SCENE), 'seed': -1},
        'ready': {'topics': ['/clock', '/rsi/tcp_pose'],
                  'services': ['/localization/localize', '/camera/trigger'],
                  'actions': ['/touch_sensing/touch_sense', '/rsi/move_linear']},
        'nodes': nodes,
    }
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(graph, sort_keys=False))
    return str(path)


def wait_for(future, timeout_s):
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout_s), 'timed out'
    return future.result()


@pytest.fixture
def cell(tmp_path, ros_domain_id):
    scene = load_scene(SCENE)
    start = overview_pose(scene)
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node('localization_sim_test', context=context)
    executor = MultiThreadedExecutor(num_threads=6, context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    supervisor = Supervisor(graph_file(tmp_path, start), log_dir=tmp_path / 'logs',
                            output=None, env=child_env())
    try:
        with supervisor:
            supervisor.wait_until_ready(timeout_s=90)
            yield scene, node
    finally:
        stop_spinning(executor, thread, executor.get_nodes())
        rclpy.try_shutdown(context=context)


def move(client, pose: Pose, speed_m_s=0.1):
    goal = MoveLinear.Goal(target=pose_to_stamped(pose, 'base', Time()), speed=speed_m_s,
                           acceleration=0.5)
    handle = wait_for(client.send_goal_async(goal), 30)
    assert handle.accepted
    result = wait_for(handle.get_result_async(), 120).result
    assert result.success, result.message


def test_localize_and_touch_sense_the_three_joints(cell):
    scene, node = cell
    localize = node.create_client(Localize, '/localization/localize')
    assert localize.wait_for_service(timeout_sec=30)
    response = wait_for(localize.call_async(Localize.Request(timeout=30.0)), 120)
    assert response.success, response.message
    assert [j.sequence_number for j in response.joints] == [1, 2, 3]
    located = {}
    for joint_msg in response.joints:
        truth = scene.joint(joint_msg.sequence_number).qr_pose()
        pose = msg_to_pose(joint_msg.pose)
        # vision only, through the nominal (slightly wrong) calibration
        assert pose.translation_error_mm(truth) < 6.0, joint_msg.sequence_number
        assert pose.rotation_error_deg(truth) < 3.0, joint_msg.sequence_number
        located[joint_msg.sequence_number] = pose
        print(f"joint {joint_msg.sequence_number}: {pose.translation_error_mm(truth):.2f} mm, "
              f"{pose.rotation_error_deg(truth):.2f} deg from the true marker pose")

    mover = ThreadSafeActionClient(node, MoveLinear, '/rsi/move_linear')
    touch = ThreadSafeActionClient(node, TouchSense, '/touch_sensing/touch_sense')
    assert mover.wait_for_server(timeout_sec=10) and touch.wait_for_server(timeout_sec=10)
    parameters = TorchPoseParameters(standoff_mm=12.0, clearance_mm=40.0)
    for sequence in (1, 2, 3):
        clearance, start = approach_poses(located[sequence], parameters)
        move(mover, clearance)
        move(mover, start, 0.02)
        handle = wait_for(touch.send_goal_async(TouchSense.Goal(start_pose=pose_to_msg(start))),
                          30)
        assert handle.accepted
        result = wait_for(handle.get_result_async(), 300).result
        assert result.success, f'joint {sequence}: {result.message}'
        joint = scene.joint(sequence)
        point = np.array([result.groove_point.x, result.groove_point.y,
                          result.groove_point.z]) * 1e3
        in_seam = joint.seam_pose.inverse().transform_points(point)[0]
        print(f"joint {sequence}: groove point {np.round(in_seam, 2)} mm in {{S}}, "
              f"{result.touches} touches")
        half_top = joint.groove.top_width_mm() / 2.0
        assert abs(in_seam[0]) < half_top, f'joint {sequence}: x {in_seam[0]:.1f} mm in {{S}}'
        assert in_seam[2] < joint.groove.thickness_mm - 1.0, f'joint {sequence}'
        move(mover, clearance)
