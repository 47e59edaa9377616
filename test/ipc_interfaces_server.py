"""Server side of test_interfaces_ipc.py: run in its own process.

Offers, under the namespace given as argv[1] (default ``/ipc``):

- topic ``<ns>/schedule_in`` (WeldSchedule) echoed to ``<ns>/schedule_out``
  with ``total_cost`` doubled and ``procedure_name`` prefixed ``echo:``;
- service ``<ns>/plan`` (PlanSchedule): one WeldPass per completed_passes+1,
  the request's groove copied into the schedule;
- action ``<ns>/move_linear`` (MoveLinear): three feedback messages, then a
  result whose final_pose is the goal's target.

Prints ``READY`` on stdout once everything exists, and exits when stdin
closes or on SIGTERM.
"""
import sys
import threading

import rclpy
from rclpy.action import ActionServer
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from weld_interfaces.action import MoveLinear
from weld_interfaces.msg import WeldPass, WeldSchedule
from weld_interfaces.srv import PlanSchedule


class IpcServer(Node):
    def __init__(self, ns):
        super().__init__('ipc_interfaces_server')
        self._pub = self.create_publisher(WeldSchedule, f'{ns}/schedule_out', 10)
        self.create_subscription(WeldSchedule, f'{ns}/schedule_in', self._on_schedule, 10)
        self.create_service(PlanSchedule, f'{ns}/plan', self._on_plan)
        self._action = ActionServer(self, MoveLinear, f'{ns}/move_linear', self._on_move)

    def _on_schedule(self, msg):
        msg.total_cost *= 2.0
        msg.procedure_name = 'echo:' + msg.procedure_name
        self._pub.publish(msg)

    def _on_plan(self, request, response):
        schedule = WeldSchedule()
        schedule.groove = request.groove
        schedule.joint_sequence = request.groove.joint_sequence
        schedule.procedure_name = request.procedure_file
        for i in range(request.completed_passes + 1):
            schedule.passes.append(WeldPass(index=i + 1, layer=1, pass_in_layer=i + 1,
                                            travel_speed=0.005 * (i + 1)))
        response.success = True
        response.message = f'{len(schedule.passes)} passes'
        response.schedule = schedule
        return response

    def _on_move(self, goal_handle):
        goal = goal_handle.request
        for k in range(1, 4):
            feedback = MoveLinear.Feedback()
            feedback.progress = k / 3.0
            feedback.remaining_distance = goal.speed * (3 - k)
            feedback.current_pose = goal.target
            goal_handle.publish_feedback(feedback)
        goal_handle.succeed()
        result = MoveLinear.Result()
        result.success = True
        result.message = f'moved at {goal.speed:.3f} m/s, weave {goal.weave_pattern or "none"}'
        result.final_pose = goal.target
        result.position_error = 1e-5
        return result


def main():
    ns = sys.argv[1] if len(sys.argv) > 1 else '/ipc'
    rclpy.init()
    node = IpcServer(ns)
    executor = MultiThreadedExecutor()
    executor.add_node(node)

    def watch_stdin():
        sys.stdin.read()            # returns when the parent closes the pipe
        rclpy.try_shutdown()

    threading.Thread(target=watch_stdin, daemon=True).start()
    print('READY', flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
