# One-stop entry points. The package is installed (not editable) so that console scripts land in
# .venv/bin; setup.cfg's script_dir is what `ros2 run` needs under colcon.
# `make setup` is idempotent: each stage reruns only when its inputs change.
PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
BUILD := $(CURDIR)/build
MSG_SOURCES := $(shell find msg_defs -type f)
PKG_SOURCES := setup.py setup.cfg package.xml resource/terrain_deform $(wildcard config/*.yaml) \
    $(shell find terrain_deform -name '*.py')

# The venv is the ROS prefix: the wheels install their share/ and lib/ into it.
export AMENT_PREFIX_PATH := $(VENV)
export CMAKE_PREFIX_PATH := $(VENV)

.PHONY: setup test demo bench soak clean
.DEFAULT_GOAL := setup

setup: $(VENV)/.pkg.stamp

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(VENV)/.deps.stamp: tools/requirements.txt | $(PY)
	$(PY) -m pip install -q -r tools/requirements.txt
	$(PY) tools/fix_ros_wheel_cmake.py $(VENV)
	touch $@

$(VENV)/.msgs.stamp: $(VENV)/.deps.stamp $(MSG_SOURCES)
	@command -v cmake >/dev/null && command -v c++ >/dev/null || \
	    { echo "make setup needs cmake and a C/C++ compiler to build msg_defs/ (apt-get install cmake g++)"; exit 1; }
	mkdir -p $(BUILD)
	PATH="$(VENV)/bin:$$PATH" cmake -S msg_defs -B $(BUILD)/terrain_deform_msgs \
	    -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(PY) -DBUILD_TESTING=OFF \
	    > $(BUILD)/msgs-configure.log 2>&1 || \
	    { cat $(BUILD)/msgs-configure.log; exit 1; }
	PATH="$(VENV)/bin:$$PATH" cmake --build $(BUILD)/terrain_deform_msgs -j 2 > /dev/null
	cmake --install $(BUILD)/terrain_deform_msgs > /dev/null
	touch $@

$(VENV)/.pkg.stamp: $(VENV)/.msgs.stamp $(PKG_SOURCES)
	$(PY) -m pip install -q --no-deps --no-build-isolation .
	touch $@

test: setup
	$(PY) -m pytest test

demo: setup
	$(PY) -m terrain_deform.demo

bench: setup
	$(PY) -m terrain_deform.bench

# 30 minutes of mixed load on terrain_node as a process (not part of `make test`).
soak: setup
	$(PY) -m terrain_deform.soak --duration-s 1800 --out out/soak

clean:
	rm -rf $(BUILD) install log out
