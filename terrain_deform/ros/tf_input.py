"""Body poses from tf: tf2_ros's Buffer and TransformListener where tf2_ros imports (a ROS
install), else terrain_deform's TransformTree fed from /tf and /tf_static (the PyPI wheels have no
tf2_ros). Both answer lookup(target, source, t, max_age_s) with a tf_tree.Transform or raise
TransformGap / StaleTransform, and spin(target, source, t, window_s) with the frame's angular
velocity in the target frame over the window before t (or before the chain's newest sample, when
that is older), None when the history is shorter."""
from __future__ import annotations

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from ..core.math3d import angular_velocity
from ..shell.tf_tree import StaleTransform, Transform, TransformGap, TransformTree

# What tf2_ros's listener subscribes with, so that its publishers match ours.
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                    history=HistoryPolicy.KEEP_LAST)
TF_STATIC_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _transform_of(msg) -> Transform:
    t, q = msg.transform.translation, msg.transform.rotation
    return Transform((t.x, t.y, t.z), (q.w, q.x, q.y, q.z))


class TreeInput:
    """/tf and /tf_static into a TransformTree; bad samples go to on_bad(detail) and are dropped."""

    path = "terrain_deform transform tree over /tf and /tf_static (tf2_ros not importable)"

    def __init__(self, node: Node, on_bad, cache_s: float = 10.0):
        from tf2_msgs.msg import TFMessage
        self.tree = TransformTree(cache_s)
        self._on_bad = on_bad
        self.samples = 0
        self._subscriptions = [
            node.create_subscription(TFMessage, "/tf", lambda m: self._on_message(m, False), TF_QOS),
            node.create_subscription(TFMessage, "/tf_static", lambda m: self._on_message(m, True), TF_STATIC_QOS)]
        self._node = node

    def _on_message(self, msg, static: bool) -> None:
        for sample in msg.transforms:
            t, q = sample.transform.translation, sample.transform.rotation
            try:
                self.tree.set_transform(sample.header.frame_id, sample.child_frame_id, _seconds(sample.header.stamp),
                                        (t.x, t.y, t.z), (q.w, q.x, q.y, q.z), static)
                self.samples += 1
            except ValueError as error:
                self._on_bad(str(error))

    def lookup(self, target: str, source: str, time_s: float, max_age_s: float) -> Transform:
        return self.tree.lookup(target, source, time_s, max_age_s)

    def spin(self, target: str, source: str, time_s: float, window_s: float) -> np.ndarray | None:
        latest = self.tree.latest_common_time(target, source)
        if latest == 0.0:  # all static: not turning
            return np.zeros(3)
        newest = min(time_s, latest)
        try:
            before = self.tree.lookup(target, source, newest - window_s, 0.0)
            after = self.tree.lookup(target, source, newest, 0.0)
        except LookupError:  # less history than the window
            return None
        return angular_velocity(before.rotation, after.rotation, window_s)

    def close(self) -> None:
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []


class Tf2RosInput:
    """tf2_ros.Buffer + TransformListener: at t when the buffer covers it, else the newest
    transform if it is no older than max_age_s."""

    path = "tf2_ros Buffer and TransformListener"

    def __init__(self, node: Node, cache_s: float = 10.0):
        import tf2_ros
        self._tf2 = tf2_ros
        self.buffer = tf2_ros.Buffer(cache_time=Duration(seconds=cache_s), node=node)
        self.listener = tf2_ros.TransformListener(self.buffer, node, spin_thread=False)

    def lookup(self, target: str, source: str, time_s: float, max_age_s: float) -> Transform:
        tf2 = self._tf2
        try:
            try:
                msg = self.buffer.lookup_transform(target, source, Time(nanoseconds=int(time_s * 1e9)))
            except tf2.ExtrapolationException:
                msg = self.buffer.lookup_transform(target, source, Time())
                age = time_s - _seconds(msg.header.stamp)
                if abs(age) > max_age_s:
                    raise StaleTransform(f"{target} -> {source}: newest transform is {age:.3f} s old "
                                         f"(limit {max_age_s:g} s)") from None
        except (tf2.LookupException, tf2.ConnectivityException) as error:
            raise TransformGap(str(error)) from None
        except tf2.ExtrapolationException as error:
            raise StaleTransform(str(error)) from None
        return _transform_of(msg)

    def spin(self, target: str, source: str, time_s: float, window_s: float) -> np.ndarray | None:
        tf2 = self._tf2
        try:
            newest = _seconds(self.buffer.lookup_transform(target, source, Time()).header.stamp)
            newest = min(time_s, newest) if newest > 0.0 else time_s
            before = self.buffer.lookup_transform(target, source, Time(nanoseconds=int((newest - window_s) * 1e9)))
            after = self.buffer.lookup_transform(target, source, Time(nanoseconds=int(newest * 1e9)))
        except (tf2.LookupException, tf2.ConnectivityException, tf2.ExtrapolationException):
            return None
        return angular_velocity(_transform_of(before).rotation, _transform_of(after).rotation, window_s)

    def close(self) -> None:
        self.listener.unregister()


def tf2_ros_available() -> bool:
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        return False
    return True


def make_tf_input(node: Node, on_bad, cache_s: float = 10.0):
    """tf2_ros where it imports, else the transform tree."""
    if tf2_ros_available():
        return Tf2RosInput(node, cache_s)
    return TreeInput(node, on_bad, cache_s)
