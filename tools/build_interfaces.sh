#!/usr/bin/env bash
# Build weld_interfaces (ament_cmake + rosidl) with plain CMake from the pip
# ROS 2 wheels and install it into a virtual environment's prefix, so that
#   VENV/bin/python -c "from weld_interfaces.msg import WeldSchedule"
# works with no extra environment variables. See docs/SETUP.md.
#
# usage: tools/build_interfaces.sh [VENV]      (default: REPO/.venv)
# env:   WELD_INTERFACES_BUILD_DIR  build tree (default: VENV/build/weld_interfaces)
#        CMAKE_BUILD_PARALLEL_LEVEL jobs (default: nproc)
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=$(cd "${1:-$repo/.venv}" && pwd)
py="$venv/bin/python"
build="${WELD_INTERFACES_BUILD_DIR:-$venv/build/weld_interfaces}"

[ -x "$py" ] || { echo "build_interfaces: no interpreter at $py" >&2; exit 1; }

# Only the venv: a sourced /opt/ros/* must not mix with the wheels.
export AMENT_PREFIX_PATH="$venv"
export CMAKE_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
export CMAKE_BUILD_PARALLEL_LEVEL="${CMAKE_BUILD_PARALLEL_LEVEL:-$(nproc)}"
unset PYTHONPATH

t0=$(date +%s)
cmake -S "$repo/weld_interfaces" -B "$build" \
  -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_INSTALL_PREFIX="$venv" \
  -DCMAKE_PREFIX_PATH="$venv" \
  -DPython3_EXECUTABLE="$py" \
  -DPython3_FIND_VIRTUALENV=ONLY \
  -DBUILD_TESTING=OFF
cmake --build "$build"
cmake --install "$build" > "$build/install.log"
t1=$(date +%s)

# The generated package must import with nothing but the interpreter.
env -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH -u LD_LIBRARY_PATH -u _ROS_WHEELS_BOOTSTRAP_COMPLETE \
  "$py" -c "from weld_interfaces.msg import WeldSchedule; from weld_interfaces.srv import Localize; from weld_interfaces.action import MoveLinear; WeldSchedule(); MoveLinear.Goal()"
echo "build_interfaces: weld_interfaces built and installed into $venv in $((t1 - t0)) s"
