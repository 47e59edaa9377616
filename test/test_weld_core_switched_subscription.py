"""weld_core.switched_subscription: a subscription that exists only while switched on."""

import threading
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from conftest import stop_spinning, wait_for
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
        stop_spinning(executor, spinner, (node, talker))


def test_switching_from_callbacks_under_a_fast_stream_keeps_the_executor_spinning(ros_context):
    """The nodes switch in their own callbacks and coroutines, on a single-threaded
    executor: 300 switches from a timer under a 2 kHz stream, and spin() goes on."""
    node = Node('switched_st', context=ros_context)
    talker = Node('talker_st', context=ros_context)
    publisher = talker.create_publisher(String, '/switched/fast', STATE_QOS)
    got = []
    stream = SwitchedSubscription(node, String, '/switched/fast', got.append, STATE_QOS)
    switches = []

    def toggle():
        if len(switches) < 300:
            switches.append(stream.switch(len(switches) % 2 == 0))
        else:
            stream.switch(True)

    node.create_timer(0.002, toggle)
    executor = SingleThreadedExecutor(context=ros_context)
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
        assert wait_for(lambda: len(switches) == 300, 60.0)
        assert switches.count(True) == 150      # every "on" created a subscription
        received = len(got)
        assert wait_for(lambda: len(got) > received, 10.0)
        assert spinner.is_alive() and not failures, failures
    finally:
        stop.set()
        publishing.join(timeout=5.0)
        stop_spinning(executor, spinner, (node, talker))
