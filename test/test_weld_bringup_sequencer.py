"""The sequencer against in-process fakes of the cell: the job's order and every fault path.

Each fault must end with a clear status and a safe state: the arc off, no
motion commanded after the fault but a retract, and the job's result saying
what failed.
"""

import math
import threading
import time

import pytest
import rclpy
from geometry_msgs.msg import Point, Pose as PoseMsg, Quaternion
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from weld_bringup.sequencer_node import Sequencer
from weld_core.conversions import pose_to_msg
from weld_core.frames import Pose
from weld_core.qos import STATE_QOS
from weld_interfaces.action import MoveLinear, RunJob, ScanSeam, TouchSense
from weld_interfaces.msg import JobStatus, JointLocation, RobotState, WeldPass
from weld_interfaces.srv import Compensate, Localize, PlanSchedule, SetArc
from weld_core.action_client import ThreadSafeActionClient
from conftest import stop_spinning


class FakeCell(Node):
    """Every service and action the sequencer calls, with switchable faults."""

    def __init__(self, context, faults: set[str]) -> None:
        super().__init__('fake_cell', context=context)
        self.faults = faults
        self.moves: list[tuple[float, MoveLinear.Goal]] = []
        self.arc_calls: list[bool] = []
        self.plans: list[PlanSchedule.Request] = []
        self.scan_anchors: list[float] = []
        self.localize_calls = 0
        self.fault_time = None
        group = ReentrantCallbackGroup()
        self.create_service(Localize, '/localization/localize', self.localize, callback_group=group)
        self.create_service(Compensate, '/angle_compensation/compensate', self.compensate,
                            callback_group=group)
        self.create_service(PlanSchedule, '/planner/plan', self.plan, callback_group=group)
        self.create_service(SetArc, '/welder/set_arc', self.set_arc, callback_group=group)
        self.create_service(Trigger, '/rsi/stop', lambda _r, res: res, callback_group=group)
        ActionServer(self, MoveLinear, '/rsi/move_linear', self.move, callback_group=group)
        ActionServer(self, TouchSense, '/touch_sensing/touch_sense', self.touch,
                     callback_group=group)
        ActionServer(self, ScanSeam, '/laser/scan_seam', self.scan, callback_group=group)
        self.state_pub = self.create_publisher(RobotState, '/rsi/state', STATE_QOS)
        self.create_timer(0.05, self.publish_state, callback_group=group)
        self.connected = True

    def publish_state(self) -> None:
        self.state_pub.publish(RobotState(connected=self.connected, rsi_active=self.connected))

    def localize(self, _request, response):
        if 'no_joint' in self.faults:
            response.success = False
            response.message = 'no marker in view'
            return response
        self.localize_calls += 1
        if 'first_frame_lost' in self.faults and self.localize_calls == 1:
            response.success = False
            response.message = 'no image on /camera/image_raw within 15 s'
            return response
        response.success = True
        numbers = (1, 3) if 'joint_2_unseen' in self.faults else (1, 2)
        for sequence, y in zip(numbers, (0.0, 0.2)):
            joint = JointLocation(sequence_number=sequence, marker_type='qr')
            joint.pose = pose_to_msg(Pose.from_kuka(350.0, y * 1000.0, -20.0, 0, 0, 0))
            response.joints.append(joint)
        return response

    def compensate(self, request, response):
        response.success = True
        response.seam_frame = request.joint_pose
        return response

    def plan(self, request, response):
        self.plans.append(request)
        if 'planner_silent' in self.faults:
            time.sleep(4.0)
        if 'wps_refused' in self.faults or ('replan_refused' in self.faults
                                            and request.completed_passes > 0):
            response.success = False
            response.message = 'heat input 2.1 kJ/mm above the WPS limit 1.8'
            return response
        response.success = True
        remaining = 3 - request.completed_passes
        for index in range(request.completed_passes + 1, request.completed_passes + 1 + remaining):
            weld_pass = WeldPass(index=index, layer=index, pass_in_layer=1,
                                 wire_feed_speed=0.07663, travel_speed=0.005, current=144.0,
                                 voltage=21.9, weave_width=0.002, weave_frequency=1.0,
                                 rescan_after=True)
            weld_pass.start_pose = pose_to_msg(Pose.from_kuka(0, 0, 5, 90, 80, 0))
            weld_pass.end_pose = pose_to_msg(Pose.from_kuka(0, 100, 5, 90, 80, 0))
            response.schedule.passes.append(weld_pass)
        return response

    def set_arc(self, request, response):
        self.arc_calls.append(request.arc_on)
        response.success = True
        return response

    def move(self, goal_handle):
        self.moves.append((time.monotonic(), goal_handle.request))
        result = MoveLinear.Result()
        if 'move_hangs' in self.faults:
            while not goal_handle.is_cancel_requested and time.monotonic() < self.moves[0][0] + 30:
                time.sleep(0.05)
            goal_handle.canceled()
            return result
        if 'link_lost' in self.faults and goal_handle.request.arc_on:
            self.connected = False
            self.fault_time = time.monotonic()
            time.sleep(0.2)
            goal_handle.abort()
            result.success = False
            result.message = 'robot datagrams stopped (RSI link lost)'
            return result
        goal_handle.succeed()
        result.success = True
        result.final_pose = goal_handle.request.target
        if goal_handle.request.arc_on:      # a weld of 20 s, as the bridge reports its cycles
            result.started.sec, result.finished.sec = 100, 120
        return result

    def touch(self, goal_handle):
        result = TouchSense.Result()
        if 'no_groove_touch' in self.faults:
            goal_handle.abort()
            result.success = False
            result.message = 'maximum lateral travel 40 mm reached without a drop'
            return result
        goal_handle.succeed()
        result.success = True
        result.groove_point = goal_handle.request.start_pose.position
        return result

    def scan(self, goal_handle):
        result = ScanSeam.Result()
        if 'no_groove_scan' in self.faults:
            goal_handle.abort()
            result.success = False
            result.message = 'no groove in any profile'
            return result
        goal_handle.succeed()
        result.success = True
        # an inspection whose scan ran out before the joint's start (marker far from it)
        result.start_found = not ('start_not_seen' in self.faults
                                  and not goal_handle.request.single_pass)
        result.end_found = True
        result.message = f'start {"found" if result.start_found else "not seen"}, end found'
        self.scan_anchors.append(goal_handle.request.anchor)
        origin = goal_handle.request.seam_frame.position
        result.features.start_point = Point(x=origin.x, y=origin.y, z=origin.z)
        result.features.end_point = Point(x=origin.x, y=origin.y + 0.1, z=origin.z)
        result.features.length = 0.1
        result.features.thickness.value = 0.01
        result.features.thickness.samples = 100
        result.features.root_offset.value = 0.003
        result.features.root_offset.samples = 50
        return result


def run_job(ros_context, faults=frozenset(), timeout_s=60.0, parameters=()):
    cell = FakeCell(ros_context, set(faults))
    sequencer = Sequencer(context=ros_context, parameter_overrides=[
        Parameter('service_timeout_s', value=2.0),
        Parameter('capture_poses', value=[330.0, 100.0, 10.0, 0.0, 89.0, 0.0]),
        *parameters])
    client_node = Node('job_client', context=ros_context)
    statuses = []
    client_node.create_subscription(JobStatus, '/job/status', statuses.append, STATE_QOS)
    executor = MultiThreadedExecutor(num_threads=6, context=ros_context)
    for node in (cell, sequencer, client_node):
        executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        client = ThreadSafeActionClient(client_node, RunJob, '/sequencer/run_job')
        assert client.wait_for_server(timeout_sec=10.0)
        send = client.send_goal_async(RunJob.Goal())
        deadline = time.monotonic() + 10.0
        while not send.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        handle = send.result()
        assert handle.accepted
        result_future = handle.get_result_async()
        deadline = time.monotonic() + timeout_s
        while not result_future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert result_future.done(), 'the job did not end'
        time.sleep(0.6)  # the last status
        return result_future.result().result, cell, statuses
    finally:
        stop_spinning(executor, spinner, (cell, sequencer, client_node))


def test_whole_job_in_order(ros_context):
    result, cell, statuses = run_job(ros_context)
    assert result.success, result.message
    assert (result.joints_completed, result.passes_completed) == (2, 6)
    # every pass is one move that welds, with the pass's set-points; the welder's
    # service is never asked to strike
    arc_moves = [goal for _, goal in cell.moves if goal.arc_on]
    assert len(arc_moves) == 6
    assert all(math.isclose(g.wire_feed_speed, 0.07663) and g.current == 144.0
               and g.voltage == 21.9 for g in arc_moves)
    assert True not in cell.arc_calls
    # re-planning after pass 1 keeps the geometry of the first scan, takes the fill
    replans = [p for p in cell.plans if p.completed_passes == 1]
    assert replans and replans[0].groove.root_offset.value == pytest.approx(0.003)
    states = [s.state for s in statuses]
    for state in ('LOCALIZING', 'TOUCH_SENSING', 'COMPENSATING', 'SCANNING', 'PLANNING',
                  'WELDING', 'DONE'):
        assert state in states
    # a weaving weld move at the pass's travel speed
    welds = [goal for _, goal in cell.moves if goal.weave_width > 0]
    assert len(welds) == 6 and all(math.isclose(g.speed, 0.005) for g in welds)
    # re-scans after layers 1 and 2, none before the cap (layer 3)
    assert [p.completed_passes for p in cell.plans] == [0, 1, 2, 0, 1, 2]
    assert all(math.isclose(g.weave_width, 0.002) for g in welds)
    # every scan names the joint it measures by a point on it: the inspection the
    # touch point (inspection_back_mm ahead of its start), the others the seam start
    inspection, measuring = cell.scan_anchors[:2]
    assert inspection == pytest.approx(0.2) and measuring == pytest.approx(0.015)


@pytest.mark.parametrize('fault, expected', [
    ('no_joint', 'no joint in view'),
    ('no_groove_touch', 'no groove found'),
    ('no_groove_scan', 'no groove in any profile'),
    ('start_not_seen', 'inspection: the start of joint 1 was not seen within the 520 mm'),
    ('wps_refused', 'schedule refused: heat input'),
    ('planner_silent', 'plan did not answer within 2 s'),
])
def test_faults_end_safe_with_a_clear_status(ros_context, fault, expected):
    parameters = [Parameter('continue_on_joint_fault', value=False)]
    result, cell, statuses = run_job(ros_context, {fault}, parameters=parameters)
    assert not result.success
    assert expected in result.message
    assert statuses[-1].state == 'FAULT'
    assert any(expected in e for e in statuses[-1].errors) or expected in statuses[-1].message
    assert not cell.arc_calls or cell.arc_calls[-1] is False
    assert 'WELDING' not in [s.state for s in statuses]


def test_joint_fault_goes_on_with_the_next_joint(ros_context):
    # touch sensing fails on every joint here, so both are tried and both recorded
    result, cell, _ = run_job(ros_context, {'no_groove_touch'})
    assert not result.success
    assert 'failed: joint(s) 1, 2' in result.message


def test_a_lost_frame_is_retried_and_a_missing_joint_number_reported(ros_context):
    result, cell, statuses = run_job(ros_context, {'first_frame_lost', 'joint_2_unseen'})
    assert result.success, result.message
    assert cell.localize_calls == 2                 # the capture's second attempt found both
    assert result.joints_completed == 2
    warning = ('localisation found joints [1, 3], none numbered [2] (capture 1 (attempt 1): '
               'no image on /camera/image_raw within 15 s)')
    assert warning in statuses[-1].errors


def test_rsi_link_lost_mid_pass_takes_the_arc_off_and_ends_the_job(ros_context):
    result, cell, statuses = run_job(ros_context, {'link_lost'})
    assert not result.success
    assert 'RSI link lost' in result.message
    assert cell.arc_calls[-1] is False
    # no further move after the link was lost (no retract without a link)
    assert all(t <= cell.fault_time + 0.05 for t, _ in cell.moves)
    assert result.joints_completed == 0


def test_on_sim_time_a_move_fails_when_the_clock_stands_still(ros_context):
    # on sim time a step's timeout counts sim seconds (a loaded machine slows the
    # lockstepped cell); a clock that stops is caught by the wall-time stall guard
    parameters = [Parameter('use_sim_time', value=True),
                  Parameter('clock_stall_timeout_s', value=5.0),
                  Parameter('continue_on_joint_fault', value=False)]
    result, cell, statuses = run_job(ros_context, {'move_hangs'}, parameters=parameters)
    assert not result.success
    assert 'move_linear stalled: the clock stood still for 5 s' in result.message
    assert statuses[-1].state == 'FAULT'
    assert not cell.arc_calls or cell.arc_calls[-1] is False


def test_refused_replan_welds_on_with_the_current_plan(ros_context):
    result, cell, statuses = run_job(ros_context, {'replan_refused'})
    assert result.success, result.message
    assert result.passes_completed == 6
    assert any('re-plan after pass 1 failed' in e for e in statuses[-1].errors)
