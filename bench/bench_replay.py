"""Bag replay regression: wall time of each replay of bags/ and the bags' sizes (JSON).

    .venv/bin/python bench/bench_replay.py [--repeat N]

Each replay is one ``weld regress check --only NAME`` process (the node in
that process, the bag played with its /clock, compared with the expected
file); the wall time includes the interpreter and rclpy start-up.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from weld_bringup.bag import bag_info
from weld_bringup.regress import BAG_NAMES, REPO_ROOT, bag_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=1)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rows = {}
    for name in BAG_NAMES:
        info = bag_info(bag_path(name))
        times, ok = [], True
        for _ in range(args.repeat):
            start = time.monotonic()
            done = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', 'regress', 'check',
                                   '--only', name], capture_output=True, text=True)
            times.append(time.monotonic() - start)
            ok &= done.returncode == 0
        rows[name] = {'bag_mib': round(info.size_bytes / 2**20, 3),
                      'messages': info.message_count, 'recorded_s': round(info.duration_s, 1),
                      'check_wall_s': [round(t, 2) for t in times], 'all_pass': ok}
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO_ROOT,
                            capture_output=True, text=True).stdout.strip()
    print(json.dumps({'bench': 'replay', 'commit': commit, 'machine': platform.node(),
                      'cpus': os.cpu_count(), 'load_1min': round(os.getloadavg()[0], 1),
                      'bags': rows,
                      'bags_total_mib': round(sum(r['bag_mib'] for r in rows.values()), 3)},
                     indent=1))


if __name__ == '__main__':
    main()
