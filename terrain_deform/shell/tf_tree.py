"""A transform tree over /tf and /tf_static samples, for where tf2_ros does not import (ROS-free).

It follows tf2's BufferCore (geometry2, jazzy) rule for rule, so that the node resolves a body the
same way on both of its tf paths:
- a sample (parent, child, stamp, translation, rotation) maps points of the child frame into the
  parent frame; frame ids lose one leading '/' (tf2's stripSlash) when stored;
- a sample is refused for an empty or self parent, NaN, or a rotation with | |q|^2 - 1 | >= 0.01
  (tf2's QUATERNION_NORMALIZATION_TOLERANCE); accepted rotations are normalised here (tf2 keeps
  them as sent, which scales rotated vectors by up to 1 %);
- every sample keeps its own parent, so a frame that is reparented keeps its history; a lookup
  between two samples with different parents takes the older one, without interpolation;
- dynamic samples are kept for cache_s after the newest (older arrivals are refused), static ones
  hold for all time; a frame switching between static and dynamic starts a new history;
- between two samples: linear in translation, spherical in rotation; outside them, and at any
  time other than its stamp for a frame with one sample, ExtrapolationError;
- time 0 means the latest time all links between the two frames have in common.

`lookup_transform(target, source, t)` is BufferCore's lookup. `lookup(target, source, t,
max_age_s)` is the node's policy on top, the same for tf2_ros (tf_input.Tf2RosInput): at t where
the links cover it, else at their latest common time if that is within max_age_s of t (a
publisher's newest pose is always a little behind the step that asks for it), else
StaleTransform. Frames without a chain between them are a TransformGap.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from ..core.math3d import conjugate, quaternion_product, rotate, slerp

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
        inverse = conjugate(self.rotation)
        rx, ry, rz = rotate(inverse, self.translation)
        return Transform((-rx, -ry, -rz), inverse)


IDENTITY = Transform((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


class ExtrapolationError(StaleTransform):
    """The links do not cover the requested time (tf2's ExtrapolationException)."""


QUATERNION_TOLERANCE = 1e-2  # on | |q|^2 - 1 |, as tf2's setTransform


def strip_slash(frame: str) -> str:
    """tf2's stripSlash: one leading '/' is dropped."""
    return frame[1:] if frame.startswith("/") else frame


class _Link:
    """The samples of one child frame, each with its parent: one static sample, or a time series."""

    def __init__(self, static: bool):
        self.static = static
        self.stamps: list[float] = []
        self.samples: list[tuple[str, Transform]] = []  # (parent, transform), in stamp order

    def add(self, stamp: float, parent: str, transform: Transform, cache_s: float) -> None:
        if self.static:
            self.stamps, self.samples = [stamp], [(parent, transform)]
            return
        if self.stamps and stamp < self.stamps[-1] - cache_s:
            raise ValueError(f"sample at {stamp:.3f} s is older than the cache ({cache_s:g} s behind the newest, "
                             f"{self.stamps[-1]:.3f} s)")
        k = bisect.bisect_right(self.stamps, stamp)
        if k > 0 and self.stamps[k - 1] == stamp:  # the same instant again: the newer value wins
            self.samples[k - 1] = (parent, transform)
        else:
            self.stamps.insert(k, stamp)
            self.samples.insert(k, (parent, transform))
        cut = bisect.bisect_left(self.stamps, self.stamps[-1] - cache_s)
        if cut:
            del self.stamps[:cut], self.samples[:cut]

    @property
    def latest(self) -> tuple[float, str]:
        """(stamp of the newest sample, 0 for a static link; its parent)."""
        return (0.0 if self.static else self.stamps[-1]), self.samples[-1][0]

    def at(self, t: float, child: str) -> tuple[str, Transform]:
        """(parent, transform) at t; t == 0: the newest."""
        if self.static:
            return self.samples[0]
        stamps = self.stamps
        if t == 0.0:
            return self.samples[-1]
        k = bisect.bisect_left(stamps, t)
        if k < len(stamps) and stamps[k] == t:
            return self.samples[k]
        if 0 < k < len(stamps):
            (parent_a, a), (parent_b, b) = self.samples[k - 1], self.samples[k]
            if parent_a != parent_b:  # reparented between the two: the older sample, as tf2
                return parent_a, a
            s = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1])
            translation = tuple(ca + s * (cb - ca) for ca, cb in zip(a.translation, b.translation))
            return parent_a, Transform(translation, slerp(a.rotation, b.rotation, s))
        side = "past" if k == 0 else "future"
        raise ExtrapolationError(f"lookup of {child!r} at {t:.3f} s would require extrapolation into the {side}: "
                                 f"samples cover {stamps[0]:.3f} to {stamps[-1]:.3f} s")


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
        """Add one sample; ValueError (nothing stored) when tf2 would refuse it."""
        parent, child = strip_slash(parent), strip_slash(child)
        if not parent or not child or parent == child:
            raise ValueError(f"transform {parent!r} -> {child!r}: both frames must be named and differ")
        t = tuple(float(c) for c in translation)
        q = tuple(float(c) for c in rotation_wxyz)
        if len(t) != 3 or len(q) != 4 or not all(map(math.isfinite, (*t, *q, stamp_s))):
            raise ValueError(f"transform {parent!r} -> {child!r}: NaN or inf")
        norm2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
        if not abs(norm2 - 1.0) < QUATERNION_TOLERANCE:
            raise ValueError(f"transform {parent!r} -> {child!r}: rotation has squared length {norm2:.4g}, "
                             f"more than {QUATERNION_TOLERANCE:g} from 1")
        link = self._links.get(child)
        if link is None or link.static != static:
            link = _Link(static)
        norm = math.sqrt(norm2)
        link.add(float(stamp_s), parent, Transform(t, tuple(c / norm for c in q)), self.cache_s)
        self._links[child] = link
        self._frames.update((parent, child))

    def _walk(self, frame: str, t: float) -> tuple[list[tuple[str, Transform | None]], ExtrapolationError | None]:
        """[(frame, its transform into the next one)...] up to its root or the first link that does
        not cover t (the last entry has None), and that link's error if one stopped the walk."""
        walked: list[tuple[str, Transform | None]] = []
        while True:
            link = self._links.get(frame)
            if link is None:
                walked.append((frame, None))
                return walked, None
            try:
                parent, transform = link.at(t, frame)
            except ExtrapolationError as error:
                walked.append((frame, None))
                return walked, error
            walked.append((frame, transform))
            frame = parent
            if len(walked) > MAX_DEPTH:
                raise TransformGap(f"the parents of {walked[0][0]!r} form a cycle")

    def _check_frames(self, target: str, source: str) -> None:
        for frame in (target, source):
            if frame not in self._frames:
                raise TransformGap(f"frame {frame!r} does not exist")

    def lookup_transform(self, target: str, source: str, time_s: float) -> tuple[Transform, float]:
        """tf2's lookupTransform: (pose of source in target, the time it is for); time 0: the
        latest common time. ExtrapolationError, TransformGap."""
        if source == target:
            return IDENTITY, time_s
        self._check_frames(target, source)
        if time_s == 0.0:
            time_s = self.latest_common_time(target, source)
        up, up_error = self._walk(source, time_s)
        down, down_error = self._walk(target, time_s)
        in_down = {frame: k for k, (frame, _) in enumerate(down)}
        common = next((k for k, (frame, _) in enumerate(up) if frame in in_down), None)
        if common is None:
            error = up_error or down_error
            if error is not None:
                raise error
            raise TransformGap(f"no chain of transforms joins {source!r} (root {up[-1][0]!r}) and "
                               f"{target!r} (root {down[-1][0]!r})")
        source_in_common = IDENTITY
        for _, transform in up[:common]:
            assert transform is not None
            source_in_common = transform.compose(source_in_common)
        target_in_common = IDENTITY
        for _, transform in down[:in_down[up[common][0]]]:
            assert transform is not None
            target_in_common = transform.compose(target_in_common)
        return target_in_common.inverse().compose(source_in_common), time_s

    def latest_common_time(self, target: str, source: str) -> float:
        """tf2's getLatestCommonTime: the newest time every dynamic link between the two frames
        has (0 when all are static)."""
        if source == target:
            return 0.0
        self._check_frames(target, source)

        def newest_up(frame: str) -> list[tuple[str, float]]:
            out: list[tuple[str, float]] = []
            while frame in self._links and len(out) <= MAX_DEPTH:
                stamp, parent = self._links[frame].latest
                out.append((frame, stamp))
                frame = parent
            out.append((frame, 0.0))
            return out

        up, down = newest_up(source), newest_up(target)
        in_down = {frame: k for k, (frame, _) in enumerate(down)}
        common = next((k for k, (frame, _) in enumerate(up) if frame in in_down), None)
        if common is None:
            raise TransformGap(f"no chain of transforms joins {source!r} and {target!r}")
        stamps = [stamp for _, stamp in up[:common]] + [stamp for _, stamp in down[:in_down[up[common][0]]]]
        dynamic = [stamp for stamp in stamps if stamp != 0.0]
        return min(dynamic) if dynamic else 0.0

    def lookup(self, target: str, source: str, time_s: float, max_age_s: float) -> Transform:
        """The node's policy (module docstring): at time_s, or at the links' latest common time
        when that is at most max_age_s away."""
        try:
            return self.lookup_transform(target, source, time_s)[0]
        except ExtrapolationError as error:
            latest = self.latest_common_time(target, source)
            age = time_s - latest
            if abs(age) > max_age_s:
                raise StaleTransform(f"{target} -> {source}: the newest common transform is {age:.3f} s older "
                                     f"than the requested time (limit {max_age_s:g} s); {error}") from None
            return self.lookup_transform(target, source, latest)[0]
