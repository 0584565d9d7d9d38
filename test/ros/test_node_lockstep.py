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


def test_a_pose_before_the_first_clock_does_not_start_the_step_grid():
    """A client in another process: its first poses may reach the node before its first /clock.
    Stepping on them at sim time 0 set the step grid there, so the first clock at 1 s found 60
    steps due, 15 were taken on the same pose and the rest dropped as overruns."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from terrain_deform.bridges.ros_terrain import set_stamp
    from terrain_deform.testing import TerrainHarness

    params = [Parameter("use_sim_time", value=True), Parameter("lockstep", value=True),
              Parameter("grid.size_x", value=64), Parameter("grid.size_y", value=64),
              Parameter("bodies.names", value=["wheel"]), Parameter("bodies.wheel.mode", value="kinematic"),
              Parameter("bodies.wheel.initial_position", value=[0.64, 0.64, 0.5])]
    with TerrainHarness(parameter_overrides=params) as h:
        client = Node("early_client", context=h.context)
        h.executor.add_node(client)
        poses = client.create_publisher(PoseStamped, "bodies/wheel/pose", 10)
        clock = client.create_publisher(Clock, "/clock", 1)
        assert h.spin_until(lambda: poses.get_subscription_count() > 0 and clock.get_subscription_count() > 0)
        pose = PoseStamped()
        pose.header.frame_id = "map"
        set_stamp(pose.header.stamp, 1.0)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.64, 0.64, 0.5
        pose.pose.orientation.w = 1.0
        poses.publish(pose)
        h.spin_until(lambda: h.node.received["pose"] >= 1)
        tick = Clock()
        set_stamp(tick.clock, 1.0 + 1e-6)
        clock.publish(tick)
        h.spin_until(lambda: h.node.sim.time > 0.0, timeout_s=5.0)
        h.spin_until(lambda: False, timeout_s=0.3)
        assert h.node.sim.time == pytest.approx(h.node.sim.dt) and h.node.step_clock.overruns == 0
        client.destroy_node()
