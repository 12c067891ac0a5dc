# The two commands: `make demo` and `make test`. Both create .venv and install the project first.
# `make test-fast`: the tests that start no process and are not long acceptance runs, in under a minute.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl
# Debian's ROS 1 for the ROS link (agents.link = "ros"), the world's ROS robots and their tests
ROS_DEBS := python3-rospy python3-rosmaster python3-rostopic python3-rosbag python3-geometry-msgs \
	python3-nav-msgs python3-sensor-msgs

.PHONY: demo test test-fast venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' || \
		{ echo "error: zenflock needs Python >= 3.11 (found $$($(PYTHON) --version))"; exit 2; }
	@$(PYTHON) -c 'import ensurepip, venv' 2>/dev/null || { \
		echo "python3-venv is missing; installing it with apt-get"; \
		apt-get update -qq && apt-get install -y -qq python3-venv; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,view]'
	@# MAVProxy, a real MAVLink router for the adapter's tests; --no-deps keeps a 1 GB vtk pull out
	$(PY) -m pip install -q --no-deps 'mavproxy>=1.8' 'pyserial>=3.5'
	@# Debian's chromium for the live view's browser test (Playwright drives it; no browser download)
	@command -v chromium >/dev/null 2>&1 || { \
		echo "chromium is missing; installing it with apt-get"; \
		{ apt-get update -qq && apt-get install -y -qq chromium; } || \
		echo "warning: chromium could not be installed: the live view's browser test will skip (install it yourself)"; }
	@dpkg -s $(ROS_DEBS) >/dev/null 2>&1 || { \
		echo "ROS 1 is missing; installing Debian's packages with apt-get"; \
		{ apt-get update -qq && apt-get install -y -qq $(ROS_DEBS); } || \
		echo "warning: ROS 1 could not be installed: the ROS link's tests will skip (apt-get install $(ROS_DEBS))"; }
	@# only the ROS modules reach the venv (a folder of links named by a .pth file), never the rest of dist-packages
	@$(PY) -m deploy.hosts.ros_venv || echo "warning: the venv cannot import rospy: the ROS link's tests will skip"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/zenflock demo --force

test: $(STAMP)
	$(PY) -m pytest -q --durations=30

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not processes and not slow"

clean:
	rm -rf $(VENV) runs .pytest_cache
