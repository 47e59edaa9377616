"""Bag benchmark: PointCloud2 (1280 points) messages per second recorded.

1. writer: serialized profiles into BagWriter (our crash-safe writer, 1 s flushes)
   against rosbags' own MCAP Writer, same bytes, same process;
2. graph: a publisher process sends profiles as fast as it can (SENSOR_QOS) for
   a few seconds while BagRecorder records them in this process over DDS.

Run: .venv/bin/python bench/bench_bag.py [--count N] [--seconds S]; prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))

import numpy as np  # noqa: E402

POINTS = 1280


def _cloud_bytes() -> bytes:
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message

    from weld_core.conversions import profile_to_pointcloud2
    x = np.linspace(-50.0, 50.0, POINTS)
    z = 100.0 + np.abs(x) * 0.3
    return serialize_message(profile_to_pointcloud2(x, z, Time(sec=1, nanosec=0)))


def bench_writer(count: int, folder: Path) -> dict:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from weld_bringup.bag import BagWriter, bag_info, make_qos
    data = _cloud_bytes()
    topic, msgtype = '/scancontrol_pointcloud', 'sensor_msgs/msg/PointCloud2'
    start = time.perf_counter()
    with BagWriter(folder / 'ours', flush_s=1.0, split_s=10.0) as bag:
        bag.add_topic(topic, msgtype, [make_qos(reliable=False)])
        for i in range(count):
            bag.write(topic, 1_000_000_000 + i * 1_000_000, data)
    ours_s = time.perf_counter() - start
    assert bag_info(folder / 'ours').message_count == count
    typestore = get_typestore(Stores.ROS2_JAZZY)
    start = time.perf_counter()
    with Writer(folder / 'rosbags', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(topic, msgtype, typestore=typestore)
        for i in range(count):
            writer.write(connection, 1_000_000_000 + i * 1_000_000, data)
    rosbags_s = time.perf_counter() - start
    return {'messages': count, 'message_bytes': len(data),
            'bagwriter_msgs_per_s': count / ours_s, 'rosbags_writer_msgs_per_s': count / rosbags_s,
            'bagwriter_over_rosbags': rosbags_s / ours_s,
            'bagwriter_mb_per_s': count * len(data) / ours_s / 1e6}


PUBLISHER = r'''
import sys, time
import rclpy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2
from weld_core.qos import SENSOR_QOS
data = bytes.fromhex(sys.stdin.readline().strip())
seconds = float(sys.argv[1])
rate_hz = float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('bench_profile_publisher')
pub = node.create_publisher(PointCloud2, '/scancontrol_pointcloud', SENSOR_QOS)
deadline = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(1.0)
n = 0
start = time.monotonic()
while time.monotonic() - start < seconds:
    pub.publish(data)
    n += 1
    if rate_hz > 0:
        pause = start + n / rate_hz - time.monotonic()
        if pause > 0:
            time.sleep(pause)
elapsed = time.monotonic() - start
print(n, elapsed, flush=True)
time.sleep(1.0)
node.destroy_node(); rclpy.try_shutdown()
'''


def bench_graph(seconds: float, folder: Path, rate_hz: float, name: str) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from conftest import child_env, isolated_ros_env
    from weld_bringup.recorder import BagRecorder
    isolated_ros_env()
    data = _cloud_bytes()
    rclpy.init()
    node = rclpy.create_node('bench_bag_recorder')
    recorder = BagRecorder(node, folder / name, topics=['/scancontrol_pointcloud'],
                           discovery_period_s=0.2)
    recorder.start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    publisher = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(seconds), str(rate_hz)],
                                 env=child_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 text=True)
    publisher.stdin.write(data.hex() + '\n')
    publisher.stdin.flush()
    first = last = None
    count_at_first = 0
    while publisher.poll() is None:
        executor.spin_once(timeout_sec=0.01)
        n = recorder.message_count
        if n and first is None:
            first, count_at_first = time.monotonic(), n
        if first is not None and n > count_at_first:
            last = time.monotonic()
    for _ in range(50):
        executor.spin_once(timeout_sec=0.01)
    sent, sent_s = publisher.stdout.read().split()[:2]
    info = recorder.stop()
    node.destroy_node()
    rclpy.try_shutdown()
    recorded = info.message_count
    return {'publisher_rate_hz': rate_hz or 'max', 'published': int(sent), 'publish_msgs_per_s': int(sent) / float(sent_s),
            'recorded': recorded, 'recorded_fraction': recorded / max(1, int(sent)),
            'recorded_msgs_per_s': (recorded - count_at_first) / max(1e-9, (last or 0) - (first or 0))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--count', type=int, default=20000)
    parser.add_argument('--seconds', type=float, default=5.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        result = {'date': time.strftime('%Y-%m-%d'), 'machine': f'{platform.node()} '
                  f'{os.cpu_count()} cpu {platform.processor() or platform.machine()}',
                  'points_per_profile': POINTS,
                  'writer': bench_writer(args.count, Path(tmp)),
                  'graph_1000hz': bench_graph(args.seconds, Path(tmp), 1000.0, 'g1000'),
                  'graph_flood': bench_graph(args.seconds, Path(tmp), 0.0, 'gmax')}
    print(json.dumps(result, indent=2))


if __name__ == '__main__':
    main()
