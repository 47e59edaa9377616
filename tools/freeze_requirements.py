#!/usr/bin/env python3
"""Write requirements.txt from the working venv: every pip-installed
distribution pinned with ==.

usage: .venv/bin/python tools/freeze_requirements.py > requirements.txt

Unlike `pip freeze` it leaves out
- the project itself (weld_automation, editable) and weld_interfaces
  (built by tools/build_interfaces.sh), and
- the egg-info records that the ROS wheels carry inside them from their own
  CMake installs (`rclpy==7.1.5`, `std_msgs==5.3.6`, ...): they have no
  INSTALLER file, are not distributions on any index, and come back with
  the wheel that carries them.
"""
import importlib.metadata as md
import re
import sys


def canonical(name):
    return re.sub(r'[-_.]+', '-', name).lower()


def main():
    pins = {}
    for dist in md.distributions():
        name = dist.metadata['Name']
        if not name or (dist.read_text('INSTALLER') or '').strip() != 'pip':
            continue
        key = canonical(name)
        if key.startswith(('weld-automation', 'weld-interfaces')):
            continue
        pins[key] = f'{name}=={dist.version}'
    out = sys.stdout
    out.write('# Generated from the working venv by tools/freeze_requirements.py; do not edit by hand.\n')
    out.write('# Includes the build dependencies of weld_interfaces (DESIGN section 6) and colcon.\n')
    for key in sorted(pins):
        out.write(pins[key] + '\n')


if __name__ == '__main__':
    main()
