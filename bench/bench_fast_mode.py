"""Fast mode: how much faster than real time the simulated cell runs on this machine.

sim_cell (fast_mode, no real-time cap) and rsi_bridge run as their own
processes, as in a job; this process sends a long weaving move over the
``/rsi/move_linear`` action and watches ``/clock``. The ratio is sim time /
wall time over the move: sim time = the move's planned cycles (the bridge steps
one per cycle), wall time = goal accepted to result; sim_cell's 5 Hz
/sim/rsi_status gives a coarse cross-check (the bench adds no /clock load).
Beside it, in the same run: the CPU each process spends per cycle (from /proc,
independent of the machine's load) and a bare Python UDP ping-pong between two
processes, the floor of any two-process RSI exchange here. Without
``--with-sensors`` sim_cell's profiler transfer is off (its welder reports its
state all the same, and its camera is triggered only); with it, the profiler
streams at ``--profiler-hz`` (no consumer answers: sim time does not wait for
one) and the camera free-runs at ``--camera-hz`` (0: triggered only).
Prints JSON.

    .venv/bin/python bench/bench_fast_mode.py [--cycle-ms 4] [--with-sensors]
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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))

CONFIG = REPO / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml'


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


PING_PONG = '''
import socket, sys, time
a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); a.bind(("127.0.0.1", 0))
if sys.argv[1] == "echo":
    print(a.getsockname()[1], flush=True)
    while True:
        data, address = a.recvfrom(65536)
        a.sendto(data, address)
port, seconds = int(sys.argv[2]), float(sys.argv[3])
payload = b"x" * 470
n, end = 0, time.monotonic() + seconds
while time.monotonic() < end:
    a.sendto(payload, ("127.0.0.1", port)); a.recvfrom(65536); n += 1
print(n / seconds, flush=True)
'''


def ping_pong_floor(seconds: float = 3.0) -> float:
    """Round trips per second of two bare Python processes over UDP (the same load)."""
    echo = subprocess.Popen([sys.executable, '-c', PING_PONG, 'echo'], stdout=subprocess.PIPE,
                            text=True)
    try:
        port = int(echo.stdout.readline())
        out = subprocess.run([sys.executable, '-c', PING_PONG, 'ping', str(port), str(seconds)],
                             capture_output=True, text=True, check=True).stdout
        return float(out)
    finally:
        echo.kill()
        echo.wait()


def cpu_s(pid: int) -> float:
    """CPU time (user + system) of a process so far, s."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{task}/children') as f:
            out += [int(v) for v in f.read().split()]
    return out


def node(module: str, *parameters: str) -> subprocess.Popen:
    args = [sys.executable, '-m', module, '--ros-args', '--log-level', 'warn']
    for p in parameters:
        args += ['-p', p]
    return subprocess.Popen(args, cwd=str(REPO), env=dict(os.environ, PYTHONUNBUFFERED='1'),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> None:
    from conftest import isolated_ros_env
    isolated_ros_env()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycle-ms', type=int, default=4, choices=(4, 12))
    parser.add_argument('--length-mm', type=float, default=200.0)
    parser.add_argument('--speed-mm-s', type=float, default=2.5)
    parser.add_argument('--with-sensors', action='store_true',
                        help="sim_cell's profiler streams (and its camera free-runs at "
                             "--camera-hz)")
    parser.add_argument('--profiler-hz', type=float, default=100.0,
                        help='profile rate in sim time with --with-sensors, Hz')
    parser.add_argument('--camera-hz', type=float, default=0.0,
                        help='camera frame rate in sim time with --with-sensors, Hz (0: '
                             'triggered only; 5 MP frames)')
    parser.add_argument('--bridge-sim-time', default='false', choices=('true', 'false'),
                        help='false (default): the bridge stamps from IPOC, no /clock subscription')
    parser.add_argument('--clock-every', type=int, default=5, help='as config/graphs/sim.yaml')
    parser.add_argument('--pose-every', type=int, default=5, help='as config/graphs/sim.yaml')
    parser.add_argument('--joints-every', type=int, default=5, help='as config/graphs/sim.yaml')
    parser.add_argument('--robot-rt-priority', type=int, default=0,
                        help="sim_cell's controller thread at SCHED_FIFO (0: normal)")
    parser.add_argument('--bridge-rt-priority', type=int, default=50,
                        help="the bridge's loop process at SCHED_FIFO (the node's default)")
    args = parser.parse_args()

    import rclpy
    from weld_core.action_client import ThreadSafeActionClient
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from weld_core.conversions import pose_to_stamped
    from weld_core.frames import Pose
    from weld_core.qos import LATCHED_QOS
    from weld_interfaces.action import MoveLinear

    floor_hz = ping_pong_floor()
    port = free_port()
    processes = [
        node('weld_rsi_bridge.rsi_bridge_node', f'rsi_config:={CONFIG}', f'port:={port}',
             'bind_ip:=127.0.0.1', f'cycle_ms:={args.cycle_ms}', f'use_sim_time:={args.bridge_sim_time}',
             f'stamp_from_ipoc:={"true" if args.bridge_sim_time == "false" else "false"}',
             f'pose_publish_every_n:={args.pose_every}', f'rt_priority:={args.bridge_rt_priority}'),
        node('weld_sim.sim_cell_node', f'rsi_config:={CONFIG}', 'fast_mode:=true',
             'pc_ip:=127.0.0.1', f'pc_port:={port}', f'cycle_ms:={args.cycle_ms}',
             f'pose_every_n_cycles:={args.pose_every}', f'clock_every_n_cycles:={args.clock_every}',
             f'joints_every_n_cycles:={args.joints_every}', f'rt_priority:={args.robot_rt_priority}',
             f'profiler.transfer_on_start:={"true" if args.with_sensors else "false"}',
             f'profiler.rate_hz:={args.profiler_hz}',
             f'camera.rate_hz:={args.camera_hz if args.with_sensors else 0.0}'),
    ]
    sensors = ['welder']
    if args.with_sensors:
        sensors.append(f'profiler {args.profiler_hz:g} Hz')
        if args.camera_hz > 0:
            sensors.append(f'camera {args.camera_hz:g} Hz')
    rclpy.init()
    client = rclpy.create_node('bench_fast_mode')
    clock = {'first': None, 'last': None}

    def on_status(msg):
        # sim_cell's own status (5 Hz): watching /clock here would load the machine.
        status = json.loads(msg.data)
        t = (status['sim_time_s'], time.monotonic())
        previous = clock.get('status')
        if previous is not None and status['cycles'] > previous['cycles'] + 10 and \
                status['delay'] == previous['delay']:
            clock['connected'] = True         # cycles answered: the bridge is in step
        clock['status'] = status
        if clock['first'] is None:
            clock['first'] = t
        clock['last'] = t

    client.create_subscription(String, '/sim/rsi_status', on_status, LATCHED_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    action = ThreadSafeActionClient(client, MoveLinear, '/rsi/move_linear')
    try:
        deadline = time.monotonic() + 30
        while (not clock.get('connected') or not action.server_is_ready()) and \
                time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        for _ in range(5):                 # the bridge has its first state (its start pose)
            executor.spin_once(timeout_sec=0.1)
        target = Pose.from_kuka(350.0, 200.0 + args.length_mm, 150.0, 0.0, 90.0, 0.0)
        goal = MoveLinear.Goal(target=pose_to_stamped(target, 'base', client.get_clock().now().to_msg()),
                               speed=args.speed_mm_s / 1000.0, acceleration=0.5,
                               weave_width=0.003, weave_frequency=1.5, weave_pattern='sine')
        # The move's sim duration is its planned cycles (the bridge steps one per cycle).
        from weld_core.frames import kuka_abc_to_matrix
        from weld_rsi_bridge.trajectory import LinearMove, WeaveSpec
        rotation = kuka_abc_to_matrix(0.0, 90.0, 0.0)
        planned = LinearMove(rotation, [350.0, 200.0, 150.0], rotation,
                             [350.0, 200.0 + args.length_mm, 150.0], args.speed_mm_s, 500.0,
                             args.cycle_ms / 1000.0, 60.0, WeaveSpec(3.0, 1.5, 'sine'))
        planned_sim_s = planned._n * args.cycle_ms / 1000.0
        future = action.send_goal_async(goal)
        while not future.done():
            executor.spin_once(timeout_sec=0.005)
        handle = future.result()
        wall_start = time.monotonic()
        start = clock['last']
        pids = {'sim_cell': processes[1].pid, 'rsi_bridge node': processes[0].pid}
        for child in children(processes[0].pid):
            pids['rsi_bridge loop process'] = child
        cpu_start = {name: cpu_s(pid) for name, pid in pids.items()}
        result_future = handle.get_result_async()
        while not result_future.done():
            executor.spin_once(timeout_sec=0.005)
        wall_end = time.monotonic()
        end = clock['last']
        cpu_end = {name: cpu_s(pid) for name, pid in pids.items()}
        result = result_future.result().result
        sim_s, wall_s = planned_sim_s, wall_end - wall_start
        print(json.dumps({
            'bench': 'fast_mode', 'date': time.strftime('%Y-%m-%d %H:%M:%S'),
            'machine': f'{platform.node()} {os.cpu_count()} cpu {platform.machine()}',
            'load_average_1min': round(os.getloadavg()[0], 2),
            'cycle_ms': args.cycle_ms, 'clock_every_n_cycles': args.clock_every,
            'pose_every_n_cycles': args.pose_every, 'bridge_rt_priority': args.bridge_rt_priority,
            'robot_rt_priority': args.robot_rt_priority, 'joints_every_n_cycles': args.joints_every, 'bridge_use_sim_time': args.bridge_sim_time,
            'nodes': ['sim_cell', 'rsi_bridge'], 'sim_cell_devices': sensors,
            'move': {'length_mm': args.length_mm, 'speed_mm_s': args.speed_mm_s,
                     'weave_mm': 3.0, 'success': result.success,
                     "final_error_mm": round(result.position_error * 1000.0, 6),
                     "final_y_mm": round(result.final_pose.pose.position.y * 1000.0, 3),
                     "message": result.message},
            'sim_time_s': round(sim_s, 3), 'wall_time_s': round(wall_s, 3),
            'real_time_factor': round(sim_s / wall_s, 2),
            # Cross-check from sim_cell's 5 Hz status (sim time and its arrival, coarse).
            'status_real_time_factor': round((end[0] - start[0]) / max(1e-9, end[1] - start[1]), 2),
            # Load-independent: CPU each process spends per RSI cycle.
            'cpu_us_per_cycle': {name: round((cpu_end[name] - cpu_start[name]) /
                                             (sim_s / (args.cycle_ms / 1000.0)) * 1e6, 1)
                                 for name in pids},
            # Same run, same load: two bare Python processes ping-ponging 470-byte datagrams.
            'bare_ping_pong_round_trips_per_s': round(floor_hz),
            'bare_ping_pong_real_time_factor': round(floor_hz * args.cycle_ms / 1000.0, 1),
            'ratio_to_bare_ping_pong': round(sim_s / wall_s / (floor_hz * args.cycle_ms / 1000.0), 3)},
            indent=2))
    finally:
        client.destroy_node()
        rclpy.try_shutdown()
        for p in processes:
            p.terminate()
        for p in processes:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == '__main__':
    main()
