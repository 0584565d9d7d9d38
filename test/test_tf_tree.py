"""The transform tree the node resolves tf bodies with where tf2_ros does not import (no rclpy)."""
import math

import numpy as np
import pytest

from terrain_deform.tf_tree import StaleTransform, Transform, TransformGap, TransformTree, angular_velocity


def yaw(angle):
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def about_y(angle):
    return np.array([math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0])


def matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def homogeneous(t, q):
    h = np.eye(4)
    h[:3, :3] = matrix(q)
    h[:3, 3] = t
    return h


def rover_tree():
    """map -> odom -> base_link (static and dynamic links mixed) -> wheel, and the same chain as
    4 x 4 matrices."""
    tree = TransformTree()
    links = [("map", "odom", (1.0, -2.0, 0.1), yaw(0.3), True),
             ("odom", "base_link", (3.0, 0.5, 0.2), yaw(-1.1), False),
             ("base_link", "wheel_fl", (0.25, 0.2, -0.1), about_y(0.7), False)]
    chain = np.eye(4)
    for parent, child, t, q, static in links:
        tree.set_transform(parent, child, 5.0, t, q, static)
        chain = chain @ homogeneous(np.array(t), q)
    return tree, chain


def test_a_chain_of_four_frames_composes_as_matrices_do():
    tree, chain = rover_tree()
    pose = tree.lookup("map", "wheel_fl", 5.0, 0.1)
    np.testing.assert_allclose(homogeneous(pose.translation, pose.rotation), chain, atol=1e-12)
    # And the other way round, and between two frames of one branch.
    back = tree.lookup("wheel_fl", "map", 5.0, 0.1)
    np.testing.assert_allclose(homogeneous(back.translation, back.rotation), np.linalg.inv(chain), atol=1e-12)
    tree.set_transform("base_link", "wheel_fr", 5.0, (0.25, -0.2, -0.1), about_y(-0.4))
    across = tree.lookup("wheel_fr", "wheel_fl", 5.0, 0.1)
    expected = np.linalg.inv(homogeneous(np.array([0.25, -0.2, -0.1]), about_y(-0.4))) @ \
        homogeneous(np.array([0.25, 0.2, -0.1]), about_y(0.7))
    np.testing.assert_allclose(homogeneous(across.translation, across.rotation), expected, atol=1e-12)


def test_dynamic_links_interpolate_between_samples():
    tree = TransformTree()
    tree.set_transform("odom", "base_link", 1.0, (0.0, 0.0, 0.0), yaw(0.0))
    tree.set_transform("odom", "base_link", 2.0, (1.0, 2.0, 0.0), yaw(1.0))
    mid = tree.lookup("odom", "base_link", 1.25, 0.0)
    np.testing.assert_allclose(mid.translation, [0.25, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(mid.rotation, yaw(0.25), atol=1e-12)


def test_a_chain_older_than_the_age_limit_is_stale_and_a_fresh_one_is_not():
    tree, _ = rover_tree()
    assert tree.lookup("map", "wheel_fl", 5.2, 0.25) is not None  # newest sample 0.2 s old: used
    with pytest.raises(StaleTransform):
        tree.lookup("map", "wheel_fl", 5.3, 0.25)
    # A static link never goes stale.
    assert tree.lookup("map", "odom", 1000.0, 0.0) is not None


def test_frames_without_a_chain_are_a_gap():
    tree, _ = rover_tree()
    with pytest.raises(TransformGap):
        tree.lookup("map", "rover/wheel_rl", 5.0, 0.1)  # never published
    tree.set_transform("world", "other_robot", 5.0, (0, 0, 0), yaw(0.0))
    with pytest.raises(TransformGap):
        tree.lookup("map", "other_robot", 5.0, 0.1)  # published, but another tree


def test_a_cycle_is_a_gap_not_a_hang():
    tree = TransformTree()
    tree.set_transform("a", "b", 0.0, (0, 0, 0), yaw(0.0))
    tree.set_transform("b", "a", 0.0, (0, 0, 0), yaw(0.0))
    with pytest.raises(TransformGap):
        tree.lookup("a", "c_unknown", 0.0, 1.0)
    tree.set_transform("b", "c", 0.0, (0, 0, 0), yaw(0.0))
    with pytest.raises(TransformGap):
        tree.lookup("x_root", "c", 0.0, 1.0)


@pytest.mark.parametrize("bad", [((math.nan, 0, 0), yaw(0.0)), ((0, 0, 0), (0.0, 0.0, 0.0, 0.0)),
                                 ((0, 0, 0), (2.0, 0.0, 0.0, 0.0))])
def test_unusable_samples_are_refused_and_nothing_is_stored(bad):
    tree = TransformTree()
    with pytest.raises(ValueError):
        tree.set_transform("odom", "base_link", 1.0, *bad)
    assert tree.frames == set()


def test_old_samples_leave_the_cache():
    tree = TransformTree(cache_s=1.0)
    for k in range(50):
        tree.set_transform("odom", "base_link", 0.1 * k, (0.1 * k, 0, 0), yaw(0.0))
    with pytest.raises(StaleTransform):
        tree.lookup("odom", "base_link", 2.0, 0.05)  # 2 s is more than a second before the newest
    assert tree.lookup("odom", "base_link", 4.5, 0.0).translation[0] == pytest.approx(4.5)


def test_angular_velocity_from_two_orientations():
    q0 = about_y(0.2)
    q1 = about_y(0.2 + 0.05)
    np.testing.assert_allclose(angular_velocity(q0, q1, 0.01), [0.0, 5.0, 0.0], atol=1e-9)
    # The short way round, also across the quaternion's sign flip.
    np.testing.assert_allclose(angular_velocity(q0, -q1, 0.01), [0.0, 5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(angular_velocity(yaw(3.1), yaw(-3.1), 1.0), [0.0, 0.0, 2 * math.pi - 6.2],
                               atol=1e-9)


def test_transform_inverse_and_compose():
    a = Transform(np.array([1.0, 2.0, 3.0]), about_y(0.4))
    ident = a.compose(a.inverse())
    np.testing.assert_allclose(ident.translation, 0.0, atol=1e-12)
    np.testing.assert_allclose(abs(ident.rotation[0]), 1.0, atol=1e-12)
