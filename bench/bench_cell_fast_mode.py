"""Fast mode of the whole simulated cell: sim time over wall time while it welds and scans (JSON).

    .venv/bin/python bench/bench_cell_fast_mode.py [--robot-rt-priority 50] [--weld-mm 300] [--cell-only]
        [-p NODE.PARAM:=VALUE]

``config/graphs/sim.yaml`` as the main job brings it up (each node its own
process; sim time waits for laser_profiler's answers to the profiles), without
the job's nodes (localiser, touch sensing, compensation, planner, sequencer)
and without the job's real-time cap while moving: sim_cell, rsi_bridge and
laser_profiler. On joint 1 of the paper's scene this process then runs what
a job does between two re-scans:

* weld: the planned root pass (the planner on the true groove, the paper's
  procedure) as the sequencer welds it, one move with the arc on (switched in
  the RSI datagrams), weaving along ``--weld-mm`` of the seam: sim_cell's
  welder deposits metal every ``welder.deposit_every_n_cycles`` RSI cycles at
  the controller's true TCP;
* scan: the measuring scan of the whole joint (sim_cell's profiler takes 25
  profiles per sim second, laser_profiler extracts each one).

``--cell-only`` measures the simulated cell itself (sim_cell) with the RSI
bridge as its only client: laser_profiler is left out, and the scan phase
is the same motion (the approach, both legs at 5 mm/s) with the profile
transfer on, every profile rendered and published with no consumer.

Per phase: sim time over wall time between the first and the last of
sim_cell's 5 Hz ``/sim/rsi_status`` messages inside the phase (this process
takes nothing faster than the bridge's 20 Hz ``/rsi/state``, so it adds little
load), the late RSI replies, and the CPU
each node's process spent per second of sim time (from /proc, independent of
the machine's load). ``moving``: the same over the status intervals in which
the bridge's ``/rsi/state`` (20 Hz wall) said a move ran throughout. Between
moves the resting controller runs at most ``rest_real_time_factor`` (1 in
the graph: as on a real cell) times the wall clock, so the whole phase's
figure is below what the cell does moving; ``-p
sim_cell.rest_real_time_factor:=0`` lets it cycle at the RSI pair's own speed
at rest too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))

from bench_fast_mode import children, cpu_s  # noqa: E402
from conftest import child_env, isolated_ros_env  # noqa: E402

GRAPH = REPO / 'config' / 'graphs' / 'sim.yaml'
SCENE = REPO / 'config' / 'scenes' / 'paper_three_joints.yaml'
WPS = REPO / 'config' / 'wps' / 'paper_table_3_8.yaml'
JOB_NODES = ('qr_localizer', 'touch_sensing', 'angle_compensation', 'multipass_planner',
             'sequencer')


def _wait(future, timeout_s: float):
    end = time.monotonic() + timeout_s
    while not future.done():
        if time.monotonic() > end:
            raise TimeoutError(f'no answer within {timeout_s:.0f} s')
        time.sleep(0.01)
    return future.result()


class StatusWatch:
    """sim_cell's ``/sim/rsi_status`` (5 Hz wall): (sim s, wall s, delay) samples;
    the bridge's ``/rsi/state`` (20 Hz wall): (wall s, moving) samples."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, float, int]] = []
        self.moving: list[tuple[float, bool]] = []
        self._lock = threading.Lock()

    def on_status(self, msg) -> None:
        status = json.loads(msg.data)
        with self._lock:
            self.samples.append((status['sim_time_s'], time.monotonic(), status['delay']))

    def on_robot_state(self, msg) -> None:
        with self._lock:
            self.moving.append((time.monotonic(), bool(msg.moving)))

    def _moving_throughout(self, wall0: float, wall1: float) -> bool:
        # from the state just before the interval (20 Hz: at most 50 ms old) to its end
        states = [m for w, m in self.moving if wall0 - 0.06 <= w <= wall1]
        return bool(states) and all(states)

    def window(self, wall_start: float, wall_end: float) -> dict:
        """Sim over wall time between the first and the last sample inside a wall window."""
        with self._lock:
            inside = [s for s in self.samples if wall_start <= s[1] <= wall_end]
        if len(inside) < 2:
            return {'real_time_factor': None, 'note': 'fewer than 2 status samples'}
        (sim0, wall0, delay0), (sim1, wall1, delay1) = inside[0], inside[-1]
        row = {'sim_s': round(sim1 - sim0, 3), 'wall_s': round(wall1 - wall0, 3),
               'real_time_factor': round((sim1 - sim0) / (wall1 - wall0), 2),
               'late_replies': delay1 - delay0}
        with self._lock:
            pairs = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(inside, inside[1:])
                     if self._moving_throughout(a[1], b[1])]
        moving_sim_s, moving_wall_s = sum(p[0] for p in pairs), sum(p[1] for p in pairs)
        if moving_wall_s > 0:
            row['moving'] = {'sim_s': round(moving_sim_s, 3), 'wall_s': round(moving_wall_s, 3),
                             'real_time_factor': round(moving_sim_s / moving_wall_s, 2)}
        return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--robot-rt-priority', type=int, default=50,
                        help="sim_cell's controller thread at SCHED_FIFO (0: normal)")
    parser.add_argument('--weld-mm', type=float, default=300.0,
                        help='length of the root pass welded, mm (the joint is 300)')
    parser.add_argument('--cap', type=float, default=0.0,
                        help="sim_cell's max_real_time_factor (0: none)")
    parser.add_argument('--cell-only', action='store_true',
                        help='the simulated cell and the RSI bridge only (no laser_profiler)')
    parser.add_argument('--log-dir', default='',
                        help='keep the nodes\' logs in this folder (default: a temporary one)')
    parser.add_argument('-p', '--param', action='append', default=[], metavar='NODE.PARAM:=VALUE',
                        help='parameter override of the graph (repeatable; VALUE is YAML)')
    args = parser.parse_args()
    extra = {}
    for item in args.param:
        key, sep, value = item.partition(':=')
        if not sep or '.' not in key:
            parser.error(f'--param {item!r}: expected NODE.PARAM:=VALUE')
        extra[key] = yaml.safe_load(value)
    isolated_ros_env()

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String

    from weld_bringup.job import above, pass_poses_in_base
    from weld_bringup.supervisor import Supervisor
    from weld_core.action_client import ThreadSafeActionClient
    from weld_core.conversions import pose_to_msg, pose_to_stamped
    from weld_core.frames import Pose
    from weld_core.qos import LATCHED_QOS, STATE_QOS
    from weld_interfaces.msg import RobotState
    from weld_interfaces.action import MoveLinear, ScanSeam
    from std_srvs.srv import SetBool

    from weld_laser.laser_profiler_node import DEFAULT_TCP_IN_SEAM, laser_lead_mm
    from weld_sim.calibration import CellCalibration
    from weld_scheduler.planner import plan_schedule
    from weld_scheduler.wps import load_procedure
    from weld_sim.scene import load_scene

    scene = load_scene(SCENE)
    joint = scene.joints[0]
    seam = joint.seam_pose
    root = plan_schedule(joint.groove, load_procedure(WPS)).passes[0]
    start, end = pass_poses_in_base(seam, root.start_pose, root.end_pose)
    # the sequencer's run-in: the arc starts 5 mm inside the seam, over the plates
    run_in = 5.0 / joint.groove.length_mm
    fraction = min(1.0 - run_in, run_in + args.weld_mm / joint.groove.length_mm)
    start, end = (Pose(start.position_mm + f * (end.position_mm - start.position_mm),
                       start.quaternion_xyzw) for f in (run_in, fraction))
    overrides = {'sim_cell.max_real_time_factor': args.cap,
                 'sim_cell.rt_priority': args.robot_rt_priority,
                 'sim_cell.start_pose': [float(v) for v in above(start, seam, 30.0).to_kuka()]}
    overrides.update(extra)

    context = Context()
    rclpy.init(context=context)
    node = Node('bench_cell_fast_mode', context=context)
    watch = StatusWatch()
    node.create_subscription(String, '/sim/rsi_status', watch.on_status, LATCHED_QOS)
    node.create_subscription(RobotState, '/rsi/state', watch.on_robot_state, STATE_QOS)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    move = ThreadSafeActionClient(node, MoveLinear, '/rsi/move_linear')
    scan = ThreadSafeActionClient(node, ScanSeam, '/laser/scan_seam')
    transfer = node.create_client(SetBool, '/scancontrol/profile_transfer')

    def move_to(target: Pose, speed_mm_s: float, weave_mm: float = 0.0, weave_hz: float = 0.0,
                arc=None) -> str:
        goal = MoveLinear.Goal(target=pose_to_stamped(target, 'base', node.get_clock().now().to_msg()),
                               speed=speed_mm_s * 1e-3, acceleration=0.5,
                               weave_width=weave_mm * 1e-3,
                               weave_frequency=weave_hz if weave_mm > 0 else 0.0,
                               weave_pattern='sine' if weave_mm > 0 else '')
        if arc is not None:
            goal.arc_on = True
            goal.wire_feed_speed = arc.wire_feed_mm_s * 1e-3
            goal.current, goal.voltage = arc.current_a, arc.voltage_v
        axis = seam.rotation[:, 0]
        goal.weave_axis.x, goal.weave_axis.y, goal.weave_axis.z = (float(v) for v in axis)
        result = _wait(_wait(move.send_goal_async(goal), 30).get_result_async(), 1800).result
        if not result.success:
            raise RuntimeError(f'move failed: {result.message}')
        return (f'arc on {root.wire_feed_mm_s:.1f} mm/s, {root.current_a:.0f} A, '
                f'{root.voltage_v:.1f} V' if arc is not None else '')

    phases: dict[str, dict] = {}
    wall_total = time.monotonic()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            skip = JOB_NODES + (('laser_profiler',) if args.cell_only else ())
            log_dir = Path(args.log_dir) if args.log_dir else Path(tmp) / 'logs'
            supervisor = Supervisor(GRAPH, overrides=overrides, skip=skip,
                                    log_dir=log_dir, output=None, env=child_env())
            with supervisor:
                supervisor.wait_until_ready(
                    topics=['/clock', '/rsi/tcp_pose', '/scancontrol_pointcloud'],
                    services=['/scancontrol/profile_transfer'],
                    actions=['/rsi/move_linear'] + ([] if args.cell_only
                                                    else ['/laser/scan_seam']),
                    timeout_s=180)
                assert move.wait_for_server(timeout_sec=30)
                assert args.cell_only or scan.wait_for_server(timeout_sec=30)
                # a request sent before the client matched the server is lost
                assert transfer.wait_for_service(timeout_sec=30)
                pids = dict(supervisor.pids)
                for child in children(pids['rsi_bridge']):
                    pids['rsi_bridge loop'] = child

                def phase(name: str, run) -> None:
                    cpu0 = {n: cpu_s(p) for n, p in pids.items()}
                    wall0 = time.monotonic()
                    note = run()
                    wall1 = time.monotonic()
                    cpu1 = {n: cpu_s(p) for n, p in pids.items()}
                    row = watch.window(wall0, wall1)
                    if row.get('sim_s'):
                        # the phase's sim time, from the rate inside the status window
                        sim_s = row['real_time_factor'] * (wall1 - wall0)
                        row['cpu_s_per_sim_s'] = {n: round((cpu1[n] - cpu0[n]) / sim_s, 4)
                                                  for n in pids}
                    row['phase_wall_s'] = round(wall1 - wall0, 2)
                    row['note'] = note
                    phases[name] = row

                move_to(start, 20.0)
                phase('weld', lambda: move_to(end, root.travel_speed_mm_s, root.weave_width_mm,
                                              root.weave_frequency_hz, arc=root))
                move_to(above(end, seam, 30.0), 20.0)
                scan_frame = seam @ Pose(np.array([0.0, -20.0, 0.0]))

                def measuring_scan() -> str:
                    goal = ScanSeam.Goal(joint_sequence=joint.sequence,
                                         seam_frame=pose_to_msg(scan_frame),
                                         scan_length=(joint.groove.length_mm + 40.0) * 1e-3,
                                         speed=5.0e-3, profile_spacing=0.0)
                    result = _wait(_wait(scan.send_goal_async(goal), 60).get_result_async(),
                                   1800).result
                    return (f'{"ok" if result.success else "FAILED"}: {len(result.profiles)} '
                            f'profiles, length {result.features.length * 1e3:.2f} mm '
                            f'(true {joint.groove.length_mm:g}); {result.message}')

                def streaming_scan() -> str:
                    # laser_profiler's motion for the same goal with its default TCP in the
                    # seam (through the true mount, not its nominal one: mm apart)
                    tcp_in_seam = Pose.from_kuka(*DEFAULT_TCP_IN_SEAM)
                    lead = laser_lead_mm(tcp_in_seam, CellCalibration().hand_laser)
                    length = joint.groove.length_mm + 40.0
                    first, last = (scan_frame @ Pose(np.array([0.0, y - lead, 0.0])) @ tcp_in_seam
                                   for y in (0.0, length))
                    move_to(first, 20.0)
                    for on in (True, False):
                        if not _wait(transfer.call_async(SetBool.Request(data=on)), 30).success:
                            raise RuntimeError('profile transfer switch refused')
                        if on:
                            move_to(last, 5.0)
                            move_to(first, 5.0)
                    return f'profile transfer on over both legs of {length:g} mm, no consumer'

                phase('scan', streaming_scan if args.cell_only else measuring_scan)
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    print(json.dumps({
        'bench': 'cell_fast_mode', 'date': time.strftime('%Y-%m-%d %H:%M:%S'),
        'machine': f'{platform.node()} {os.cpu_count()} cpu {platform.machine()}',
        'load_average_1min': round(os.getloadavg()[0], 2),
        'robot_rt_priority': args.robot_rt_priority, 'cap': args.cap, 'params': extra,
        'nodes': 'cell only (no laser_profiler)' if args.cell_only else 'cell and laser_profiler',
        'root_pass': {'travel_speed_mm_s': root.travel_speed_mm_s,
                      'weave_mm': root.weave_width_mm, 'weave_hz': root.weave_frequency_hz,
                      'welded_mm': round((fraction - run_in) * joint.groove.length_mm, 1)},
        'phases': phases, 'wall_s': round(time.monotonic() - wall_total, 1)}, indent=2))


if __name__ == '__main__':
    main()
