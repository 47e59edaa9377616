"""Bags over DDS: record a real publisher process, survive SIGKILL, play into a subscriber."""

import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from conftest import child_env
from weld_bringup.bag import BagMessage, bag_info, make_qos, read_bag, reindex, write_messages
from weld_bringup.cli import node_command
from weld_bringup.recorder import BagRecorder
from weld_core.qos import LATCHED_QOS, STATE_QOS

WELD = [sys.executable, '-m', 'weld_bringup.cli']
pytestmark = pytest.mark.slow


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def _stop(process):
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def test_recorder_in_process_records_latched_and_late_topics(ros_context, tmp_path):
    """A talker process + a latched publisher that published before recording began."""
    talker = subprocess.Popen(node_command('talker', ['--ros-args', '-p', 'rate_hz:=50.0']),
                              env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    node = Node('bag_test_recorder', context=ros_context)
    source = Node('bag_test_source', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(source)
    try:
        latched = source.create_publisher(String, '/cell/config', LATCHED_QOS)
        latched.publish(String(data='cell v1'))
        recorder = BagRecorder(node, tmp_path / 'bag', exclude='^/(rosout|parameter_events)$',
                               writer_options={'split_s': 1.0, 'flush_s': 0.2})
        recorder.start()
        assert _spin_until(executor, lambda: {'/chatter', '/cell/config'}
                           <= set(recorder.recorded_topics), 15.0), recorder.recorded_topics
        late = source.create_publisher(String, '/late/topic', STATE_QOS)
        assert _spin_until(executor, lambda: '/late/topic' in recorder.recorded_topics, 10.0)
        late_count = [0]

        def publish_late():
            late_count[0] += 1
            late.publish(String(data=f'late {late_count[0]}'))
        timer = source.create_timer(0.02, publish_late)
        _spin_until(executor, lambda: late_count[0] >= 30, 10.0)
        source.destroy_timer(timer)
        _spin_until(executor, lambda: False, 0.3)
        info = recorder.stop()
    finally:
        _stop(talker)
        executor.shutdown()
        node.destroy_node()
        source.destroy_node()
    counts = {t.name: t.message_count for t in info.topics}
    assert counts['/cell/config'] == 1                      # latched: got it on subscribing
    assert counts['/chatter'] > 5 and counts['/late/topic'] > 5
    assert '/rosout' not in counts and '/parameter_events' not in counts
    topics = {t.name: t for t in info.topics}
    assert topics['/cell/config'].qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
    with Reader(tmp_path / 'bag') as reader:                 # rosbags reads the result
        assert reader.message_count == info.message_count
    chatter = [deserialize_message(m.data, String).data for m in
               read_bag(tmp_path / 'bag', topics=['/chatter'])]
    numbers = [int(text.split()[-1]) for text in chatter]
    assert numbers == sorted(numbers) and chatter[0].startswith('weld cell alive')


def test_cli_record_survives_sigkill(tmp_path):
    """`weld bag record --all` killed with SIGKILL leaves a bag that info and rosbags read."""
    env = child_env()
    talker = subprocess.Popen(node_command('talker', ['--ros-args', '-p', 'rate_hz:=100.0']),
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bag = tmp_path / 'killed'
    recorder = subprocess.Popen([*WELD, 'bag', 'record', '--all', '-o', str(bag),
                                 '--split-s', '1.0', '--flush-s', '0.2'],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        finished = 0
        while time.monotonic() < deadline:   # wait until a finished file and more exist
            time.sleep(0.3)
            if (bag / 'metadata.yaml').exists():
                try:
                    with Reader(bag) as reader:
                        finished = reader.message_count
                except Exception:  # noqa: BLE001 - not yet
                    finished = 0
                if finished > 20:
                    break
        assert finished > 20, recorder.stdout.read1().decode() if recorder.poll() else 'no data'
        time.sleep(0.6)
        recorder.kill()                       # SIGKILL: no cleanup runs
        recorder.wait(timeout=10)
    finally:
        _stop(talker)
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == -signal.SIGKILL
    info = bag_info(bag)
    assert info.state == 'recovered'
    assert info.message_count >= finished
    counts = {t.name: t.message_count for t in info.topics}
    assert counts.get('/chatter', 0) > 20
    with Reader(bag) as reader:               # rosbags reads it as it is...
        on_disk = sum(1 for _ in reader.messages())
    assert on_disk >= finished
    result = subprocess.run([*WELD, 'bag', 'info', str(bag)], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0 and 'NOT closed' in result.stdout
    reindexed = reindex(bag)                  # ...and all of it after reindex
    assert reindexed.message_count == info.message_count
    with Reader(bag) as reader:
        assert reader.message_count == info.message_count


def test_cli_play_into_a_subscriber_with_clock(ros_context, tmp_path):
    t0 = 1_000_000_000_000
    messages = [BagMessage('/replay/text', 'std_msgs/msg/String', t0 + i * 10_000_000,
                           serialize_message(String(data=f'profile {i}'))) for i in range(40)]
    messages.append(BagMessage('/replay/latched', 'std_msgs/msg/String', t0,
                               serialize_message(String(data='config'))))
    messages.sort(key=lambda m: m.stamp_ns)
    write_messages(tmp_path / 'bag', messages,
                   qos={'/replay/text': [make_qos(depth=100)],
                        '/replay/latched': [make_qos(transient_local=True, depth=1)]})
    node = Node('bag_test_listener', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received, clocks, latched = [], [], []
    from rclpy.qos import QoSProfile
    node.create_subscription(String, '/replay/text', lambda m: received.append(m.data),
                             QoSProfile(depth=100))
    node.create_subscription(String, '/replay/latched', lambda m: latched.append(m.data),
                             LATCHED_QOS)
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), STATE_QOS)
    player = subprocess.Popen([*WELD, 'bag', 'play', str(tmp_path / 'bag'), '--rate', '4',
                               '--clock', '--wait-for-subscribers', '15'],
                              env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        _spin_until(executor, lambda: len(received) >= 40 and latched, 40.0)
        player.wait(timeout=20)
        # /clock and the text topic are separate subscriptions: drain what is still queued.
        _spin_until(executor, lambda: clocks and max(clocks) == t0 + 39 * 10_000_000, 5.0)
    finally:
        if player.poll() is None:
            player.kill()
        executor.shutdown()
        node.destroy_node()
    output = player.stdout.read().decode()
    assert player.returncode == 0, output
    assert received == [f'profile {i}' for i in range(40)]
    assert latched == ['config']
    assert clocks and min(clocks) >= t0 and max(clocks) == t0 + 39 * 10_000_000
    assert clocks == sorted(clocks)


def test_play_errors_are_clear(tmp_path):
    result = subprocess.run([*WELD, 'bag', 'play', str(tmp_path / 'none')], env=child_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and 'no bag at' in result.stderr
    assert 'Traceback' not in result.stderr
