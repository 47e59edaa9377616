"""The main job as a benchmark: wall time, sim / wall per phase, CPU per sim second per process.

Runs ``weld demo`` (any of its arguments after ``--``), optionally beside
``--hogs N`` CPU-bound processes (the "loaded" figure), samples every
process of the graph from /proc once a second, and prints JSON:

* the outcome (job state, joints, passes), wall and sim time;
* per phase of the job (sim time from ``/job/status`` in the run's bag, wall
  time from the demo's progress lines as they are printed): sim / wall, and
  the wall time spent in it (welding = WELDING, scanning = SCANNING + COMPENSATING,
  camera = LOCALIZING, touch = TOUCH_SENSING, moves = RETRACTING, planning);
* per process (node): CPU seconds, and CPU seconds per second of sim time.

Two such outputs (idle, loaded) go to bench/compare_runs.py for the
determinism check. Not part of the test command.

Usage:
    python bench/bench_demo.py [--hogs 3] [--runs-dir DIR] [-- weld demo arguments]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from rclpy.serialization import deserialize_message

from weld_bringup.bag import read_bag
from weld_core.conversions import stamp_to_seconds
from weld_interfaces.msg import JobStatus

REPO = Path(__file__).resolve().parents[1]
PHASES = {'WELDING': 'welding', 'SCANNING': 'scanning', 'COMPENSATING': 'scanning',
          'LOCALIZING': 'camera', 'TOUCH_SENSING': 'touch', 'RETRACTING': 'moves',
          'PLANNING': 'planning'}
NODES = ('sim_cell', 'rsi_bridge', 'qr_localizer', 'touch_sensing', 'laser_profiler',
         'angle_compensation', 'multipass_planner', 'sequencer')
_TICK_S = 1.0 / os.sysconf('SC_CLK_TCK')
_PROGRESS = re.compile(r'\[\s*[\d.]+ %\]\s+([A-Z_]+)\s')      # '[ 7.1 %] WELDING  joint ...'


def _process_name(cmdline: list[str]) -> str | None:
    """The graph node (or the demo itself: recorder and job client) a command line runs."""
    text = ' '.join(cmdline)
    if 'weld_rsi_bridge.loop_process' in text:
        return 'rsi_bridge (RSI loop process)'
    for node in NODES:
        if re.search(rf'(/|\.){node}(_node)?\b', text):
            return node
    if 'weld demo' in text:
        return 'weld demo (recorder)'
    return None


class CpuSampler:
    """Cumulative CPU time of the graph's processes, sampled from /proc."""

    def __init__(self, root_pid: int) -> None:
        self.root_pid = root_pid
        self.cpu_s: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _descendants(self) -> set[int]:
        children: dict[int, list[int]] = {}
        for entry in os.listdir('/proc'):
            if entry.isdigit():
                try:
                    ppid = int(Path(f'/proc/{entry}/stat').read_text().rsplit(')', 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    continue
                children.setdefault(ppid, []).append(int(entry))
        found, todo = set(), [self.root_pid]
        while todo:
            pid = todo.pop()
            found.add(pid)
            todo.extend(children.get(pid, []))
        return found

    def _run(self) -> None:
        while not self._stop.wait(1.0):
            for pid in self._descendants():
                try:
                    cmdline = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
                    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
                except OSError:
                    continue
                name = _process_name([c.decode(errors='replace') for c in cmdline if c])
                if name is not None:
                    self.cpu_s[pid] = (name, (int(fields[11]) + int(fields[12])) * _TICK_S)

    def per_name(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, cpu in self.cpu_s.values():
            out[name] = out.get(name, 0.0) + cpu
        return out


def _durations(transitions: list[tuple[float, str]]) -> dict[str, float]:
    """Time per phase from (time, state) at each change of state, s."""
    out: dict[str, float] = {}
    for (t_a, state), (t_b, _) in zip(transitions, transitions[1:]):
        phase = PHASES.get(state)
        if phase is not None:
            out[phase] = out.get(phase, 0.0) + max(0.0, t_b - t_a)
    return out


def _changes(samples: list[tuple[float, str]]) -> list[tuple[float, str]]:
    return [sample for k, sample in enumerate(samples) if k == 0 or sample[1] != samples[k - 1][1]]


def phases(run_dir: Path, printed: list[tuple[float, str]]) -> dict[str, dict[str, float]]:
    """Sim and wall time per phase.

    Sim time from the bag's /job/status (stamped with the graph's clock); wall
    time from the demo's progress lines as this process read them (the bag's
    own stamps are sim time too).
    """
    recorded = []
    for message in read_bag(run_dir / 'bag', topics=['/job/status']):
        status = deserialize_message(bytes(message.data), JobStatus)
        recorded.append((stamp_to_seconds(status.header.stamp), status.state))
    sim = _durations(_changes(recorded))
    wall = _durations(_changes(printed))
    out = {}
    for phase in sorted(set(sim) | set(wall)):
        sim_s, wall_s = sim.get(phase, 0.0), wall.get(phase, 0.0)
        out[phase] = {'sim_s': round(sim_s, 1), 'wall_s': round(wall_s, 1),
                      'sim_over_wall': round(sim_s / wall_s, 2) if wall_s > 0 else None}
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the demo, measure, print JSON."""
    argv = sys.argv[1:] if argv is None else argv
    demo_args = argv[argv.index('--') + 1:] if '--' in argv else []
    own = argv[:argv.index('--')] if '--' in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--hogs', type=int, default=0, help='CPU-bound processes beside it')
    parser.add_argument('--runs-dir', type=Path, default=Path('/tmp/bench_demo'))
    args = parser.parse_args(own)
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    before = set(args.runs_dir.iterdir())
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.hogs)]
    load = []
    try:
        start = time.monotonic()
        demo = subprocess.Popen([str(Path(sys.executable).parent / 'weld'), 'demo',
                                 '--runs-dir', str(args.runs_dir), *demo_args],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                cwd=REPO)
        sampler = CpuSampler(demo.pid)
        sampler.start()
        tail, printed = [], []
        for line in demo.stdout:
            tail = (tail + [line.rstrip()])[-15:]
            load.append(os.getloadavg()[0])
            match = _PROGRESS.match(line)
            if match:
                printed.append((time.monotonic(), match.group(1)))
        code = demo.wait()
        wall_s = time.monotonic() - start
        sampler.stop()
    finally:
        for hog in hogs:
            hog.kill()
    runs = sorted(set(args.runs_dir.iterdir()) - before)
    run_dir = next((r for r in reversed(runs) if (r / 'summary.json').is_file()), None)
    if run_dir is None:
        print(json.dumps({'exit_code': code, 'error': 'no summary.json', 'tail': tail}, indent=2))
        return 1
    summary = json.loads((run_dir / 'summary.json').read_text())
    sim_s = summary.get('sim_time_s') or 0.0
    cpu = sampler.per_name()
    result = {
        'date': time.strftime('%Y-%m-%d %H:%M', time.gmtime()),
        'commit': subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO,
                                 capture_output=True, text=True).stdout.strip(),
        'command': 'python bench/bench_demo.py ' + ' '.join(argv),
        'hogs': args.hogs, 'load_avg_max': round(max(load), 1) if load else None,
        'exit_code': code, 'state': summary.get('state'), 'run_dir': str(run_dir),
        'joints': [(j['sequence'], j['passes_completed'], j['passes_planned'])
                   for j in summary.get('joints', [])],
        'wall_s_process': round(wall_s, 1), 'wall_s_job': summary.get('wall_time_s'),
        'sim_s': sim_s, 'sim_over_wall': summary.get('sim_over_wall'),
        'rsi': summary.get('rsi'),
        'phases': phases(run_dir, printed),
        'cpu_s': {k: round(v, 1) for k, v in sorted(cpu.items())},
        'cpu_s_per_sim_s': {k: round(v / sim_s, 3) for k, v in sorted(cpu.items())}
        if sim_s else {},
    }
    print(json.dumps(result, indent=2))
    return code


if __name__ == '__main__':
    sys.exit(main())
