"""Touch height against the simulation's truth: a guarded move in the RSI loop against step-then-read.

The bridge's RSI loop (``RsiServer`` + ``RsiController`` with the welder's
channels) and the simulated controller (``RsiRobot`` in fast mode) exchange
real UDP datagrams; the controller's I/O is wired to the simulated cell's
world (``CellWorld`` through ``WiredCell``, as ``sim_cell`` wires it), so the
touch input is the world's touch model sampled at each datagram. No ROS: DDS
does not take part in a guarded stop, which happens inside the loop.

For each of ``--placements`` random points on the plate of the short joint
(across the seam on either plate's top, 2-25 mm from the groove's edge, and
along it 10 mm or more inside its ends) the torch, pointing
down, probes from 8-12 mm above the plate:

* **guarded** at 5, 10 and 20 mm/s: one move down that the loop stops in the
  cycle whose datagram reports the touch; the touch height is the TCP of that
  cycle;
* **step-then-read** (the paper's Algorithm 1 as written, ``search_mode:
  steps``): 3 mm steps, the touch read after each; evaluated on the same
  world's touch model at each step's end pose (the input a state message after
  the step reports), without the moves.

The truth is where the wire first touches along the probe line (bisection of
the world's touch model to 1e-6 mm). Error = truth height - touch height (how
far past the first contact the torch stood); max and RMS over all placements,
none left out. Prints JSON.

Usage:
    python bench/bench_touch.py [--placements 200] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from weld_core.frames import Pose, homogeneous, matrix_to_kuka_abc  # noqa: E402
from weld_rsi_bridge.controller import RsiController  # noqa: E402
from weld_rsi_bridge.protocol import load_rsi_config  # noqa: E402
from weld_rsi_bridge.udp_server import SWITCH_INTERVAL_S, RsiServer  # noqa: E402
from weld_rsi_bridge.welder_channels import load_welder_channels  # noqa: E402
from weld_sim.calibration import config_dir, load_cell  # noqa: E402
from weld_sim.cell_world import CellWorld, WiredCell  # noqa: E402
from weld_sim.rsi_robot import CorrectionLimits, RsiRobot, RsiRobotLoop  # noqa: E402
from weld_sim.scene import load_scene  # noqa: E402

SPEEDS_MM_S = (5.0, 10.0, 20.0)
STEP_MM = 3.0
CYCLE_S = 0.004
# the torch pointing down in {S}, travelling along +Y of {S} (as the cell world tests)
TORCH_IN_SEAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


def _frame(pose: Pose) -> tuple[float, ...]:
    return (*pose.position_mm.tolist(), *matrix_to_kuka_abc(pose.rotation))


def _tcp(joint, x_mm: float, y_mm: float, z_mm: float) -> Pose:
    return Pose.from_matrix(joint.seam_pose.to_matrix()
                            @ homogeneous(TORCH_IN_SEAM, [x_mm, y_mm, z_mm]))


def _first_contact_z(world: CellWorld, joint, x_mm: float, y_mm: float, z_hi: float) -> float:
    """Height of {S} at which the wire first touches, probing down from ``z_hi`` (mm)."""
    z_lo = z_hi
    while not world.welder.touching(_tcp(joint, x_mm, y_mm, z_lo)):
        z_lo -= 1.0
    while z_hi - z_lo > 1e-6:
        mid = 0.5 * (z_hi + z_lo)
        if world.welder.touching(_tcp(joint, x_mm, y_mm, mid)):
            z_lo = mid
        else:
            z_hi = mid
    return z_lo


def _move(controller: RsiController, pose: Pose, speed_mm_s: float, touch: bool = False):
    handle = controller.plan_move(pose.rotation, pose.position_mm, speed_mm_s, 500.0)
    handle.stop_on_touch = touch
    controller.submit(('move', handle))
    if not handle.done.wait(60.0):
        raise RuntimeError('move did not finish')
    if not handle.success:
        raise RuntimeError(f'move failed: {handle.message}')
    return handle


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--placements', type=int, default=200)
    parser.add_argument('--seed', type=int, default=1)
    args = parser.parse_args()

    scene = load_scene(REPO / 'config' / 'scenes' / 'short_joint.yaml')
    joint = scene.joints[0]
    world = CellWorld(scene, load_cell(config_dir() / 'cell' / 'sim_truth'), seed=7)
    channels = load_welder_channels(REPO / 'config' / 'cell' / 'welder_io.yaml')
    config = load_rsi_config(REPO / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml')
    controller = RsiController(config, 'relative', CYCLE_S, welder=channels)
    server = RsiServer(config, controller, bind_ip='127.0.0.1', port=0, robot_ip='127.0.0.1',
                       ros_timeout_s=0.0)
    top_mm = joint.groove.thickness_mm
    start = _tcp(joint, -30.0, 60.0, top_mm + 20.0)
    robot = RsiRobot(config, _frame(start), 'relative', CYCLE_S,
                     limits=CorrectionLimits(max_offset_deg=180.0),
                     input_fields=channels.input_fields)
    wired = WiredCell(world, channels)
    loop = RsiRobotLoop(robot, ('127.0.0.1', server.port), fast_mode=True,
                        bind_address=('127.0.0.1', 0),
                        on_sample=lambda r: wired.sample(r, r.sim_time_s))
    rng = np.random.default_rng(args.seed)
    half_top = joint.groove.top_width_mm() / 2.0
    errors: dict[str, list[float]] = {f'guarded_{v:g}_mm_s': [] for v in SPEEDS_MM_S}
    errors['steps_3_mm'] = []
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    server.start()
    loop.start()
    wall_start = time.monotonic()
    try:
        while controller.snapshot.cycles < 3:
            time.sleep(0.01)
        for _ in range(args.placements):
            side = rng.choice((-1.0, 1.0))
            x_mm = side * rng.uniform(half_top + 2.0, half_top + 25.0)
            y_mm = rng.uniform(10.0, joint.groove.length_mm - 10.0)
            z_start = top_mm + rng.uniform(8.0, 12.0)
            truth = _first_contact_z(world, joint, x_mm, y_mm, z_start)
            for speed in SPEEDS_MM_S:
                _move(controller, _tcp(joint, x_mm, y_mm, z_start), 100.0)
                handle = _move(controller, _tcp(joint, x_mm, y_mm, top_mm - 10.0), speed,
                               touch=True)
                if not handle.touched:
                    raise RuntimeError(f'no touch at x {x_mm:.1f} y {y_mm:.1f} mm')
                contact = joint.seam_pose.inverse().transform_points(
                    np.array([handle.final_frame[:3]]))[0]
                errors[f'guarded_{speed:g}_mm_s'].append(truth - float(contact[2]))
            z = z_start
            while not world.welder.touching(_tcp(joint, x_mm, y_mm, z)):
                z -= STEP_MM
            errors['steps_3_mm'].append(truth - z)
            _move(controller, _tcp(joint, x_mm, y_mm, z_start + 10.0), 100.0)
    finally:
        loop.stop()
        server.shutdown(send_stop=False)
    figures = {}
    for name, values in errors.items():
        e = np.array(values)
        figures[name] = {'n': int(e.size), 'max_mm': float(e.max()), 'min_mm': float(e.min()),
                         'rms_mm': float(math.sqrt(np.mean(e ** 2))), 'mean_mm': float(e.mean())}
        if name.startswith('guarded_'):
            speed = float(name.split('_')[1])
            figures[name]['bound_mm'] = speed * CYCLE_S
    print(json.dumps({'date': time.strftime('%Y-%m-%d %H:%M'), 'placements': args.placements,
                      'seed': args.seed, 'wall_s': round(time.monotonic() - wall_start, 1),
                      'late_cycles': loop.late_cycles, 'figures': figures}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
