"""terrain_node in lockstep, seen as a terrain by a client that owns /clock.

TerrainOverRos stands in for a TerrainSimulator where a client (MujocoTerrainBridge, or one of
its own) steps a terrain_node that runs with use_sim_time and lockstep: each step() publishes the
bodies' poses stamped at the next step's time, then /clock at that time, and returns
once every body's contact (its ContactLaw) for that step is in. The node steps only when the poses
for its step have arrived (the lockstep parameter) and the client only once it holds the answer,
so two runs are the same, and a slow client only makes the run slower. With follow_heights it
also keeps the node's heightmap (the latched map and its updates): `surface`, `heights_at` and
each step's changed box, which is what an hfield of the terrain needs.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from terrain_deform_msgs.msg import BodyContact, HeightMap, HeightMapUpdate

from ..core.bodies import RigidBody
from ..core.contact_law import ContactLaw
from ..core.grid import GridGeometry, bilinear_heights, union_box
from ..ros.convert import apply_update, contact_law_from_msg, heightmap_array
from ..ros.qos import LATCHED, STREAM

CLOCK_START_S = 1.0  # simulated time 0 means "no clock yet" to ROS
CLOCK_LEAD_S = 1e-6  # /clock a hair past the step time, so that the node's floor counts the step
RESEND_S = 1.0  # a step not answered in this long is sent again (a node that came up meanwhile)


@dataclass
class RemoteBodyReport:
    name: str
    law: ContactLaw
    sinkage: float
    normal_load: float
    force: np.ndarray
    contact: BodyContact


@dataclass
class RemoteStep:
    time: float
    bodies: list
    changed_box: tuple | None = None


def set_stamp(stamp, seconds: float) -> None:
    stamp.sec = int(math.floor(seconds))
    stamp.nanosec = int(round((seconds - stamp.sec) * 1e9))
    if stamp.nanosec >= 1_000_000_000:
        stamp.sec, stamp.nanosec = stamp.sec + 1, stamp.nanosec - 1_000_000_000


class TerrainOverRos:
    def __init__(self, node: Node, spin_until, geometry: GridGeometry | None, dt: float, frame_id: str = "map",
                 timeout_s: float = 60.0, follow_heights: bool = False):
        """node: the client's rclpy node; spin_until(condition, timeout_s) -> bool spins its executor.
        geometry None: the heightmap's (follow_heights, and wait_for_node before anything else)."""
        self.node, self.spin_until, self._geometry, self.dt = node, spin_until, geometry, dt
        self.frame_id, self.timeout_s = frame_id, timeout_s
        self.time = CLOCK_START_S - dt
        self.names: list[str] = []
        self._targets: dict[str, tuple] = {}
        self._pubs: dict[str, Any] = {}
        self._contacts: dict[str, list] = {}
        self._clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=1))
        self._surface: np.ndarray | None = None  # the node's heights (follow_heights), m
        self._changed: tuple | None = None
        self._follow = follow_heights
        self._contact_subs: list = []
        if follow_heights:
            node.create_subscription(HeightMap, "terrain/heightmap", self._on_heightmap, LATCHED)
            node.create_subscription(HeightMapUpdate, "terrain/heightmap_updates", self._on_update, STREAM)
        elif geometry is None:
            raise ValueError("without follow_heights the grid's geometry must be given")

    @property
    def geometry(self) -> GridGeometry:
        if self._geometry is None:
            raise RuntimeError("no heightmap from terrain_node yet (wait_for_node first)")
        return self._geometry

    @property
    def surface(self) -> np.ndarray:
        """The node's heights as the client last heard them, m (follow_heights)."""
        if self._surface is None:
            raise RuntimeError("no heightmap from terrain_node yet (follow_heights, then wait_for_node)")
        return self._surface

    def _on_heightmap(self, msg: HeightMap) -> None:
        info = msg.info
        self._geometry = GridGeometry(info.width, info.height, info.resolution, info.origin.position.x,
                                      info.origin.position.y)
        self._surface = heightmap_array(msg).astype(np.float64)
        self._changed = (0, 0, info.height - 1, info.width - 1)

    def _on_update(self, msg: HeightMapUpdate) -> None:
        if self._surface is not None:
            apply_update(self._surface, msg)
            self._changed = union_box(self._changed, (msg.y, msg.x, msg.y + msg.height - 1, msg.x + msg.width - 1))

    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """The node's heights at world (x, y) as the client last heard them: (z, valid)."""
        return bilinear_heights(self.geometry, self.surface, x, y)

    def wait_for_node(self, timeout_s: float = 120.0) -> bool:
        """Until the node's heightmap is in (follow_heights) and every body's topics are matched."""
        def ready() -> bool:
            return ((self._surface is not None or not self._follow) and self._clock.get_subscription_count() > 0
                    and all(p.get_subscription_count() > 0 for p in self._pubs.values())
                    and all(s.get_publisher_count() > 0 for s in self._contact_subs))
        return self.spin_until(ready, timeout_s)

    def add_body(self, body: RigidBody) -> None:
        """A body the node has as kinematic on its pose topic (its parameters say so)."""
        name = body.name
        self.names.append(name)
        self._targets[name] = (np.asarray(body.position, dtype=np.float64), np.array([1.0, 0.0, 0.0, 0.0]))
        self._pubs[name] = self.node.create_publisher(PoseStamped, f"bodies/{name}/pose", 10)
        received: list = []
        self._contacts[name] = received
        self._contact_subs.append(self.node.create_subscription(BodyContact, f"bodies/{name}/contact",
                                                                received.append, 10))

    def set_body_pose(self, name: str, position, orientation=None, angular_velocity=None) -> None:
        """The pose for the next step. The node takes a wheel's spin from successive orientations:
        a twist on its own topic could reach the node after the pose that steps it, and a run would
        then depend on which callback came first."""
        _, last_q = self._targets[name]
        self._targets[name] = (np.asarray(position, dtype=np.float64),
                               last_q if orientation is None else np.asarray(orientation, dtype=np.float64))

    def step(self) -> RemoteStep:
        """The node's next step at the bodies' targets; its contacts. Sent again every RESEND_S
        until answered (the same stamps: the node takes a step once)."""
        t = self.time + self.dt
        counts = {name: len(self._contacts[name]) for name in self.names}
        deadline = time.monotonic() + self.timeout_s
        while True:
            self._send(t)
            if self.spin_until(lambda: all(len(self._contacts[n]) > counts[n] for n in self.names),
                               min(RESEND_S, max(deadline - time.monotonic(), 0.0))):
                break
            if time.monotonic() >= deadline:
                raise TimeoutError(f"terrain_node did not answer the step at {t:.3f} s in {self.timeout_s:.0f} s")
        self.time = t
        bodies = []
        for name in self.names:
            msg = self._contacts[name][-1]
            del self._contacts[name][:-1]
            bodies.append(RemoteBodyReport(name, contact_law_from_msg(msg), msg.sinkage_m, msg.normal_load_n,
                                           np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z]),
                                           msg))
        changed, self._changed = self._changed, None
        return RemoteStep(t, bodies, changed)

    def _send(self, t: float) -> None:
        for name in self.names:
            position, quat = self._targets[name]
            pose = PoseStamped()
            pose.header.frame_id = self.frame_id
            set_stamp(pose.header.stamp, t)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(c) for c in position)
            q = pose.pose.orientation
            q.w, q.x, q.y, q.z = (float(c) for c in quat)
            self._pubs[name].publish(pose)
        clock = Clock()
        set_stamp(clock.clock, t + CLOCK_LEAD_S)
        self._clock.publish(clock)
