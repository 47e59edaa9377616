"""multipass_planner over DDS: the /planner/plan service, latched schedule and markers, parameters."""

import math
import threading
import time

import pytest
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray
from weld_interfaces.msg import WeldSchedule
from weld_interfaces.srv import PlanSchedule

from weld_core.groove import VGroove
from weld_core.qos import LATCHED_QOS
from weld_scheduler.conversions import features_from_groove, groove_from_features, msg_to_pass
from weld_scheduler.multipass_planner_node import MultipassPlannerNode
from conftest import stop_spinning

JOINT_1 = VGroove(15.28, 87.60, 2.09, 1.80, 300.0)


@pytest.fixture
def graph(ros_context):
    rclpy_node = MultipassPlannerNode(context=ros_context)
    client_node = Node('planner_test_client', context=ros_context)
    executor = MultiThreadedExecutor(context=ros_context)
    executor.add_node(rclpy_node)
    executor.add_node(client_node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield rclpy_node, client_node
    finally:
        stop_spinning(executor, thread, (rclpy_node, client_node))


def _call(client_node, request, timeout_s=20.0):
    client = client_node.create_client(PlanSchedule, '/planner/plan')
    assert client.wait_for_service(timeout_sec=timeout_s)
    future = client.call_async(request)
    deadline = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert future.done(), 'no reply from /planner/plan'
    return future.result()


def _wait(condition, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()


def test_plan_service_latches_schedule_and_markers(graph):
    planner, client_node = graph
    request = PlanSchedule.Request()
    request.groove = features_from_groove(JOINT_1)
    request.groove.joint_sequence = 2
    response = _call(client_node, request)
    assert response.success, response.message
    passes = response.schedule.passes
    assert len(passes) >= 10
    assert passes[0].travel_speed == pytest.approx(0.002)          # the root pass, m/s
    assert passes[0].wire_feed_speed == pytest.approx(0.04166)
    back = [msg_to_pass(p) for p in passes]
    assert [p.index for p in back] == list(range(1, len(back) + 1))
    assert sum(p.bead_area_mm2 for p in back) == pytest.approx(236.13, abs=0.05)
    assert response.schedule.total_cost == pytest.approx(
        response.schedule.cost_passes + response.schedule.cost_consumable
        + response.schedule.cost_time)
    assert groove_from_features(response.schedule.groove) == JOINT_1

    # A late subscriber still gets the schedule and markers (latched).
    schedules, markers = [], []
    client_node.create_subscription(WeldSchedule, '/planner/schedule', schedules.append,
                                    LATCHED_QOS)
    client_node.create_subscription(MarkerArray, '/planner/markers', markers.append, LATCHED_QOS)
    assert _wait(lambda: schedules and markers)
    assert len(schedules[-1].passes) == len(passes)
    namespaces = {m.ns for m in markers[-1].markers[1:]}
    assert namespaces == {'beads', 'torch'}
    assert all(m.header.frame_id == 'seam_2' for m in markers[-1].markers)


def test_replanning_and_refusals_over_the_service(graph):
    planner, client_node = graph
    request = PlanSchedule.Request()
    request.groove = features_from_groove(JOINT_1, fill_height_mm=3.78)
    request.completed_passes = 1
    response = _call(client_node, request)
    assert response.success, response.message
    assert response.schedule.passes[0].index == 2
    assert response.schedule.passes[0].height == pytest.approx(0.00378)

    bad = PlanSchedule.Request()
    bad.groove = features_from_groove(VGroove(40.0, 60.0, 2.0, 1.5, 300.0))
    refused = _call(client_node, bad)
    assert not refused.success and 'thickness_mm' in refused.message

    missing = PlanSchedule.Request()
    missing.groove = features_from_groove(JOINT_1)
    missing.procedure_file = 'config/wps/does_not_exist.yaml'
    refused = _call(client_node, missing)
    assert not refused.success and 'not found' in refused.message


def test_bad_parameter_updates_are_rejected(graph):
    planner, _ = graph
    result = planner.set_parameters([Parameter('cost_weights', value=[0.5, 0.2, 0.2])])[0]
    assert not result.successful and 'sum' in result.reason
    result = planner.set_parameters([Parameter('cost_weights', value=[0.5, 0.5])])[0]
    assert not result.successful
    result = planner.set_parameters([Parameter('procedure_file', value='nope.yaml')])[0]
    assert not result.successful and 'not found' in result.reason
    result = planner.set_parameters([Parameter('cost_weights', value=[0.0, 0.0, 1.0])])[0]
    assert result.successful
    assert list(planner.get_parameter('cost_weights').value) == [0.0, 0.0, 1.0]
    assert math.isclose(planner.get_parameter('deposition_coefficient').value, 0.0)
