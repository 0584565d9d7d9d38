"""A transform tree over /tf and /tf_static samples, for where tf2_ros does not import (ROS-free).

tf's conventions: a sample (parent, child, stamp, translation, rotation) maps points of the child
frame into the parent frame; each frame has one parent (the newest sample's), static samples hold
for all time, dynamic ones are kept for `cache_s` and interpolated between (linear in translation,
spherical in rotation). `lookup(target, source, t)` chains the links from both frames up to their
nearest common ancestor, e.g. map <- odom <- base_link <- wheel, and returns the source frame's
pose in the target frame at t.

A link whose samples do not cover t is stale unless its nearest sample is within max_age_s of t
(a publisher's newest pose is always a little behind the step that asks for it); frames without
a chain between them are a gap. Both raise, and the caller keeps what it had.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

MAX_DEPTH = 256  # links from a frame to its root; more means a cycle


class TransformGap(LookupError):
    """No chain of transforms connects the two frames."""


class StaleTransform(LookupError):
    """A link of the chain has no sample within max_age_s of the requested time."""


@dataclass(frozen=True)
class Transform:
    """Maps points of a child frame into its parent: p_parent = R(rotation) p_child + translation."""

    translation: np.ndarray  # (3,) m
    rotation: np.ndarray  # (4,) unit quaternion (w, x, y, z)

    def compose(self, inner: Transform) -> Transform:
        """self o inner: first inner (child -> middle), then self (middle -> parent)."""
        return Transform(self.translation + rotate(self.rotation, inner.translation),
                         quaternion_product(self.rotation, inner.rotation))

    def inverse(self) -> Transform:
        conjugate = self.rotation * np.array([1.0, -1.0, -1.0, -1.0])
        return Transform(-rotate(conjugate, self.translation), conjugate)


IDENTITY = Transform(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w = q[0]
    u = q[1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    dot = float(np.dot(a, b))
    if dot < 0.0:  # the shorter way round
        b, dot = -b, -dot
    if dot > 0.9995:  # nearly equal: linear, renormalised
        q = a + s * (b - a)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1.0 - s) * theta) * a + math.sin(s * theta) * b) / math.sin(theta)


def angular_velocity(q_from: np.ndarray, q_to: np.ndarray, dt: float) -> np.ndarray:
    """The constant angular velocity (rad/s, in the frame both orientations are given in) that
    turns q_from into q_to in dt seconds, the short way round."""
    delta = quaternion_product(q_to, q_from * np.array([1.0, -1.0, -1.0, -1.0]))
    if delta[0] < 0.0:
        delta = -delta
    s = float(np.linalg.norm(delta[1:]))
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, delta[0])
    return delta[1:] / s * (angle / dt)


class _Link:
    """The samples of one child frame: one static transform, or a time series."""

    def __init__(self, parent: str, static: bool):
        self.parent = parent
        self.static = static
        self.stamps: list[float] = []
        self.samples: list[Transform] = []

    def add(self, stamp: float, transform: Transform, cache_s: float) -> None:
        if self.static:
            self.stamps, self.samples = [stamp], [transform]
            return
        k = bisect.bisect_right(self.stamps, stamp)
        if k > 0 and self.stamps[k - 1] == stamp:  # the same instant again: the newer value wins
            self.samples[k - 1] = transform
        else:
            self.stamps.insert(k, stamp)
            self.samples.insert(k, transform)
        cut = bisect.bisect_left(self.stamps, self.stamps[-1] - cache_s)
        if cut:
            del self.stamps[:cut], self.samples[:cut]

    def at(self, t: float, max_age_s: float, child: str) -> Transform:
        if self.static:
            return self.samples[0]
        stamps = self.stamps
        k = bisect.bisect_left(stamps, t)
        if k < len(stamps) and stamps[k] == t:
            return self.samples[k]
        if 0 < k < len(stamps):
            t0, t1 = stamps[k - 1], stamps[k]
            s = (t - t0) / (t1 - t0)
            a, b = self.samples[k - 1], self.samples[k]
            return Transform(a.translation + s * (b.translation - a.translation), slerp(a.rotation, b.rotation, s))
        nearest = 0 if k == 0 else len(stamps) - 1
        age = abs(t - stamps[nearest])
        if age > max_age_s:
            side = "older" if k == len(stamps) else "newer"
            raise StaleTransform(f"{self.parent} -> {child}: the nearest sample is {age:.3f} s {side} than the "
                                 f"requested time (limit {max_age_s:g} s)")
        return self.samples[nearest]


class TransformTree:
    def __init__(self, cache_s: float = 10.0):
        self.cache_s = float(cache_s)
        self._links: dict[str, _Link] = {}

    @property
    def frames(self) -> set[str]:
        return set(self._links) | {link.parent for link in self._links.values()}

    def set_transform(self, parent: str, child: str, stamp_s: float, translation, rotation_wxyz,
                      static: bool = False) -> None:
        """Add one sample; ValueError (nothing stored) when it is not a usable transform."""
        if not parent or not child or parent == child:
            raise ValueError(f"transform {parent!r} -> {child!r}: both frames must be named and differ")
        t = np.asarray(translation, dtype=np.float64)
        q = np.asarray(rotation_wxyz, dtype=np.float64)
        if t.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))
                                                       and math.isfinite(stamp_s)):
            raise ValueError(f"transform {parent!r} -> {child!r}: NaN or inf")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-3:  # tf2 refuses unnormalised rotations too
            raise ValueError(f"transform {parent!r} -> {child!r}: rotation has length {norm:.4g}, not 1")
        link = self._links.get(child)
        if link is None or link.parent != parent or link.static != static:
            link = self._links[child] = _Link(parent, static)
        link.add(float(stamp_s), Transform(t, q / norm), self.cache_s)

    def _chain(self, frame: str) -> list[str]:
        """frame, its parent, ... up to its root."""
        chain = [frame]
        while chain[-1] in self._links:
            chain.append(self._links[chain[-1]].parent)
            if len(chain) > MAX_DEPTH:
                raise TransformGap(f"the parents of {frame!r} form a cycle")
        return chain

    def _to_ancestor(self, chain: list[str], ancestor: str, t: float, max_age_s: float) -> Transform:
        """Pose of chain[0] in `ancestor` (a member of the chain)."""
        pose = IDENTITY
        for child in chain[:chain.index(ancestor)]:
            pose = self._links[child].at(t, max_age_s, child).compose(pose)
        return pose

    def _joined(self, target: str, source: str) -> tuple[list[str], list[str], str]:
        """Both frames' chains and their nearest common ancestor."""
        known = self.frames
        for frame in (target, source):
            if frame not in known:
                raise TransformGap(f"frame {frame!r} has never been published")
        source_chain = self._chain(source)
        target_chain = self._chain(target)
        in_target = set(target_chain)
        common = next((f for f in source_chain if f in in_target), None)
        if common is None:
            raise TransformGap(f"no chain of transforms joins {source!r} (root {source_chain[-1]!r}) and "
                               f"{target!r} (root {target_chain[-1]!r})")
        return target_chain, source_chain, common

    def lookup(self, target: str, source: str, time_s: float, max_age_s: float) -> Transform:
        """Pose of the source frame in the target frame at time_s (maps source points into target)."""
        if source == target:
            return IDENTITY
        target_chain, source_chain, common = self._joined(target, source)
        source_in_common = self._to_ancestor(source_chain, common, time_s, max_age_s)
        target_in_common = self._to_ancestor(target_chain, common, time_s, max_age_s)
        return target_in_common.inverse().compose(source_in_common)

    def latest_time(self, target: str, source: str) -> float:
        """The newest time every dynamic link between the frames has a sample for (inf: all static)."""
        if source == target:
            return math.inf
        target_chain, source_chain, common = self._joined(target, source)
        links = [self._links[f] for f in source_chain[:source_chain.index(common)]]
        links += [self._links[f] for f in target_chain[:target_chain.index(common)]]
        return min((link.stamps[-1] for link in links if not link.static), default=math.inf)
