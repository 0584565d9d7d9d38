"""Validation of what arrives from outside, with counted, rate-limited rejections (ROS-free).

The node asks the guard before anything reaches the simulator. A rejection is counted under a
short reason code (reported in /diagnostics) and logged at most once per `log_period_s` per
reason, so a flood of bad messages cannot flood the log either.
"""
from __future__ import annotations

import logging
import math
import time
from collections import Counter
from typing import Protocol

import numpy as np

from ..core.explosion import MIN_TNT_MASS_KG
from ..core.math3d import unit_quaternion
from .settings import Limits

log = logging.getLogger(__name__)


class TokenBucket:
    """At most `rate` events per second on average, bursts up to `burst`."""

    def __init__(self, rate: float, burst: float | None = None, clock=time.monotonic):
        self.rate = float(rate)
        self.burst = float(burst if burst is not None else max(1.0, rate))
        self._tokens = self.burst
        self._clock = clock
        self._last = clock()

    def allow(self) -> bool:
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate)
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class Area(Protocol):
    """Where charges may go off: the grid (core.grid.GridGeometry), or a world (core.world.WorldExtent)."""

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool: ...


class InputGuard:
    def __init__(self, geometry: Area, frame_id: str, limits: Limits,
                 log_period_s: float = 2.0, warn=None, clock=time.monotonic):
        self.geometry = geometry
        self.frame_id = frame_id
        self.limits = limits
        self.rejected: Counter = Counter()
        self._log_period = log_period_s
        self._last_logged: dict[str, float] = {}
        self._warn = warn or log.warning
        self._clock = clock
        self.explosion_rate = TokenBucket(limits.max_explosions_per_s, clock=clock)
        self.edit_rate = TokenBucket(limits.max_edits_per_s, clock=clock)

    def set_limits(self, limits: Limits) -> None:
        self.limits = limits
        self.explosion_rate = TokenBucket(limits.max_explosions_per_s, clock=self._clock)
        self.edit_rate = TokenBucket(limits.max_edits_per_s, clock=self._clock)

    def reject(self, reason: str, detail: str) -> str:
        """Count a rejection and log it unless this reason was logged recently."""
        self.rejected[reason] += 1
        now = self._clock()
        if now - self._last_logged.get(reason, -math.inf) >= self._log_period:
            self._last_logged[reason] = now
            self._warn(f"rejected input ({reason}, {self.rejected[reason]} so far): {detail}")
        return reason

    # Each check returns None when the input is acceptable, else the reason (already counted).
    def check_frame(self, frame_id: str, what: str) -> str | None:
        if frame_id != self.frame_id:
            return self.reject("wrong_frame", f"{what} in frame {frame_id!r}, terrain frame is {self.frame_id!r}")
        return None

    def check_explosion(self, frame_id: str, position, tnt_mass_kg: float, ground_z: float,
                        rate_limited: bool = True) -> str | None:
        p = np.asarray(position, dtype=np.float64)
        lim = self.limits
        if not (np.all(np.isfinite(p)) and math.isfinite(tnt_mass_kg)):
            return self.reject("not_finite", "explosion with NaN or inf position or mass")
        bad_frame = self.check_frame(frame_id, "explosion")
        if bad_frame:
            return bad_frame
        if tnt_mass_kg <= 0.0:
            return self.reject("nonpositive_mass", f"tnt_mass_kg = {tnt_mass_kg} must be > 0")
        if tnt_mass_kg < MIN_TNT_MASS_KG:
            return self.reject("mass_below_limit", f"tnt_mass_kg = {tnt_mass_kg:g} below the model's "
                                                   f"{MIN_TNT_MASS_KG:g} kg")
        if tnt_mass_kg > lim.max_tnt_mass_kg:
            return self.reject("mass_above_limit",
                               f"tnt_mass_kg = {tnt_mass_kg} above limits.max_tnt_mass_kg = {lim.max_tnt_mass_kg}")
        if not self.geometry.contains_xy(p[0], p[1], lim.charge_margin_m):
            return self.reject("outside_terrain", f"charge at ({p[0]:.1f}, {p[1]:.1f}) is outside the terrain")
        if math.isfinite(ground_z):
            if p[2] < ground_z - lim.max_charge_depth_m:
                return self.reject("too_deep", f"charge {ground_z - p[2]:.1f} m below ground "
                                               f"(limit {lim.max_charge_depth_m} m)")
            if p[2] > ground_z + lim.max_charge_height_m:
                return self.reject("too_high", f"charge {p[2] - ground_z:.1f} m above ground "
                                               f"(limit {lim.max_charge_height_m} m)")
        if rate_limited and not self.explosion_rate.allow():
            return self.reject("explosion_rate", f"more than {lim.max_explosions_per_s} explosions per second")
        return None

    def check_edit_rate(self) -> str | None:
        if not self.edit_rate.allow():
            return self.reject("edit_rate", f"more than {self.limits.max_edits_per_s} terrain edits per second")
        return None

    def check_stamp(self, stamp_s: float, now_s: float, last_s: float | None, what: str) -> str | None:
        """A zero stamp means 'now' (unstamped publishers) and passes; others may not lie ahead
        of the node clock beyond the limit, nor before the last accepted stamp of the source."""
        if stamp_s == 0.0:
            return None
        ahead = stamp_s - now_s
        if ahead > self.limits.max_future_stamp_s:
            return self.reject("future_stamp", f"{what} stamped {ahead:.3f} s ahead of the node clock "
                                               f"(limit {self.limits.max_future_stamp_s} s)")
        if last_s is not None and stamp_s < last_s:
            return self.reject("out_of_order", f"{what} stamped {last_s - stamp_s:.3f} s before the last one accepted")
        return None

    def check_pose(self, frame_id: str, position, orientation, current) -> str | None:
        p = np.asarray(position, dtype=np.float64)
        q = np.asarray(orientation, dtype=np.float64)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            return self.reject("not_finite", "pose with NaN or inf")
        bad_frame = self.check_frame(frame_id, "pose")
        if bad_frame:
            return bad_frame
        try:
            unit_quaternion(q)
        except ValueError as error:
            return self.reject("bad_quaternion", f"pose orientation: {error}")
        with np.errstate(over="ignore", invalid="ignore"):  # a jump that overflows is inf: refused
            jump = float(np.linalg.norm(p - np.asarray(current)))
        if jump > self.limits.max_pose_jump_m:
            return self.reject("pose_jump", f"pose jumps {jump:.1f} m (limit {self.limits.max_pose_jump_m} m)")
        return None

    def check_height_query(self, x, y) -> str | None:
        if len(x) != len(y):
            return self.reject("length_mismatch", f"get_heights with {len(x)} x and {len(y)} y values")
        if len(x) > self.limits.max_height_queries:
            return self.reject("too_many_points",
                               f"get_heights with {len(x)} points (limit {self.limits.max_height_queries})")
        return None
