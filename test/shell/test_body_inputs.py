"""Kinematic bodies' inputs between their messages and the step (shell.body_inputs), without
rclpy: the latest pose wins, stamps gate lockstep, spins from a twist, tf or the turn between
poses, and bad input refused and counted."""
import math

import numpy as np
import pytest

from terrain_deform.core.grid import GridGeometry
from terrain_deform.shell.body_inputs import TWIST_HOLD_S, BodyInputs
from terrain_deform.shell.input_guard import InputGuard
from terrain_deform.shell.settings import Limits

IDENTITY = (1.0, 0.0, 0.0, 0.0)
ORIGIN = np.zeros(3)


def _yaw(angle):
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


@pytest.fixture
def inputs():
    guard = InputGuard(GridGeometry(10, 10, 1.0), "map", Limits(), warn=lambda text: None)
    return BodyInputs(guard, ["wheel", "tf_wheel"], {"tf_wheel": "rover/wheel"})


def test_the_latest_pose_wins_and_is_taken_once(inputs):
    for x in (1.0, 2.0, 3.0):
        assert inputs.accept_pose("wheel", "map", 0.0, (x, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    taken = inputs.take(now=1.0, sim_time=0.0)
    assert [(name, position) for name, position, _, _ in taken] == [("wheel", (3.0, 0.0, 0.0))]
    assert inputs.take(now=1.0, sim_time=0.0) == []


def test_bad_poses_are_refused_counted_and_change_nothing(inputs):
    assert not inputs.accept_pose("dynamic_one", "map", 0.0, (1.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    assert not inputs.accept_pose("wheel", "odom", 0.0, (1.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    assert not inputs.accept_pose("wheel", "map", 0.0, (math.nan, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    assert not inputs.accept_pose("wheel", "map", 0.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), ORIGIN, now=1.0)
    assert not inputs.accept_pose("wheel", "map", 9.0, (1.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)  # future
    assert inputs.accept_pose("wheel", "map", 0.9, (1.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    assert not inputs.accept_pose("wheel", "map", 0.8, (1.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)  # older
    assert dict(inputs.guard.rejected) == {"dynamic_body": 1, "wrong_frame": 1, "not_finite": 1,
                                           "bad_quaternion": 1, "future_stamp": 1, "out_of_order": 1}
    assert [position for _, position, _, _ in inputs.take(1.0, 0.0)] == [(1.0, 0.0, 0.0)]


def test_lockstep_waits_for_every_pose_topic_body_but_not_the_tf_ones(inputs):
    assert not inputs.poses_in_for(1.0, 0.01)
    inputs.accept_pose("wheel", "map", 0.996, (0.0, 0.0, 0.0), IDENTITY, ORIGIN, now=1.0)
    assert inputs.poses_in_for(1.0, 0.01)  # within half a step of it
    assert not inputs.poses_in_for(1.01, 0.01)


def test_spin_from_a_fresh_twist_else_tf_else_the_turn_between_poses(inputs):
    inputs.accept_pose("wheel", "map", 1.0, ORIGIN, IDENTITY, ORIGIN, now=1.0)
    assert inputs.take(1.0, 0.0)[0][3] is None  # the first pose: nothing to turn from
    inputs.accept_pose("wheel", "map", 1.1, ORIGIN, _yaw(0.2), ORIGIN, now=1.1)
    np.testing.assert_allclose(inputs.take(1.1, 0.0)[0][3], [0.0, 0.0, 2.0], atol=1e-9)
    # A twist in the body's own axes, turned into the terrain frame by its orientation.
    assert inputs.accept_twist("wheel", "wheel", (0.0, 3.0, 0.0), _yaw(math.pi / 2), now=1.2)
    inputs.accept_pose("wheel", "map", 1.2, ORIGIN, _yaw(0.4), ORIGIN, now=1.2)
    np.testing.assert_allclose(inputs.take(1.2, 0.0)[0][3], [-3.0, 0.0, 0.0], atol=1e-9)
    # Once the twist is older than the hold, tf's spin counts.
    later = 1.2 + TWIST_HOLD_S + 0.1
    inputs.accept_tf_pose("tf_wheel", "map", ORIGIN, IDENTITY, ORIGIN, later, lambda: np.array([0.0, 7.0, 0.0]))
    inputs.accept_pose("wheel", "map", later, ORIGIN, _yaw(0.4), ORIGIN, now=later)
    spins = {name: spin for name, _, _, spin in inputs.take(later, 0.0)}
    np.testing.assert_allclose(spins["tf_wheel"], [0.0, 7.0, 0.0])
    # The pose topic's body turns again from its last pose applied without a twist (yaw 0.2 at 1.1 s).
    np.testing.assert_allclose(spins["wheel"], [0.0, 0.0, 0.2 / (later - 1.1)], atol=1e-9)
    inputs.accept_pose("wheel", "map", later + 0.1, ORIGIN, _yaw(0.4), ORIGIN, now=later + 0.1)
    np.testing.assert_array_equal(inputs.take(later + 0.1, 0.0)[0][3], [0.0, 0.0, 0.0])  # not turning


def test_a_twist_with_nan_or_in_a_foreign_frame_is_refused(inputs):
    assert not inputs.accept_twist("wheel", "map", (math.nan, 0.0, 0.0), IDENTITY, now=1.0)
    assert not inputs.accept_twist("wheel", "odom", (1.0, 0.0, 0.0), IDENTITY, now=1.0)
    assert dict(inputs.guard.rejected) == {"not_finite": 1, "wrong_frame": 1}
