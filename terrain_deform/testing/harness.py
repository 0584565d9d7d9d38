"""Launch-free test helpers for suites that run terrain_node in-process.

    from terrain_deform.testing import TerrainHarness

    def test_my_stack():
        with TerrainHarness(parameter_overrides=[...]) as h:
            got = h.wait_for_message(HeightMap, "terrain/heightmap")
            ...

The harness owns a private rclpy Context, the node under test and a probe node in one
executor; every wait is a bounded spin loop. Nothing here is a mock: it is real rclpy.

A robot's tf tree, published from the probe on /tf and /tf_static as a robot_state_publisher
would, and the maps read back as arrays:

    tree = TfTreePublisher(h)
    tree.set("map", "odom", (0, 0, 0), static=True)
    tree.set("odom", "rover/base_link", (2.0, 1.0, 0.3))
    h.spin_for(1.0, every=tree.tick)  # /tf stamped now, at tree.rate_hz
    costs = occupancy_grid_array(h.wait_for_message(OccupancyGrid, "terrain/traversability", LATCHED))
    layers = grid_map_layers(h.wait_for_message(GridMap, "terrain/grid_map", LATCHED))
"""
from __future__ import annotations

import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from ..ros.convert import grid_map_arrays, grid_map_corner, heightmap_array, occupancy_grid_array
from ..ros.node import TerrainNode
from ..ros.qos import LATCHED, STREAM
from ..ros.tf_input import TF_QOS, TF_STATIC_QOS
from .process import spin_until

__all__ = ["LATCHED", "STREAM", "TerrainHarness", "TfTreePublisher", "grid_map_corner", "grid_map_layers",
           "heightmap_array", "occupancy_grid_array"]


def grid_map_layers(msg) -> dict:
    """The layers of a grid_map_msgs/GridMap as float32 (rows along +y, cols along +x) arrays,
    in the HeightMap's (and OccupancyGrid's) order; grid_map_corner(msg) is their origin."""
    return grid_map_arrays(msg)


class TerrainHarness:
    def __init__(self, parameter_overrides=None, namespace: str = "", node_class=TerrainNode,
                 domain_id: int | None = None):
        self.context = Context()
        init_kwargs: dict[str, Any] = {"context": self.context}
        if domain_id is not None:
            init_kwargs["domain_id"] = domain_id
        rclpy.init(**init_kwargs)
        try:
            self.node = node_class(context=self.context, namespace=namespace,
                                   parameter_overrides=list(parameter_overrides or []))
            self.probe = Node("terrain_probe", context=self.context, namespace=namespace)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.executor.add_node(self.probe)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise

    def close(self) -> None:
        self.executor.shutdown()
        for node in (getattr(self, "probe", None), getattr(self, "node", None)):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "TerrainHarness":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def spin_until(self, condition, timeout_s: float = 10.0, step_s: float = 0.01) -> bool:
        """Spin until condition() is true or timeout_s of wall time passes."""
        return spin_until(self.executor, condition, timeout_s, step_s)

    def spin_for(self, seconds: float, every=None) -> None:
        """Spin for `seconds` of wall time, calling every() (e.g. TfTreePublisher.publish) before
        each spin."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if every is not None:
                every()
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, msg_type, topic: str, qos: QoSProfile = STREAM) -> list:
        """Subscribe the probe to a topic; returns the list that received messages land in."""
        received: list = []
        self.probe.create_subscription(msg_type, topic, received.append, qos)
        return received

    def wait_for_message(self, msg_type, topic: str, qos: QoSProfile = STREAM, timeout_s: float = 10.0,
                         predicate=None):
        received = self.collect(msg_type, topic, qos)
        ok = self.spin_until(lambda: any(predicate(m) if predicate else True for m in received), timeout_s)
        if not ok:
            raise TimeoutError(f"no matching message on {topic} within {timeout_s} s")
        return next(m for m in received if (predicate(m) if predicate else True))

    def publisher(self, msg_type, topic: str, qos: QoSProfile = STREAM):
        pub = self.probe.create_publisher(msg_type, topic, qos)
        # Wait until the node's subscription is matched, so the first message is not lost.
        self.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
        return pub

    def call(self, srv_type, name: str, request, timeout_s: float = 10.0):
        client = self.probe.create_client(srv_type, name)
        if not self.spin_until(client.service_is_ready, timeout_s):
            raise TimeoutError(f"service {name} not available within {timeout_s} s")
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout_s):
            raise TimeoutError(f"service {name} did not answer within {timeout_s} s")
        self.probe.destroy_client(client)
        return future.result()

    def diagnostics_value(self, key: str):
        """The latest value the node reported for a diagnostics key (None if none yet)."""
        from diagnostic_msgs.msg import DiagnosticArray
        msg = self.wait_for_message(DiagnosticArray, "/diagnostics",
                                    predicate=lambda m: any(v.key == key for s in m.status for v in s.values))
        return next(v.value for s in msg.status for v in s.values if v.key == key)


class TfTreePublisher:
    """A tf tree published from the harness's probe: static links once on /tf_static (latched),
    the dynamic ones on /tf stamped with the probe's clock at each publish(), or at rate_hz with
    tick() (as a robot_state_publisher does; publishing at every spin instead would queue faster
    than the one executor takes messages, and the node would see ever older transforms)."""

    def __init__(self, harness: TerrainHarness, rate_hz: float = 100.0):
        from tf2_msgs.msg import TFMessage
        self._message_type = TFMessage
        self._clock = harness.probe.get_clock()
        self._tf = harness.probe.create_publisher(TFMessage, "/tf", TF_QOS)
        self._static = harness.probe.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
        self.links: dict[str, tuple] = {}  # child: (parent, translation, rotation (w, x, y, z), static)
        self.rate_hz = rate_hz
        self._next_tick = 0.0

    def set(self, parent: str, child: str, translation=(0.0, 0.0, 0.0), rotation=(1.0, 0.0, 0.0, 0.0),
            static: bool = False) -> None:
        """Add or move the link parent -> child (a static one is published at once)."""
        self.links[child] = (parent, tuple(translation), tuple(rotation), static)
        if static:
            self._static.publish(self._message(True, self._clock.now().to_msg()))

    def remove(self, child: str) -> None:
        """Stop publishing a link (its frame goes stale for the node)."""
        self.links.pop(child, None)

    def _message(self, static: bool, stamp):
        from geometry_msgs.msg import TransformStamped
        msg = self._message_type()
        for child, (parent, t, q, is_static) in self.links.items():
            if is_static != static:
                continue
            sample = TransformStamped()
            sample.header.frame_id = parent
            sample.header.stamp = stamp
            sample.child_frame_id = child
            sample.transform.translation.x, sample.transform.translation.y, sample.transform.translation.z = \
                (float(v) for v in t)
            r = sample.transform.rotation
            r.w, r.x, r.y, r.z = (float(v) for v in q)
            msg.transforms.append(sample)
        return msg

    def publish(self, stamp=None) -> None:
        """The dynamic links on /tf, stamped now (or at `stamp`, a builtin_interfaces Time)."""
        self._tf.publish(self._message(False, stamp if stamp is not None else self._clock.now().to_msg()))

    def tick(self) -> bool:
        """publish() if 1 / rate_hz has passed since the last tick; True when it published."""
        now = time.monotonic()
        if now < self._next_tick:
            return False
        self._next_tick = max(self._next_tick + 1.0 / self.rate_hz, now)
        self.publish()
        return True
