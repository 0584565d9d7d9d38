"""The suite's layout: one folder a layer, each marked by its folder's name.

  core/     the ROS-free physics (numpy and numba only)
  shell/    the node's ROS-free logic (no numba, no rclpy)
  ros/      the node in-process on rclpy (a private Context and executor)
  process/  terrain_node, the demos and colcon as processes
  static/   ruff and mypy over the tree

`make check` runs core, shell and static without the tests marked slow (the inner loop); `make
test` runs everything with pytest-xdist across the cores, the core tests under numba's bounds
checks.
"""
import os
import pathlib
import sys

import pytest

TEST_DIR = pathlib.Path(__file__).resolve().parent
LAYERS = ("core", "shell", "ros", "process", "static")

# The suite tests the working tree, also when pytest is started from elsewhere; the shared
# scene modules (*_cases.py) live beside this file.
sys.path.insert(0, str(TEST_DIR.parent))
sys.path.insert(0, str(TEST_DIR))

# Each xdist worker talks DDS on a domain of its own, so that two workers' nodes on the same
# topics never hear each other (tests that start a node as a process pick fixed domains above
# these). Set before any test initialises rclpy, which reads ROS_DOMAIN_ID.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if _WORKER.startswith("gw"):
    os.environ["ROS_DOMAIN_ID"] = str(40 + int(_WORKER[2:]))


def pytest_configure(config):
    for layer, what in zip(LAYERS, ("ROS-free physics", "the node's ROS-free logic", "the node in-process on rclpy",
                                    "processes: terrain_node, demos, colcon", "ruff and mypy")):
        config.addinivalue_line("markers", f"{layer}: {what} (test/{layer}/)")
    config.addinivalue_line("markers", "slow: physics checks of seconds each, left out of make check")


def pytest_collection_modifyitems(config, items):
    for item in items:
        layer = pathlib.Path(item.fspath).resolve().parent.name
        if layer in LAYERS:
            item.add_marker(getattr(pytest.mark, layer))
