# The README's two commands:
#   make demo   set up (venv, pinned deps, weld_interfaces, the package), run the demo
#   make test   the same set-up, then the tests
# The set-up is incremental: stamp files in .venv/.weld-stamps/ are redone only
# when requirements.txt, the interface files or the packaging files change,
# so a second run takes seconds. See docs/SETUP.md.

SHELL       := /bin/bash
PYTHON      ?= python3
VENV        := .venv
PY          := $(VENV)/bin/python
STAMPS      := $(VENV)/.weld-stamps
PYTEST_ARGS ?=

INTERFACE_SOURCES := $(sort $(wildcard weld_interfaces/msg/*.msg weld_interfaces/srv/*.srv \
                       weld_interfaces/action/*.action weld_interfaces/cmake/*.cmake)) \
                     weld_interfaces/CMakeLists.txt weld_interfaces/package.xml \
                     tools/build_interfaces.sh
PACKAGE_SOURCES   := setup.py setup.cfg package.xml pyproject.toml resource/weld_automation

.PHONY: demo test setup interfaces colcon requirements clean bags

demo: setup
	$(VENV)/bin/weld demo

test: setup
	$(PY) -m pytest $(PYTEST_ARGS)

# Re-record the regression bags of bags/ and their expected outputs (minutes:
# one of them is the whole short job). `weld regress check` replays them.
bags: setup
	$(VENV)/bin/weld regress record

setup: $(STAMPS)/requirements $(STAMPS)/interfaces $(STAMPS)/package $(STAMPS)/kernels

interfaces: $(STAMPS)/interfaces

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMPS)/requirements: requirements.txt | $(PY)
	$(PY) -m pip install --no-input -r requirements.txt
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/interfaces: $(STAMPS)/requirements $(INTERFACE_SOURCES)
	tools/build_interfaces.sh $(VENV)
	@touch $@

# compat mode: the editable install puts the repository root on sys.path,
# so weld_* packages added later import without reinstalling.
$(STAMPS)/package: $(STAMPS)/requirements $(PACKAGE_SOURCES)
	$(PY) -m pip install --no-input --no-deps --no-build-isolation \
	    --config-settings editable_mode=compat -e .
	@touch $@

# The laser extraction is a numba kernel cached in weld_laser/__pycache__: compile
# it here, once, so that no node pays the compile (minutes on a loaded 2-core
# machine) at its start. A changed kernel recompiles here (or at its first use).
$(STAMPS)/kernels: $(STAMPS)/package weld_laser/profile_kernel.py weld_laser/profile_features.py \
                   weld_sim/profiler_kernel.py
	$(PY) -c "from weld_laser.profile_features import warm_up; warm_up()"
	$(PY) -c "from weld_sim.profiler_kernel import warm_up; warm_up()"
	@touch $@

# A ROS-style colcon build of both packages into build/ install/ log/ (for
# `source install/setup.bash`; not needed by demo or test). On a full ROS
# install use plain `colcon build` in the repository root instead.
colcon: $(STAMPS)/requirements
	AMENT_PREFIX_PATH=$(abspath $(VENV)) CMAKE_PREFIX_PATH=$(abspath $(VENV)) \
	PATH=$(abspath $(VENV))/bin:$$PATH $(VENV)/bin/colcon build --cmake-args -DBUILD_TESTING=OFF

# Regenerate the pins from the working venv (after installing something new).
requirements: | $(PY)
	$(PY) tools/freeze_requirements.py > requirements.txt

clean:
	rm -rf $(STAMPS) $(VENV)/build build install log
