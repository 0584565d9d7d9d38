"""terrain_node in lockstep, seen as a terrain by a client that owns /clock.

TerrainOverRos stands in for a TerrainSimulator where a client (MujocoTerrainBridge, or one of
its own) steps a terrain_node that runs with use_sim_time and lockstep: each step() publishes the
bodies' poses stamped at the next step's time, then /clock at that time, and returns
once every body's contact (its ContactLaw) for that step is in. The node steps only when the poses
for its step have arrived (the lockstep parameter) and the client only once it holds the answer,
so two runs are the same, and a slow client only makes the run slower.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from terrain_deform_msgs.msg import BodyContact

from ..convert import contact_law_from_msg
from ..core.bodies import RigidBody
from ..core.contact_law import ContactLaw
from ..core.grid import GridGeometry

CLOCK_START_S = 1.0  # simulated time 0 means "no clock yet" to ROS
CLOCK_LEAD_S = 1e-6  # /clock a hair past the step time, so that the node's floor counts the step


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


def _set_stamp(stamp, seconds: float) -> None:
    stamp.sec = int(math.floor(seconds))
    stamp.nanosec = int(round((seconds - stamp.sec) * 1e9))
    if stamp.nanosec >= 1_000_000_000:
        stamp.sec, stamp.nanosec = stamp.sec + 1, stamp.nanosec - 1_000_000_000


class TerrainOverRos:
    def __init__(self, node: Node, spin_until, geometry: GridGeometry, dt: float, frame_id: str = "map",
                 timeout_s: float = 60.0):
        """node: the client's rclpy node; spin_until(condition, timeout_s) -> bool spins its executor."""
        self.node, self.spin_until, self.geometry, self.dt = node, spin_until, geometry, dt
        self.frame_id, self.timeout_s = frame_id, timeout_s
        self.time = CLOCK_START_S - dt
        self.names: list[str] = []
        self._targets: dict[str, tuple] = {}
        self._pubs: dict[str, Any] = {}
        self._contacts: dict[str, list] = {}
        self._clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=1))

    def add_body(self, body: RigidBody) -> None:
        """A body the node has as kinematic on its pose topic (its parameters say so)."""
        name = body.name
        self.names.append(name)
        self._targets[name] = (np.asarray(body.position, dtype=np.float64), np.array([1.0, 0.0, 0.0, 0.0]))
        self._pubs[name] = self.node.create_publisher(PoseStamped, f"bodies/{name}/pose", 10)
        received: list = []
        self._contacts[name] = received
        self.node.create_subscription(BodyContact, f"bodies/{name}/contact", received.append, 10)

    def set_body_pose(self, name: str, position, orientation=None, angular_velocity=None) -> None:
        """The pose for the next step. The node takes a wheel's spin from successive orientations:
        a twist on its own topic could reach the node after the pose that steps it, and a run would
        then depend on which callback came first."""
        _, last_q = self._targets[name]
        self._targets[name] = (np.asarray(position, dtype=np.float64),
                               last_q if orientation is None else np.asarray(orientation, dtype=np.float64))

    def step(self) -> RemoteStep:
        """The node's next step at the bodies' targets; its contacts."""
        t = self.time + self.dt
        counts = {name: len(self._contacts[name]) for name in self.names}
        for name in self.names:
            position, quat = self._targets[name]
            pose = PoseStamped()
            pose.header.frame_id = self.frame_id
            _set_stamp(pose.header.stamp, t)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(c) for c in position)
            q = pose.pose.orientation
            q.w, q.x, q.y, q.z = (float(c) for c in quat)
            self._pubs[name].publish(pose)
        clock = Clock()
        _set_stamp(clock.clock, t + CLOCK_LEAD_S)
        self._clock.publish(clock)
        answered = self.spin_until(lambda: all(len(self._contacts[n]) > counts[n] for n in self.names),
                                   self.timeout_s)
        if not answered:
            raise TimeoutError(f"terrain_node did not answer the step at {t:.3f} s in {self.timeout_s:.0f} s")
        self.time = t
        bodies = []
        for name in self.names:
            msg = self._contacts[name][-1]
            del self._contacts[name][:-1]
            bodies.append(RemoteBodyReport(name, contact_law_from_msg(msg), msg.sinkage_m, msg.normal_load_n,
                                           np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z]),
                                           msg))
        return RemoteStep(t, bodies)
