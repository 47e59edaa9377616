"""`weld topic hz` against the talker's set rate, across processes (issue 2).

Starts `weld run talker` at each rate in its own process, measures it with
`weld topic hz --duration D --json` in another, and prints JSON: the set rate,
the measured rate and their ratio. Run: .venv/bin/python bench/bench_topic_hz.py
"""

import argparse
import json
import os
import subprocess
import sys
import time

WELD = [sys.executable, '-m', 'weld_bringup.cli']


def measure(rate_hz: float, duration_s: float, env: dict) -> dict:
    talker = subprocess.Popen([*WELD, 'run', 'talker', '--ros-args', '-p', f'rate_hz:={rate_hz}'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([*WELD, 'topic', 'hz', '/chatter', '--duration', str(duration_s),
                              '--json', '--timeout', '20'], env=env, capture_output=True,
                             text=True, timeout=duration_s + 60)
        figures = json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        talker.send_signal(2)
        talker.wait(timeout=15)
    return {'set_rate_hz': rate_hz, 'measured_rate_hz': figures['rate_hz'],
            'ratio': figures['rate_hz'] / rate_hz, 'std_period_s': figures['std_period_s'],
            'window': figures['window']}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rates', type=float, nargs='+', default=[10.0, 50.0, 100.0, 250.0])
    parser.add_argument('--duration', type=float, default=10.0)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', '97'),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    started = time.time()
    results = [measure(rate, args.duration, env) for rate in args.rates]
    print(json.dumps({'bench': 'topic_hz', 'date': time.strftime('%Y-%m-%d'),
                      'duration_s': args.duration, 'wall_s': time.time() - started,
                      'results': results}, indent=2))


if __name__ == '__main__':
    main()
