"""The transform tree the node resolves tf bodies with where tf2_ros does not import (no rclpy)."""
import math

import numpy as np
import pytest

from terrain_deform.core.math3d import angular_velocity
from terrain_deform.shell.tf_tree import (
    ExtrapolationError,
    StaleTransform,
    Transform,
    TransformGap,
    TransformTree,
)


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


# tf2's own rules (geometry2 jazzy, BufferCore and TimeCache), case by case. TransformTree is the
# node's tf path in the venv; where tf2_ros imports, tf2's BufferCore answers the same cases.
def buffers():
    yield "tree", TransformTree()
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        return
    yield "tf2", Tf2Core()


class Tf2Core:
    """tf2's BufferCore behind TransformTree's calls (only where tf2_ros imports)."""

    def __init__(self):
        import tf2_py
        self.core = tf2_py.BufferCore()

    def set_transform(self, parent, child, stamp, translation, rotation, static=False):
        from geometry_msgs.msg import TransformStamped
        msg = TransformStamped()
        msg.header.frame_id, msg.child_frame_id = parent, child
        ns = int(round(stamp * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10 ** 9, ns % 10 ** 9
        t = msg.transform.translation
        t.x, t.y, t.z = translation
        q = msg.transform.rotation
        q.w, q.x, q.y, q.z = rotation
        if static:
            self.core.set_transform_static(msg, "test")
        else:
            self.core.set_transform(msg, "test")

    def lookup_transform(self, target, source, t):
        import tf2_py
        from builtin_interfaces.msg import Time
        ns = int(round(t * 1e9))
        try:
            try:
                msg = self.core.lookup_transform_core(target, source, Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9))
            except TypeError:  # a binding that takes rclpy's Time
                from rclpy.time import Time as RclpyTime
                msg = self.core.lookup_transform_core(target, source, RclpyTime(nanoseconds=ns))
        except tf2_py.ExtrapolationException as error:
            raise ExtrapolationError(str(error)) from None
        except (tf2_py.LookupException, tf2_py.ConnectivityException) as error:
            raise TransformGap(str(error)) from None
        tr, q = msg.transform.translation, msg.transform.rotation
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        return Transform((tr.x, tr.y, tr.z), (q.w, q.x, q.y, q.z)), stamp


def lagging_wheel(buffer, base_from=0.9):
    """map -> base sampled from base_from to 1.0 s (x 0 -> 1), base -> wheel from 0.8 to 0.9 s
    (y 1 -> 2): the wheel's publisher lags a tenth of a second."""
    buffer.set_transform("map", "base", base_from, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    buffer.set_transform("map", "base", 1.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    buffer.set_transform("base", "wheel", 0.8, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    buffer.set_transform("base", "wheel", 0.9, (0.0, 2.0, 0.0), (1.0, 0.0, 0.0, 0.0))


@pytest.fixture(params=[name for name, _ in buffers()])
def buffer(request):
    return dict(buffers())[request.param]


def test_interpolates_and_refuses_to_extrapolate(buffer):
    lagging_wheel(buffer, base_from=0.8)
    pose, _ = buffer.lookup_transform("map", "wheel", 0.85)
    np.testing.assert_allclose(pose.translation, (0.25, 1.5, 0.0), atol=1e-9)
    with pytest.raises(ExtrapolationError):  # the wheel's link ends at 0.9 s
        buffer.lookup_transform("map", "wheel", 1.0)
    with pytest.raises(ExtrapolationError):
        buffer.lookup_transform("map", "wheel", 0.7)


def test_time_zero_is_the_latest_common_time(buffer):
    lagging_wheel(buffer)
    pose, stamp = buffer.lookup_transform("map", "wheel", 0.0)
    assert stamp == pytest.approx(0.9)
    np.testing.assert_allclose(pose.translation, (0.0, 2.0, 0.0), atol=1e-9)  # both links at 0.9 s


def test_a_single_sample_answers_only_its_own_stamp(buffer):
    buffer.set_transform("map", "base", 1.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    assert buffer.lookup_transform("map", "base", 1.0)[0].translation == pytest.approx((1.0, 0.0, 0.0))
    with pytest.raises(ExtrapolationError):
        buffer.lookup_transform("map", "base", 1.01)


def test_a_leading_slash_is_stripped_on_storing(buffer):
    buffer.set_transform("map", "/odom", 1.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), True)
    buffer.set_transform("/odom", "base", 1.0, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), True)
    assert buffer.lookup_transform("map", "base", 1.0)[0].translation == pytest.approx((1.0, 1.0, 0.0))


def test_the_quaternion_tolerance_is_on_the_squared_length(buffer):
    nearly = math.sqrt(1.004)  # |q|^2 = 1.004: accepted
    buffer.set_transform("map", "a", 1.0, (0.0, 0.0, 0.0), (nearly, 0.0, 0.0, 0.0), True)
    assert buffer.lookup_transform("map", "a", 1.0)[0].translation == pytest.approx((0.0, 0.0, 0.0))
    try:  # |q|^2 = 1.0201: refused (tf2 logs it, the tree raises), and the frame is not there
        buffer.set_transform("map", "b", 1.0, (0.0, 0.0, 0.0), (1.01, 0.0, 0.0, 0.0), True)
    except ValueError:
        pass
    with pytest.raises(TransformGap):
        buffer.lookup_transform("a", "b", 1.0)


def test_reparenting_keeps_the_history_with_each_samples_parent(buffer):
    buffer.set_transform("map", "odom", 0.0001, (10.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), True)
    buffer.set_transform("map", "base", 1.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    buffer.set_transform("map", "base", 2.0, (2.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    buffer.set_transform("odom", "base", 3.0, (3.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    assert buffer.lookup_transform("map", "base", 1.5)[0].translation == pytest.approx((1.5, 0.0, 0.0))
    # Between samples of two parents: the older one, not interpolated.
    assert buffer.lookup_transform("map", "base", 2.5)[0].translation == pytest.approx((2.0, 0.0, 0.0))
    assert buffer.lookup_transform("map", "base", 3.0)[0].translation == pytest.approx((13.0, 0.0, 0.0))


def test_the_nodes_policy_takes_the_latest_common_time_within_the_age_limit():
    tree = TransformTree()
    lagging_wheel(tree)
    # At 1.0 s the wheel's link has nothing: both links at their common 0.9 s, as tf2_ros's path
    # (lookup at Time() after the ExtrapolationException) gives, not base at 1.0 and wheel at 0.9.
    pose = tree.lookup("map", "wheel", 1.0, 0.25)
    np.testing.assert_allclose(pose.translation, (0.0, 2.0, 0.0), atol=1e-9)
    with pytest.raises(StaleTransform):
        tree.lookup("map", "wheel", 1.2, 0.25)
