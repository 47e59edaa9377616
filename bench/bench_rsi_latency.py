"""RSI reply latency of rsi_bridge against the simulated controller, beside a bare UDP echo.

The controller side runs here (the RSI logic of weld_sim.rsi_robot on a 4 ms
wall-clock schedule, timing each reply); the bridge runs as its own processes
(the real ``rsi_bridge`` node, publishing /rsi/tcp_pose every cycle, and its
RSI loop process), twice: with ``rt_priority`` 0 (normal scheduling) and 50
(SCHED_FIFO, the default where permitted). The
floor is a bare Python UDP echo process measured the same way in the same run,
alternating with the bridge in 5 s chunks so that both see the same load.
Both are measured idle and with the other core loaded by a busy-loop process.

Reported per run: p50, p99, p99.9, max (ms), replies later than 4 ms, late
cycles (no reply before the next datagram), and RSI timeouts (100 late cycles
in a row, KSS29002). Prints JSON.

    .venv/bin/python bench/bench_rsi_latency.py [--duration 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from weld_rsi_bridge.protocol import load_rsi_config  # noqa: E402
from weld_sim.rsi_robot import RsiRobot  # noqa: E402

CONFIG = REPO / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml'
CYCLE_S = 0.004
TIMEOUT = 100

ECHO = '''
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, address = s.recvfrom(65536)
    s.sendto(data, address)
'''


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def measure(port: int, duration_s: float, echo: bool) -> dict:
    """Run the controller side for ``duration_s`` at 250 Hz against 127.0.0.1:port."""
    robot = RsiRobot(load_rsi_config(CONFIG), (350.0, 200.0, 150.0, 0.0, 90.0, 0.0),
                     timeout_cycles=10 ** 9)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    latencies = []
    late = timeouts = late_in_row = 0
    # Warm-up: let the bridge lock on and discovery settle.
    warmup_end = time.monotonic() + 0.5
    next_send = time.monotonic()
    end = warmup_end + duration_s
    while True:
        now = time.monotonic()
        if now >= end:
            break
        data = robot.datagram()
        sent = time.perf_counter()
        sock.sendto(data, ('127.0.0.1', port))
        next_send += CYCLE_S
        if next_send < now - CYCLE_S:
            next_send = now + CYCLE_S
        answered = None
        while True:
            remaining = next_send - time.monotonic()
            if remaining <= 0:
                break
            sock.settimeout(remaining)
            try:
                reply, _ = sock.recvfrom(65536)
            except TimeoutError:
                break
            arrived = time.perf_counter()      # before checking it: the floor checks nothing
            if echo:
                ok = reply == data
            else:
                ok = robot.offer_reply(reply) == 'accepted'
            if ok and answered is None:
                answered = arrived - sent
        robot.end_cycle()
        if now < warmup_end:
            continue
        if answered is None:
            late += 1
            late_in_row += 1
            if late_in_row == TIMEOUT:
                timeouts += 1
        else:
            late_in_row = 0
            latencies.append(answered)
    sock.close()
    lat_ms = np.array(latencies if latencies else [np.inf]) * 1e3
    return {
        '_latencies_ms': lat_ms,
        'load_average_1min_at_end': round(os.getloadavg()[0], 2),
        'cycles': int(len(latencies) + late),
        'p50_ms': round(float(np.percentile(lat_ms, 50)), 4),
        'p99_ms': round(float(np.percentile(lat_ms, 99)), 4),
        'p99_9_ms': round(float(np.percentile(lat_ms, 99.9)), 4),
        'max_ms': round(float(lat_ms.max()), 4),
        'replies_over_4ms': int(np.sum(lat_ms > 4.0)),
        'late_cycles': int(late),
        'rsi_timeouts': int(timeouts),
    }


def wait_for_answers(port: int, timeout_s: float = 120.0) -> None:
    """Send datagrams until the bridge answers one (its start-up on a loaded machine)."""
    robot = RsiRobot(load_rsi_config(CONFIG), (350.0, 200.0, 150.0, 0.0, 90.0, 0.0),
                     timeout_cycles=10 ** 9)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        sock.settimeout(0.05)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            sock.sendto(robot.datagram(), ('127.0.0.1', port))
            try:
                sock.recvfrom(65536)
                return
            except TimeoutError:
                robot.end_cycle()
    raise RuntimeError(f'the bridge on port {port} never answered')


def start_bridge(port: int, rt_priority: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen(
        [sys.executable, '-m', 'weld_rsi_bridge.rsi_bridge_node', '--ros-args',
         '-p', f'rsi_config:={CONFIG}', '-p', f'port:={port}', '-p', 'bind_ip:=127.0.0.1',
         '-p', 'ros_timeout_s:=0.0', '-p', f'rt_priority:={rt_priority}', '--log-level', 'warn'],
        cwd=str(REPO), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def merge(chunks: list[dict]) -> dict:
    """Combine chunk statistics (raw latencies are kept in each chunk)."""
    lat = np.concatenate([c.pop('_latencies_ms') for c in chunks])
    return {
        'cycles': int(sum(c['cycles'] for c in chunks)),
        'p50_ms': round(float(np.percentile(lat, 50)), 4),
        'p99_ms': round(float(np.percentile(lat, 99)), 4),
        'p99_9_ms': round(float(np.percentile(lat, 99.9)), 4),
        'max_ms': round(float(lat.max()), 4),
        'replies_over_4ms': int(np.sum(lat > 4.0)),
        'late_cycles': int(sum(c['late_cycles'] for c in chunks)),
        'rsi_timeouts': int(sum(c['rsi_timeouts'] for c in chunks)),
        'load_average_1min': [c['load_average_1min_at_end'] for c in chunks],
    }


def run(duration_s: float, chunk_s: float = 5.0) -> dict:
    """Floor and bridge alternate in chunks, so both see the same machine load."""
    echo = subprocess.Popen([sys.executable, '-c', ECHO], stdout=subprocess.PIPE, text=True)
    echo_port = int(echo.stdout.readline())
    # The bridge twice: its loop process with normal scheduling, and at SCHED_FIFO 50
    # (the node's default where permitted).
    ports = {'rsi_bridge': free_port(), 'rsi_bridge_sched_fifo': free_port()}
    bridges = [start_bridge(ports['rsi_bridge'], 0),
               start_bridge(ports['rsi_bridge_sched_fifo'], 50)]
    for port in ports.values():
        wait_for_answers(port)
    time.sleep(1.0)
    results = {}
    try:
        for load in ('idle', 'loaded'):
            burner = None
            if load == 'loaded':
                burner = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                time.sleep(0.5)
            chunks = {'udp_echo_floor': [], **{name: [] for name in ports}}
            try:
                for _ in range(max(1, round(duration_s / chunk_s))):
                    chunks['udp_echo_floor'].append(measure(echo_port, chunk_s, echo=True))
                    for name, port in ports.items():
                        chunks[name].append(measure(port, chunk_s, echo=False))
            finally:
                if burner is not None:
                    burner.kill()
                    burner.wait()
            results[load] = {name: merge(c) for name, c in chunks.items()}
            floor = results[load]['udp_echo_floor']['p99_ms']
            results[load]['p99_ratio_to_floor'] = {
                name: round(results[load][name]['p99_ms'] / floor, 3) for name in ports}
    finally:
        for p in (*bridges, echo):
            p.terminate()
            p.wait(timeout=10)
    return results


def main() -> None:
    sys.path.insert(0, str(REPO / 'test'))
    from conftest import isolated_ros_env       # a free, localhost-only ROS domain
    isolated_ros_env()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=60.0, help='seconds per measurement')
    args = parser.parse_args()
    results = run(args.duration)
    print(json.dumps({'bench': 'rsi_latency', 'date': time.strftime('%Y-%m-%d %H:%M:%S'),
                      'machine': f'{platform.node()} {os.cpu_count()} cpu {platform.machine()}',
                      'cycle_ms': CYCLE_S * 1e3, 'duration_s_each': args.duration,
                      'results': results}, indent=2))


if __name__ == '__main__':
    main()
