"""weld_core.switched_subscription: a subscription that exists only while switched on."""

import threading
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from conftest import wait_for
from weld_core.qos import STATE_QOS
from weld_core.switched_subscription import SwitchedSubscription


def test_subscribes_only_while_on_and_calls_on_start_for_each_new_subscription(ros_context):
    node = Node('switched', context=ros_context)
    talker = Node('talker', context=ros_context)
    publisher = talker.create_publisher(String, '/switched/topic', STATE_QOS)
    got, starts = [], []
    stream = SwitchedSubscription(node, String, '/switched/topic', got.append, STATE_QOS,
                                  on_start=lambda: starts.append(len(got)))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert not stream.active and publisher.get_subscription_count() == 0
        assert stream.switch(True) is True
        assert stream.switch(True) is False          # already on: one subscription
        assert stream.active and starts == [0]
        assert wait_for(lambda: publisher.get_subscription_count() == 1)
        publisher.publish(String(data='a'))
        assert wait_for(lambda: len(got) == 1)
        assert stream.switch(False) is False
        assert not stream.active
        assert wait_for(lambda: publisher.get_subscription_count() == 0)
        publisher.publish(String(data='lost: nobody listens'))
        time.sleep(0.3)
        assert [m.data for m in got] == ['a']
        assert stream.switch(True) and starts == [0, 1]
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
        talker.destroy_node()


def test_switching_from_another_thread_while_a_multi_threaded_executor_spins(ros_context):
    """The job's nodes switch from their action threads while a MultiThreadedExecutor
    builds wait sets; with rclpy's default QoS-event handler on the subscription this
    raced into InvalidHandle and ended qr_localizer. 300 switches under a 2 kHz stream."""
    from rclpy.executors import MultiThreadedExecutor

    node = Node('switched_mt', context=ros_context)
    talker = Node('talker_mt', context=ros_context)
    publisher = talker.create_publisher(String, '/switched/fast', STATE_QOS)
    got = []
    stream = SwitchedSubscription(node, String, '/switched/fast', got.append, STATE_QOS)
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    executor.add_node(node)
    failures = []

    def spin():
        try:
            executor.spin()
        except Exception as exc:     # noqa: BLE001 - the failure under test
            failures.append(exc)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            publisher.publish(String(data='x'))
            time.sleep(0.0005)

    publishing = threading.Thread(target=publish, daemon=True)
    publishing.start()
    try:
        for k in range(300):
            stream.switch(k % 2 == 0)
            time.sleep(0.002)
        stream.switch(True)
        assert wait_for(lambda: len(got) > 0, 10.0)
        assert spinner.is_alive() and not failures, failures
    finally:
        stop.set()
        publishing.join(timeout=5.0)
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
        talker.destroy_node()
