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
    """Maps points of a child frame into its parent: p_parent = R(rotation) p_child + translation.
    Plain float tuples: a lookup composes a handful of these per body and step, where numpy's
    per-call overhead on 3- and 4-vectors would cost twenty times the arithmetic."""

    translation: tuple  # (x, y, z) m
    rotation: tuple  # unit quaternion (w, x, y, z)

    def compose(self, inner: Transform) -> Transform:
        """self o inner: first inner (child -> middle), then self (middle -> parent)."""
        rx, ry, rz = rotate(self.rotation, inner.translation)
        tx, ty, tz = self.translation
        return Transform((tx + rx, ty + ry, tz + rz), quaternion_product(self.rotation, inner.rotation))

    def inverse(self) -> Transform:
        w, x, y, z = self.rotation
        conjugate = (w, -x, -y, -z)
        rx, ry, rz = rotate(conjugate, self.translation)
        return Transform((-rx, -ry, -rz), conjugate)


IDENTITY = Transform((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def quaternion_product(a, b) -> tuple:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def rotate(q, v) -> tuple:
    """R(q) v, as v + 2 w (u x v) + 2 u x (u x v)."""
    w, ux, uy, uz = q
    vx, vy, vz = v
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return (vx + w * tx + uy * tz - uz * ty,
            vy + w * ty + uz * tx - ux * tz,
            vz + w * tz + ux * ty - uy * tx)


def slerp(a, b, s: float) -> tuple:
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:  # the shorter way round
        b, dot = tuple(-c for c in b), -dot
    if dot > 0.9995:  # nearly equal: linear, renormalised
        q = [ca + s * (cb - ca) for ca, cb in zip(a, b)]
        norm = math.sqrt(sum(c * c for c in q))
        return tuple(c / norm for c in q)
    theta = math.acos(dot)
    wa, wb = math.sin((1.0 - s) * theta), math.sin(s * theta)
    st = math.sin(theta)
    return tuple((wa * ca + wb * cb) / st for ca, cb in zip(a, b))


def angular_velocity(q_from, q_to, dt: float) -> np.ndarray:
    """The constant angular velocity (rad/s, in the frame both orientations are given in) that
    turns q_from into q_to in dt seconds, the short way round."""
    w, x, y, z = q_from
    delta = quaternion_product(q_to, (w, -x, -y, -z))
    if delta[0] < 0.0:
        delta = tuple(-c for c in delta)
    s = math.sqrt(delta[1] * delta[1] + delta[2] * delta[2] + delta[3] * delta[3])
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, delta[0])
    return np.array(delta[1:]) / s * (angle / dt)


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
            translation = tuple(ca + s * (cb - ca) for ca, cb in zip(a.translation, b.translation))
            return Transform(translation, slerp(a.rotation, b.rotation, s))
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
        self._frames: set[str] = set()  # every frame named by a sample, as parent or child

    @property
    def frames(self) -> set[str]:
        return set(self._frames)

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
            self._frames.update((parent, child))
        link.add(float(stamp_s), Transform(tuple(t.tolist()), tuple((q / norm).tolist())), self.cache_s)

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
        for frame in (target, source):
            if frame not in self._frames:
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
