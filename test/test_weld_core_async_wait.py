"""weld_core.async_wait: coroutine waits that neither block the executor nor poll."""

import threading
import time

import pytest
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import String

from conftest import stop_spinning, wait_for
from weld_core.async_wait import await_future, run_in_thread, wait_until
from weld_core.qos import STATE_QOS


@pytest.fixture(params=[SingleThreadedExecutor, MultiThreadedExecutor])
def spun(request, ros_context):
    """A node spun by the executor kind under test, and a talker node beside it."""
    node = Node('waiter', context=ros_context)
    talker = Node('waiter_talker', context=ros_context)
    executor = request.param(context=ros_context)
    executor.add_node(node)
    executor.add_node(talker)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    yield node, talker, executor
    stop_spinning(executor, spinner, (node, talker))


def test_a_coroutine_waits_for_a_condition_that_callbacks_of_the_same_executor_set(spun):
    node, talker, executor = spun
    got = []
    node.create_subscription(String, '/waiter/topic', got.append, STATE_QOS)
    publisher = talker.create_publisher(String, '/waiter/topic', STATE_QOS)

    async def wait_for_three():
        # the subscription's callbacks run while this coroutine waits: on a
        # single-threaded executor a blocking wait would never see them
        held = await wait_until(node, lambda: len(got) >= 3, 20.0)
        return held, len(got)

    task = executor.create_task(wait_for_three)
    assert wait_for(lambda: publisher.get_subscription_count() == 1, 10.0)
    for i in range(3):
        publisher.publish(String(data=str(i)))
    assert wait_for(task.done, 20.0)
    assert task.result() == (True, 3)
    assert not list(node.timers), 'the timeout timer is destroyed after the wait'


def test_a_wait_ends_at_its_timeout_when_nothing_happens(spun):
    node, _, executor = spun

    async def wait_for_nothing():
        started = time.monotonic()
        held = await wait_until(node, lambda: False, 0.3)
        return held, time.monotonic() - started

    task = executor.create_task(wait_for_nothing)
    assert wait_for(task.done, 10.0)
    held, waited_s = task.result()
    assert held is False
    assert waited_s >= 0.3
    assert not list(node.timers)


def test_await_future_gives_the_result_or_none_at_the_timeout(spun):
    node, _, executor = spun
    completed, never = Future(), Future()
    node.create_timer(0.05, lambda: completed.done() or completed.set_result('answer'))

    async def both():
        return (await await_future(node, completed, 10.0),
                await await_future(node, never, 0.2))

    task = executor.create_task(both)
    assert wait_for(task.done, 15.0)
    assert task.result() == ('answer', None)
    assert not never.done()


def test_poll_s_checks_a_condition_that_no_callback_changes(spun):
    """The ROS graph (service_is_ready) changes without a callback: only polling sees it."""
    node, _, executor = spun
    calls = {'polled': 0, 'plain': 0}

    def counted(key):
        def predicate():
            calls[key] += 1
            return False
        return predicate

    async def both():
        await wait_until(node, counted('polled'), 1.0, poll_s=0.05)
        await wait_until(node, counted('plain'), 1.0)

    task = executor.create_task(both)
    assert wait_for(task.done, 20.0)
    task.result()
    # plain: now, at the deadline and at the executor's own wake-ups (a timer added
    # or removed); polled: every 50 ms of the second as well
    assert calls['plain'] <= 5
    assert calls['polled'] > calls['plain'] + 5


def test_run_in_thread_keeps_the_executor_free_and_hands_back_result_and_error(spun):
    node, talker, executor = spun
    got = []
    arrived = threading.Event()
    node.create_subscription(String, '/waiter/blocking',
                             lambda msg: (got.append(msg), arrived.set()), STATE_QOS)
    publisher = talker.create_publisher(String, '/waiter/blocking', STATE_QOS)

    def blocking_until_a_message():
        # a blocking wait for what a callback of the same executor delivers
        assert arrived.wait(20.0), 'the executor was held: no callback ran'
        return len(got)

    def failing():
        raise ValueError('bad input named here')

    async def both():
        count = await run_in_thread(node, blocking_until_a_message)
        try:
            await run_in_thread(node, failing)
        except ValueError as exc:
            return count, str(exc)
        return count, None

    task = executor.create_task(both)
    assert wait_for(lambda: publisher.get_subscription_count() == 1, 10.0)
    publisher.publish(String(data='go'))
    assert wait_for(task.done, 30.0)
    count, error = task.result()
    assert count == 1
    assert error == 'bad input named here'
    assert not list(node.guards)


def test_a_coroutine_service_in_the_default_callback_group_still_times_out(spun):
    """The caller's group is held while its coroutine waits: the wake-ups must not be in it."""
    from std_srvs.srv import Trigger

    node, talker, _ = spun

    async def slow(_request, response):
        response.success = await wait_until(node, lambda: False, 0.3)
        response.message = 'waited'
        return response

    node.create_service(Trigger, '/waiter/slow', slow)      # the node's default group
    client = talker.create_client(Trigger, '/waiter/slow')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    assert wait_for(future.done, 20.0)
    assert future.result().message == 'waited' and not future.result().success
