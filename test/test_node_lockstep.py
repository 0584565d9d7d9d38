"""MuJoCo's rover on terrain_node in lockstep over ROS (bridges.ros_terrain): the client owns
/clock, the node steps when the poses for its step are in, the client goes on when it holds the
contact laws; two runs are the same bit for bit, and so is a client three times slower."""
from __future__ import annotations

import numpy as np
import pytest

from terrain_deform.core import GridGeometry

pytest.importorskip("mujoco")
from terrain_deform.bridges.lockstep_rover import drive  # noqa: E402

GRID = GridGeometry(128, 64, 0.02)
SECONDS = 1.0


def test_two_lockstep_runs_over_ros_are_the_same_bit_for_bit():
    first, second = drive(GRID, SECONDS), drive(GRID, SECONDS, pause_s=0.04)  # the second at 0.3 x real time
    assert len(first.trajectory) >= 55 and first.sim_time == pytest.approx(SECONDS, abs=0.05)
    assert first.trajectory[-1][0] - first.trajectory[0][0] > 0.2  # it drove
    assert first.surface.min() < -0.005  # and left ruts
    for run in (first, second):
        assert run.overruns == 0 and run.teleports == 0 and run.step_errors == 0
    assert second.wall_s > 2.0 * first.wall_s
    assert np.array_equal(first.trajectory, second.trajectory) and np.array_equal(first.surface, second.surface)
    assert second.sim_time == first.sim_time
