# One-stop entry points. The package is installed editable: .venv/bin's console scripts, the tests
# and `python -m` all run the working tree, and share one numba cache (terrain_deform/**/__pycache__)
# that `make setup` fills. setup.cfg's script_dir is what `ros2 run` needs under colcon.
# `make setup` is idempotent: each stage reruns only when its inputs change.
PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
BUILD := $(CURDIR)/build
MSG_SOURCES := $(shell find msg_defs -type f)
# Interface packages the node needs that the wheels lack: a compatible copy of each is built into
# the venv only where none is importable (compat_interfaces/README.md).
COMPAT_PACKAGES := tf2_msgs grid_map_msgs bond
COMPAT_SOURCES := $(shell find compat_interfaces -mindepth 2 -type f) tools/compat_interfaces.py
PKG_SOURCES := setup.py setup.cfg package.xml resource/terrain_deform $(wildcard config/*.yaml) \
    $(shell find terrain_deform -name '*.py')

# The venv is the ROS prefix: the wheels install their share/ and lib/ into it. A sourced ROS
# install's prefixes are still looked at for the compat_interfaces/ packages.
export HOST_AMENT_PREFIX_PATH := $(AMENT_PREFIX_PATH)
export AMENT_PREFIX_PATH := $(VENV)
export CMAKE_PREFIX_PATH := $(VENV)

CORE_SOURCES := $(shell find terrain_deform/core -name '*.py')

.PHONY: setup check test demo demo-rover demo-dig bench soak clean
.DEFAULT_GOAL := setup

setup: $(VENV)/.kernels.stamp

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

# For each of COMPAT_PACKAGES: the installed one where importable, else (or where the importable
# one is our earlier copy) compat_interfaces/<pkg> built and installed into the venv.
$(VENV)/.compat.stamp: $(VENV)/.deps.stamp $(COMPAT_SOURCES)
	@mkdir -p $(BUILD)
	@for pkg in $(COMPAT_PACKAGES); do \
	    status=0; $(PY) tools/compat_interfaces.py $$pkg $(VENV) || status=$$?; \
	    case $$status in 0) continue ;; 3) ;; *) exit 1 ;; esac; \
	    command -v cmake >/dev/null && command -v c++ >/dev/null || \
	        { echo "make setup needs cmake and a C/C++ compiler to build compat_interfaces/$$pkg (apt-get install cmake g++)"; exit 1; }; \
	    PATH="$(VENV)/bin:$$PATH" cmake -S compat_interfaces/$$pkg -B $(BUILD)/compat/$$pkg \
	        -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(PY) -DBUILD_TESTING=OFF \
	        > $(BUILD)/compat-$$pkg-configure.log 2>&1 || \
	        { cat $(BUILD)/compat-$$pkg-configure.log; exit 1; }; \
	    PATH="$(VENV)/bin:$$PATH" cmake --build $(BUILD)/compat/$$pkg -j 2 > $(BUILD)/compat-$$pkg-build.log 2>&1 || \
	        { tail -n 50 $(BUILD)/compat-$$pkg-build.log; exit 1; }; \
	    cmake --install $(BUILD)/compat/$$pkg > /dev/null || exit 1; \
	done
	touch $@

# Editable installs leave out data_files: the ament index marker, package.xml and config/ are
# copied where a ROS install puts them.
$(VENV)/.pkg.stamp: $(VENV)/.msgs.stamp $(VENV)/.compat.stamp $(PKG_SOURCES)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	mkdir -p $(VENV)/share/ament_index/resource_index/packages $(VENV)/share/terrain_deform/config
	cp resource/terrain_deform $(VENV)/share/ament_index/resource_index/packages/
	cp package.xml $(VENV)/share/terrain_deform/
	cp config/*.yaml $(VENV)/share/terrain_deform/config/
	touch $@

# The first start must not compile: every kernel into numba's cache now (45-90 s on 2 cores).
$(VENV)/.kernels.stamp: $(VENV)/.pkg.stamp $(CORE_SOURCES)
	$(PY) -m terrain_deform.core.warmup
	touch $@

# The ROS-free core tests run with numba's bounds checks (an index past an array that has grown is
# an IndexError instead of a read of foreign memory): the same arithmetic, checked. They use a
# cache of their own, which setup fills too, so that the normal build stays fast and `make test`
# compiles nothing; the node, process and demo tests run the normal build.
BOUNDSCHECK := NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=$(VENV)/numba-boundscheck
$(VENV)/.kernels-boundscheck.stamp: $(VENV)/.kernels.stamp
	$(BOUNDSCHECK) $(PY) -m terrain_deform.core.warmup
	touch $@

# Tests run on every core (pytest-xdist, a file per worker: some files share state between
# their tests); the layers are folders of test/ (test/conftest.py).
PYTEST := $(PY) -m pytest -n $(shell nproc 2>/dev/null || echo 2) --dist loadfile --durations=8

# The inner loop: the physics (less its slow sweeps), the node's ROS-free logic, the static checks.
check: setup
	$(PYTEST) -q -m "not slow" test/core test/shell test/static

# Everything: the process tests first (the longest files start while there is work to put beside
# them), then the core tests, all of them, under bounds checks.
test: setup $(VENV)/.kernels-boundscheck.stamp
	$(PYTEST) test/process test/ros test/shell test/static
	$(BOUNDSCHECK) $(PYTEST) test/core

demo: setup
	$(PY) -m terrain_deform.apps.demo

demo-rover: setup
	$(PY) -m terrain_deform.apps.rover_demo

demo-dig: setup
	$(PY) -m terrain_deform.apps.dig_demo

bench: setup
	$(PY) -m terrain_deform.apps.bench

# 30 minutes of mixed load on terrain_node as a process, and the input fuzz at its long count
# (10 000 messages a suite; `make test` sends 1 000). Not part of `make test`.
soak: setup
	TERRAIN_FUZZ_MESSAGES=10000 $(PY) -m pytest -q test/ros/test_fuzz.py
	$(PY) -m terrain_deform.apps.soak --duration-s 1800 --out out/soak

clean:
	rm -rf $(BUILD) install log out
