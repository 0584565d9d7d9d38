"""The kinematic bodies' inputs between their messages and the next step, without rclpy: the
latest accepted pose of each (a flood costs only the conversion), the stamps lockstep waits for,
and the spin each pose is applied with (a twist while fresh, else tf's, else the turn since the
pose before)."""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..core.math3d import angular_velocity, rotation
from .input_guard import InputGuard

TWIST_HOLD_S = 0.5  # a body's twist message sets its spin for this long; after it, poses do
NOT_TURNING = np.zeros(3)


class PendingPose(NamedTuple):
    position: tuple
    orientation: tuple  # (w, x, y, z), checked by the guard (finite, not about zero)
    stamp: float | None  # s, node clock; None: unstamped (the simulated time is used)
    spin: np.ndarray | None  # rad/s in the terrain frame where tf gave one


class BodyInputs:
    def __init__(self, guard: InputGuard, kinematic: list[str], tf_bodies: dict[str, str]):
        self.guard = guard
        self.kinematic = set(kinematic)
        self.tf_bodies = dict(tf_bodies)  # body name -> its tf frame
        self.pending: dict[str, PendingPose] = {}
        self.last_stamp: dict[str, float] = {}
        self._applied: dict[str, tuple[float, tuple]] = {}  # sample time, orientation
        self._twist: dict[str, tuple[float, np.ndarray]] = {}  # node time, angular velocity (terrain frame)

    def accept_pose(self, name: str, frame_id: str, stamp: float, position, orientation, current, now: float) -> bool:
        """A pose from a topic (stamp 0: unstamped); current is the body's position now. False
        when refused (counted by the guard)."""
        if name not in self.kinematic:
            self.guard.reject("dynamic_body", f"pose for {name!r}, which is dynamic (its pose is integrated)")
            return False
        if self.guard.check_pose(frame_id, position, orientation, current):
            return False
        if self.guard.check_stamp(stamp, now, self.last_stamp.get(name), f"pose of {name!r}"):
            return False
        if stamp != 0.0:
            self.last_stamp[name] = stamp
        self.pending[name] = PendingPose(position, orientation, stamp if stamp != 0.0 else None, None)
        return True

    def accept_tf_pose(self, name: str, frame_id: str, position, orientation, current, step_time: float,
                       spin: Callable[[], np.ndarray | None]) -> bool:
        """A tf body's pose looked up for step_time; spin() gives tf's angular velocity for it (or
        None), asked only for an accepted pose."""
        if self.guard.check_pose(frame_id, position, orientation, current):
            return False
        self.pending[name] = PendingPose(tuple(position), tuple(orientation), step_time, spin())
        return True

    def accept_twist(self, name: str, frame_id: str, omega, body_orientation, now: float) -> bool:
        """A twist's angular velocity: in the terrain frame, or in the body's own axes when
        frame_id names the body (or its tf frame)."""
        omega = np.asarray(omega, dtype=np.float64)
        if not np.all(np.isfinite(omega)):
            self.guard.reject("not_finite", f"twist of {name!r} with NaN or inf")
            return False
        if frame_id in (name, self.tf_bodies.get(name)):
            omega = rotation(np.asarray(body_orientation, dtype=np.float64)) @ omega
        elif self.guard.check_frame(frame_id, f"twist of {name!r}"):
            return False
        self._twist[name] = (now, omega)
        return True

    def terrain_replaced(self) -> None:
        """After a reset or a load: no pose pending, and the next one starts a new turn."""
        self.pending.clear()
        self._applied.clear()

    def poses_in_for(self, step_time: float, dt: float) -> bool:
        """Lockstep: whether every kinematic body on a pose topic has its pose for step_time (a
        stamp within half a step of it: a client's /clock may lead its stamps a little)."""
        since = step_time - 0.5 * dt
        return all(self.last_stamp.get(name, -math.inf) >= since
                   for name in self.kinematic if name not in self.tf_bodies)

    def take(self, now: float, sim_time: float) -> list[tuple[str, tuple, tuple, np.ndarray | None]]:
        """The pending poses, each with the angular velocity to apply it with (None: keep the
        one it has), in the order they came; none pending afterwards."""
        taken = [(name, p.position, p.orientation, self._spin_of(name, p, now, sim_time))
                 for name, p in self.pending.items()]
        self.pending.clear()
        return taken

    def _spin_of(self, name: str, pose: PendingPose, now: float, sim_time: float) -> np.ndarray | None:
        """Its twist while fresh, else tf's spin, else the turn from the last pose applied over
        the time between the two (their stamps; the simulated time where a pose is unstamped)."""
        twist = self._twist.get(name)
        if twist is not None and now - twist[0] <= TWIST_HOLD_S:
            return twist[1]
        if pose.spin is not None:
            return pose.spin
        t = sim_time if pose.stamp is None else pose.stamp
        last = self._applied.get(name)
        if last is not None and t <= last[0]:
            return None
        self._applied[name] = (t, pose.orientation)
        if last is None:
            return None
        if last[1] == pose.orientation:  # not turning (the common case for a pose topic's bodies)
            return NOT_TURNING
        norm = math.sqrt(sum(c * c for c in pose.orientation))  # the guard has checked it is not ~0
        return angular_velocity(last[1], tuple(c / norm for c in pose.orientation), t - last[0])
