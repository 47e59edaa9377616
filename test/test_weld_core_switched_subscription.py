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
