"""Launch-free test helpers for suites that run terrain_node in-process.

    from terrain_deform.testing import TerrainHarness

    def test_my_stack():
        with TerrainHarness(parameter_overrides=[...]) as h:
            got = h.wait_for_message(HeightMap, "terrain/heightmap")
            ...

The harness owns a private rclpy Context, the node under test and a probe node in one
executor; every wait is a bounded spin loop. Nothing here is a mock: it is real rclpy.
"""
from __future__ import annotations

import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from .node import LATCHED, STREAM, TerrainNode

__all__ = ["LATCHED", "STREAM", "TerrainHarness"]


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
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=step_s)
        return bool(condition())

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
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
