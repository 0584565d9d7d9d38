"""terrain_lifecycle_node through its lifecycle services, in-process (no launch)."""
import os
import signal
import subprocess
import sys
import time

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import HeightMap
from terrain_deform_msgs.srv import Explode, GetHeights

from terrain_deform.ros.lifecycle_node import TerrainLifecycleNode
from terrain_deform.testing import LATCHED, TerrainHarness

SMALL = [Parameter("grid.size_x", value=32), Parameter("grid.size_y", value=32),
         Parameter("grid.resolution", value=0.25)]


def _change(h, transition_id):
    return h.call(ChangeState, "terrain_deform/change_state",
                  ChangeState.Request(transition=Transition(id=transition_id))).success


def _state(h):
    return h.call(GetState, "terrain_deform/get_state", GetState.Request()).current_state.id


def _explode(h):
    request = Explode.Request()
    request.header.frame_id = "map"
    request.position.x = request.position.y = 4.0
    request.tnt_mass_kg = 1.0
    return h.call(Explode, "terrain_deform/explode", request)


def test_transitions_build_run_pause_and_release_the_terrain():
    with TerrainHarness(parameter_overrides=SMALL, node_class=TerrainLifecycleNode) as h:
        node = h.node
        assert _state(h) == State.PRIMARY_STATE_UNCONFIGURED and node.sim is None
        maps = h.collect(HeightMap, "terrain/heightmap", LATCHED)

        assert _change(h, Transition.TRANSITION_CONFIGURE)
        assert _state(h) == State.PRIMARY_STATE_INACTIVE and node.sim is not None
        h.spin_for(0.3)
        assert node.sim.time == 0.0 and not maps  # built, not stepping, publishers inactive
        z = h.call(GetHeights, "terrain_deform/get_heights", GetHeights.Request(x=[1.0], y=[1.0])).z
        assert list(z) == [0.0]  # queries answer while inactive
        assert not _explode(h).accepted and node.guard.rejected["inactive"] == 1

        assert _change(h, Transition.TRANSITION_ACTIVATE)
        assert h.spin_until(lambda: maps and node.sim.time > 0.2, 10.0)
        assert _explode(h).accepted

        assert _change(h, Transition.TRANSITION_DEACTIVATE)
        paused_at = node.sim.time
        h.spin_for(1.0)
        assert node.sim.time == paused_at  # the clock is paused
        assert _change(h, Transition.TRANSITION_ACTIVATE)
        h.spin_for(0.2)
        assert paused_at < node.sim.time < paused_at + 0.6  # resumes, does not catch up the pause
        assert node.stats()["overruns"] == 0

        assert _change(h, Transition.TRANSITION_DEACTIVATE)
        assert _change(h, Transition.TRANSITION_CLEANUP)
        assert _state(h) == State.PRIMARY_STATE_UNCONFIGURED and node.sim is None
        services = {s.srv_name for s in node.services}
        assert "/terrain_deform/get_state" in services and "/terrain_deform/get_heights" not in services
        assert not any(p.topic_name == "/terrain/heightmap" for p in node.publishers)

        assert _change(h, Transition.TRANSITION_CONFIGURE)  # and again, from scratch
        assert node.sim.time == 0.0 and node.sim.surface.min() == 0.0
        assert _change(h, Transition.TRANSITION_ACTIVATE)
        assert _change(h, Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert _state(h) == State.PRIMARY_STATE_FINALIZED and node.sim is None


def test_a_terrain_that_cannot_be_built_fails_configure_and_stays_unconfigured(tmp_path):
    params = SMALL + [Parameter("grid.initial_surface", value=str(tmp_path / "missing.npy"))]
    with TerrainHarness(parameter_overrides=params, node_class=TerrainLifecycleNode) as h:
        assert not _change(h, Transition.TRANSITION_CONFIGURE)
        assert _state(h) == State.PRIMARY_STATE_UNCONFIGURED and h.node.sim is None


def test_the_console_script_starts_unconfigured_and_stops_on_sigint():
    exe = os.path.join(os.path.dirname(sys.executable), "terrain_lifecycle_node")
    if not os.path.exists(os.path.join(os.path.dirname(sys.executable), "terrain_node")):
        pytest.skip("the package is not installed in this environment (run make setup)")
    proc = subprocess.Popen([exe, "--ros-args", "-p", "grid.size_x:=16", "-p", "grid.size_y:=16"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "Traceback" not in out, out
