"""ThreadSafeActionClient: goals sent from many threads all get their answer."""

import threading

from rclpy.action import ActionServer
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from weld_core.action_client import ThreadSafeActionClient
from weld_interfaces.action import TouchSense
from conftest import stop_spinning


def test_goals_from_many_threads_all_complete(ros_context):
    node = Node('action_race', context=ros_context)

    def execute(goal_handle):
        goal_handle.succeed()
        return TouchSense.Result(success=True, touches=1)

    ActionServer(node, TouchSense, 'race', execute)
    client = ThreadSafeActionClient(node, TouchSense, 'race')
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        results = []

        def send_many():
            for _ in range(25):
                done = threading.Event()
                future = client.send_goal_async(TouchSense.Goal())
                future.add_done_callback(lambda _f: done.set())
                if done.wait(10.0):
                    handle = future.result()
                    result_done = threading.Event()
                    result = handle.get_result_async()
                    result.add_done_callback(lambda _f: result_done.set())
                    results.append(result_done.wait(10.0) and result.result().result.success)
                else:
                    results.append(False)

        threads = [threading.Thread(target=send_many) for _ in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=120)
        assert results == [True] * 100
    finally:
        stop_spinning(executor, spinner, (node,))
