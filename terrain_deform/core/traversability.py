"""A traversability cost map for planners, computed from the height grid.

Every node is judged over the robot's footprint: a square window of half-width
w = ceil(footprint_radius / resolution) nodes around it, clipped at the grid's edge (the clipped
window's own counts and sums are used). Over that window:

- a least-squares plane z = a x + b y + c. Over a rectangle of nodes the centred x and y are
  uncorrelated (sum (x - x_mean)(y - y_mean) = 0), so the normal equations in sum 1, x, y, xx, yy,
  xy, z, xz, yz reduce exactly to a = C_xz / C_xx and b = C_yz / C_yy with C the centred sums;
- slope = atan(sqrt(a^2 + b^2)), degrees;
- roughness = the RMS residual of that plane, from sum zz too (negative round-off clamped to 0);
- step = max(0, (z_max - z_min) - plane_span), plane_span = |a| (x extent of the window) +
  |b| (y extent): the height jump the plane does not explain. It is 0 on a uniform slope and
  approaches h next to a step of height h (0.82 h with the edge one node inside a window of
  half-width 15, so that with the defaults a kerb is lethal from about 0.12 m; 0 with the edge
  under the window's centre, where the slope takes it).

Slope and roughness are the filters of elevation-mapping traversability estimators; the step is
kept apart from the slope so that a long even slope counts once, through its slope, and a kerb
or crater lip, which a plane fitted across it only half explains, counts through its step.

Cost, int8: 100 (lethal) where slope > max_slope or step > max_step; otherwise
round(99 min(1, (slope / max_slope + step / max_step + roughness / max_roughness) / 3)), with
max_roughness = max_step / 3 unless given. -1 (unknown) where a window holds a non-finite height
(or one beyond +-1000 km); 0 where a window has fewer than 3 nodes.

The window sums come from summed-area tables over the region being updated, in exact integer
arithmetic on heights quantised to 10 micrometres, wrapping modulo 2^64: every window sum, taken
about the window's centre node, is exact whatever region the table spans, so an incremental
update gives bit for bit the costs of a full recompute, and a plane at any altitude is as well
conditioned as one at zero. A window whose relief is beyond what the exact sums hold (hundreds of
metres within a 0.6 m footprint) is lethal; its features read inf. z_max and z_min come from
separable sliding extrema (van Herk / Gil-Werman: row pass, then column pass).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .grid import GridGeometry

LETHAL = 100
UNKNOWN = -1
HEIGHT_QUANTUM_M = 1e-5
MAX_ABS_HEIGHT_M = 1e6
STRIP_NODES = 1 << 18  # nodes of height region per kernel call: its tables stay within a few MB
# Windows whose sums could leave int64 (n R max(R, side) in quanta^2) are lethal, not summed.
EXACT_SUM_LIMIT = float(2 ** 61)


@njit(cache=True)
def _sliding_max(values, half, prefix, suffix, out):
    """out[i] = max(values[max(0, i - half) : i + half + 1]) in O(len) (van Herk / Gil-Werman:
    maxima from each block's start and to each block's end, blocks of the window's length)."""
    n = values.shape[0]
    k = 2 * half + 1
    last_start = 0
    for start in range(0, n, k):
        end = min(start + k, n)
        best = values[start]
        for i in range(start, end):
            best = max(best, values[i])
            prefix[i] = best
        best = values[end - 1]
        for i in range(end - 1, start - 1, -1):
            best = max(best, values[i])
            suffix[i] = best
        last_start = start
    for i in range(min(half, n)):  # clipped at the start: inside the first block
        out[i] = prefix[min(n - 1, i + half)]
    for i in range(half, n):
        lo = i - half
        hi = i + half
        if hi < n:
            out[i] = max(suffix[lo], prefix[hi])
        elif lo >= last_start:  # clipped at the end, inside the last block
            out[i] = suffix[lo]
        else:
            out[i] = max(suffix[lo], prefix[n - 1])


@njit(cache=True)
def _sliding_max_down(values, half, row0, rows, prefix, suffix, out):
    """out[i, :] = the max of values over rows row0 + i - half .. row0 + i + half (clipped), all
    columns at once, so that every pass runs along contiguous rows."""
    n, cols = values.shape
    k = 2 * half + 1
    last_start = 0
    for start in range(0, n, k):
        end = min(start + k, n)
        prefix[start] = values[start]
        for r in range(start + 1, end):
            for j in range(cols):
                prefix[r, j] = max(prefix[r - 1, j], values[r, j])
        suffix[end - 1] = values[end - 1]
        for r in range(end - 2, start - 1, -1):
            for j in range(cols):
                suffix[r, j] = max(suffix[r + 1, j], values[r, j])
        last_start = start
    for i in range(rows):
        r = row0 + i
        lo = r - half
        hi = r + half
        if lo < 0:
            out[i] = prefix[min(n - 1, hi)]
        elif hi < n:
            for j in range(cols):
                out[i, j] = max(suffix[lo, j], prefix[hi, j])
        elif lo >= last_start:
            out[i] = suffix[lo]
        else:
            for j in range(cols):
                out[i, j] = max(suffix[lo, j], prefix[n - 1, j])


@njit(cache=True)
def _box_sum(table, r0, c0, r1, c1):
    """Sum over rows r0..r1, cols c0..c1 (inclusive) of a summed-area table, modulo 2^64."""
    return table[r1 + 1, c1 + 1] - table[r0, c1 + 1] - table[r1 + 1, c0] + table[r0, c0]


@njit(cache=True, inline="always")
def _set_features(slope_deg, step_m, roughness_m, i, j, slope, step, roughness):
    slope_deg[i, j] = slope
    step_m[i, j] = step
    roughness_m[i, j] = roughness


@njit(cache=True)
def strip_costs(heights, row0, col0, rows, cols, half, resolution, quantum, max_abs_height, max_slope_deg,
                max_step_m, max_roughness_m, cost, with_features, slope_deg, step_m, roughness_m):
    """Costs of the nodes heights[row0 : row0 + rows, col0 : col0 + cols] into cost (rows, cols).

    heights (float64) is the region holding every window of those nodes, the target dilated by
    half and clipped at the grid's edge, so clipping a window to the region clips it to the grid.
    With with_features, slope (deg), step (m) and roughness (m) go to the three float32 arrays too.
    """
    n_rows, n_cols = heights.shape
    per_quantum = 1.0 / quantum
    quantised = np.empty((n_rows, n_cols), dtype=np.int64)
    bad = np.zeros((n_rows + 1, n_cols + 1), dtype=np.int64)
    # Sums of z, u z, v z and z z (u, v: region column and row): uint64 wraps by definition.
    sum_z = np.zeros((n_rows + 1, n_cols + 1), dtype=np.uint64)
    sum_uz = np.zeros((n_rows + 1, n_cols + 1), dtype=np.uint64)
    sum_vz = np.zeros((n_rows + 1, n_cols + 1), dtype=np.uint64)
    sum_zz = np.zeros((n_rows + 1, n_cols + 1), dtype=np.uint64)
    for r in range(n_rows):
        v = np.uint64(r)
        bad_row = 0
        z_row = np.uint64(0)
        uz_row = np.uint64(0)
        vz_row = np.uint64(0)
        zz_row = np.uint64(0)
        for c in range(n_cols):
            h = heights[r, c]
            q = np.int64(0)
            if abs(h) <= max_abs_height:  # false for NaN too
                q = np.int64(math.floor(h * per_quantum + 0.5))
            else:
                bad_row += 1
            quantised[r, c] = q
            zq = np.uint64(q)
            z_row += zq
            uz_row += np.uint64(c) * zq
            vz_row += v * zq
            zz_row += zq * zq
            bad[r + 1, c + 1] = bad[r, c + 1] + bad_row
            sum_z[r + 1, c + 1] = sum_z[r, c + 1] + z_row
            sum_uz[r + 1, c + 1] = sum_uz[r, c + 1] + uz_row
            sum_vz[r + 1, c + 1] = sum_vz[r, c + 1] + vz_row
            sum_zz[r + 1, c + 1] = sum_zz[r, c + 1] + zz_row

    # Window extrema, separable: along each region row, then down the target columns.
    longest = max(n_rows, n_cols)
    line = np.empty(longest, dtype=np.int64)
    prefix = np.empty(longest, dtype=np.int64)
    suffix = np.empty(longest, dtype=np.int64)
    extreme = np.empty(longest, dtype=np.int64)
    row_max = np.empty((n_rows, cols), dtype=np.int64)
    row_min_neg = np.empty((n_rows, cols), dtype=np.int64)  # max of -z: the min, negated
    for r in range(n_rows):
        _sliding_max(quantised[r], half, prefix[:n_cols], suffix[:n_cols], extreme[:n_cols])
        for j in range(cols):
            row_max[r, j] = extreme[col0 + j]
        for c in range(n_cols):
            line[c] = -quantised[r, c]
        _sliding_max(line[:n_cols], half, prefix[:n_cols], suffix[:n_cols], extreme[:n_cols])
        for j in range(cols):
            row_min_neg[r, j] = extreme[col0 + j]
    window_max = np.empty((rows, cols), dtype=np.int64)
    window_min = np.empty((rows, cols), dtype=np.int64)
    prefix_down = np.empty((n_rows, cols), dtype=np.int64)
    suffix_down = np.empty((n_rows, cols), dtype=np.int64)
    _sliding_max_down(row_max, half, row0, rows, prefix_down, suffix_down, window_max)
    _sliding_max_down(row_min_neg, half, row0, rows, prefix_down, suffix_down, window_min)
    for i in range(rows):
        for j in range(cols):
            window_min[i, j] = -window_min[i, j]

    gradient_scale = quantum / resolution  # quanta per node -> metres per metre
    for i in range(rows):
        r = row0 + i
        r_lo = max(0, r - half)
        r_hi = min(n_rows - 1, r + half)
        n_r = r_hi - r_lo + 1
        for j in range(cols):
            c = col0 + j
            c_lo = max(0, c - half)
            c_hi = min(n_cols - 1, c + half)
            n_c = c_hi - c_lo + 1
            count = n_r * n_c
            if count < 3:
                cost[i, j] = 0
                if with_features:
                    _set_features(slope_deg, step_m, roughness_m, i, j, 0.0, 0.0, 0.0)
                continue
            if _box_sum(bad, r_lo, c_lo, r_hi, c_hi) > 0:
                cost[i, j] = UNKNOWN
                if with_features:
                    _set_features(slope_deg, step_m, roughness_m, i, j, np.nan, np.nan, np.nan)
                continue
            relief = window_max[i, j] - window_min[i, j]
            if float(count) * float(relief) * float(max(relief, n_r, n_c)) >= EXACT_SUM_LIMIT:
                cost[i, j] = LETHAL
                if with_features:
                    _set_features(slope_deg, step_m, roughness_m, i, j, np.inf, np.inf, np.inf)
                continue
            # Sums about the centre node's height and the window's centre: their true values are
            # small, so the wrapped differences are exact.
            n = np.uint64(count)
            centre = np.uint64(quantised[r, c])
            z = _box_sum(sum_z, r_lo, c_lo, r_hi, c_hi)
            dz = np.int64(z - n * centre)  # sum (z - z_centre)
            dzz = np.int64(_box_sum(sum_zz, r_lo, c_lo, r_hi, c_hi) - np.uint64(2) * centre * z
                           + n * centre * centre)  # sum (z - z_centre)^2
            # 2 sum (u - u_mean) z, with 2 u_mean = u_lo + u_hi.
            xz2 = np.int64(np.uint64(2) * _box_sum(sum_uz, r_lo, c_lo, r_hi, c_hi) - np.uint64(c_lo + c_hi) * z)
            yz2 = np.int64(np.uint64(2) * _box_sum(sum_vz, r_lo, c_lo, r_hi, c_hi) - np.uint64(r_lo + r_hi) * z)
            c_xz = 0.5 * float(xz2)
            c_yz = 0.5 * float(yz2)
            c_xx = float(n_r) * float(n_c) * float(n_c * n_c - 1) / 12.0
            c_yy = float(n_c) * float(n_r) * float(n_r * n_r - 1) / 12.0
            a = c_xz / c_xx if c_xx > 0.0 else 0.0  # quanta per node
            b = c_yz / c_yy if c_yy > 0.0 else 0.0
            c_zz = float(dzz) - float(dz) * float(dz) / float(count)
            residual = max(c_zz - a * c_xz - b * c_yz, 0.0)
            roughness = math.sqrt(residual / float(count)) * quantum
            plane_span = abs(a) * (n_c - 1) + abs(b) * (n_r - 1)
            step = max(float(relief) - plane_span, 0.0) * quantum
            ga = a * gradient_scale
            gb = b * gradient_scale
            slope = math.degrees(math.atan(math.sqrt(ga * ga + gb * gb)))
            if with_features:
                _set_features(slope_deg, step_m, roughness_m, i, j, slope, step, roughness)
            if slope > max_slope_deg or step > max_step_m:
                cost[i, j] = LETHAL
            else:
                score = (slope / max_slope_deg + step / max_step_m + roughness / max_roughness_m) / 3.0
                cost[i, j] = np.int8(math.floor(99.0 * min(1.0, score) + 0.5))


def _positive(name: str, value) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


class TraversabilityMap:
    """Per-node traversal cost over a grid, kept up to date from the changed boxes of the steps.

    cost: (size_y, size_x) int8, 0 (free) .. 99, 100 lethal, -1 unknown (before the first update,
    or where a window holds a non-finite height).
    """

    def __init__(self, geometry: GridGeometry, max_slope_deg: float = 30.0, max_step_m: float = 0.1,
                 footprint_radius_m: float = 0.3, max_roughness_m: float | None = None):
        self.geometry = geometry
        self.cost = np.full((geometry.size_y, geometry.size_x), UNKNOWN, dtype=np.int8)
        self.set_limits(max_slope_deg, max_step_m, footprint_radius_m, max_roughness_m)

    def set_limits(self, max_slope_deg: float, max_step_m: float, footprint_radius_m: float,
                   max_roughness_m: float | None = None) -> None:
        """New limits and footprint; the next update recomputes every node."""
        slope = _positive("max_slope_deg", max_slope_deg)
        if not slope < 90.0:
            raise ValueError(f"max_slope_deg must be in (0, 90), got {slope}")
        step = _positive("max_step_m", max_step_m)
        radius = _positive("footprint_radius_m", footprint_radius_m)
        roughness = step / 3.0 if max_roughness_m is None else _positive("max_roughness_m", max_roughness_m)
        g = self.geometry
        # The tolerance keeps a radius of a whole number of nodes (0.3 m at 2 cm) from rounding up.
        nodes = max(1, math.ceil(radius / g.resolution - 1e-9))
        self.max_slope_deg, self.max_step_m, self.footprint_radius_m = slope, step, radius
        self.max_roughness_m = roughness
        self.window_half_width = min(nodes, max(g.size_x, g.size_y))
        self._stale = True

    def update(self, surface: np.ndarray, box=None) -> tuple | None:
        """Recompute the costs the heights changed in box (row0, col0, row1, col1, inclusive)
        can reach: the nodes within the window's half-width of it. Every node on the first call
        or after set_limits, whatever the box; nothing when box is None after that. Returns the
        box of nodes recomputed, or None."""
        surface = self._checked(surface)
        g = self.geometry
        if self._stale:
            target = (0, 0, g.size_y - 1, g.size_x - 1)
        else:
            target = self._dilated(box, self.window_half_width)
            if target is None:
                return None
        self._compute(surface, target, self.cost, None)
        self._stale = False
        return target

    def features(self, surface: np.ndarray, box=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slope deg, step m, roughness m), float32 over box's nodes (default: every node), as the
        costs are computed from them; NaN where unknown."""
        surface = self._checked(surface)
        g = self.geometry
        target = (0, 0, g.size_y - 1, g.size_x - 1) if box is None else self._dilated(box, 0)
        if target is None:
            raise ValueError(f"box {box} lies outside the grid")
        shape = (target[2] - target[0] + 1, target[3] - target[1] + 1)
        slope, step, roughness = (np.empty(shape, dtype=np.float32) for _ in range(3))
        self._compute(surface, target, np.empty(shape, dtype=np.int8), (slope, step, roughness), origin=target[:2])
        return slope, step, roughness

    def cost_at(self, x: float, y: float) -> int:
        """Cost of the node nearest (x, y); -1 outside the grid."""
        g = self.geometry
        if not (math.isfinite(x) and math.isfinite(y) and g.contains_xy(x, y)):
            return UNKNOWN
        col = min(int((x - g.origin_x) / g.resolution), g.size_x - 1)
        row = min(int((y - g.origin_y) / g.resolution), g.size_y - 1)
        return int(self.cost[row, col])

    def _checked(self, surface) -> np.ndarray:
        surface = np.asarray(surface)
        expected = (self.geometry.size_y, self.geometry.size_x)
        if surface.shape != expected:
            raise ValueError(f"surface has shape {surface.shape}, the grid needs {expected}")
        return surface

    def _dilated(self, box, margin: int):
        """box grown by margin nodes and clipped to the grid; None if nothing of it is inside."""
        if box is None:
            return None
        r0, c0, r1, c1 = (int(v) for v in box)
        g = self.geometry
        r0, c0 = max(r0 - margin, 0), max(c0 - margin, 0)
        r1, c1 = min(r1 + margin, g.size_y - 1), min(c1 + margin, g.size_x - 1)
        if r0 > r1 or c0 > c1:
            return None
        return (r0, c0, r1, c1)

    def _compute(self, surface, target, cost, layers, origin=(0, 0)) -> None:
        """Costs of the target box into cost (indexed from origin), in strips of rows whose height
        regions hold about STRIP_NODES nodes."""
        g = self.geometry
        half = self.window_half_width
        t_r0, t_c0, t_r1, t_c1 = target
        c_lo, c_hi = max(t_c0 - half, 0), min(t_c1 + half, g.size_x - 1)
        strip = max(1, STRIP_NODES // (c_hi - c_lo + 1) - 2 * half)
        o_r, o_c = origin
        for s_r0 in range(t_r0, t_r1 + 1, strip):
            s_r1 = min(s_r0 + strip - 1, t_r1)
            r_lo, r_hi = max(s_r0 - half, 0), min(s_r1 + half, g.size_y - 1)
            heights = np.array(surface[r_lo:r_hi + 1, c_lo:c_hi + 1], dtype=np.float64, order="C")
            out = np.empty((s_r1 - s_r0 + 1, t_c1 - t_c0 + 1), dtype=np.int8)
            feature_shape = (0, 0) if layers is None else out.shape
            slope, step, roughness = (np.empty(feature_shape, dtype=np.float32) for _ in range(3))
            strip_costs(heights, s_r0 - r_lo, t_c0 - c_lo, out.shape[0], out.shape[1], half, g.resolution,
                        HEIGHT_QUANTUM_M, MAX_ABS_HEIGHT_M, self.max_slope_deg, self.max_step_m,
                        self.max_roughness_m, out, layers is not None, slope, step, roughness)
            rows = slice(s_r0 - o_r, s_r1 - o_r + 1)
            cost[rows, t_c0 - o_c:t_c1 - o_c + 1] = out
            if layers is not None:
                for layer, values in zip(layers, (slope, step, roughness)):
                    layer[rows] = values
