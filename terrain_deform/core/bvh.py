"""Bounding volume hierarchy over the terrain triangles, refitted lazily (paper §3.5).

The terrain is a height field, so its BVH is an implicit quadtree of axis-aligned boxes: a leaf
covers a LEAF x LEAF block of grid cells (both triangles of each cell), each parent four
children. The xy extent of every box follows from its index; only the z range is stored.

Heights change only where particles move or are written back. Those leaves are marked dirty
and refitted, with their ancestors, when the next query needs them, not when they change; a
terrain at rest costs nothing. `lazy=False` refits the whole tree on every query instead, the
unoptimised variant that the benchmark compares against.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .grid import GridGeometry

LEAF = 8


@njit(cache=True)
def _refit_leaves(surface, leaf_r, leaf_c, leaf, zmin, zmax):
    ny, nx = surface.shape
    for k in range(leaf_r.shape[0]):
        br = leaf_r[k]
        bc = leaf_c[k]
        r0 = br * leaf
        c0 = bc * leaf
        r1 = min(r0 + leaf, ny - 1)
        c1 = min(c0 + leaf, nx - 1)
        lo = np.inf
        hi = -np.inf
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                z = surface[r, c]
                if z < lo:
                    lo = z
                if z > hi:
                    hi = z
        zmin[br, bc] = lo
        zmax[br, bc] = hi


class TerrainBVH:
    def __init__(self, geometry: GridGeometry, surface: np.ndarray, lazy: bool = True):
        self.geometry = geometry
        self.surface = surface  # shared with the simulator: the current surface heights
        self.lazy = lazy
        cells_y = geometry.size_y - 1
        cells_x = geometry.size_x - 1
        shape = (-(-cells_y // LEAF), -(-cells_x // LEAF))
        self.zmin = [np.empty(shape)]
        self.zmax = [np.empty(shape)]
        while shape != (1, 1):
            shape = (-(-shape[0] // 2), -(-shape[1] // 2))
            self.zmin.append(np.empty(shape))
            self.zmax.append(np.empty(shape))
        self._dirty = np.ones(self.zmin[0].shape, dtype=bool)
        self.refits = 0  # leaves refitted, for the benchmark
        self.nodes_visited = 0

    @property
    def levels(self) -> int:
        return len(self.zmin)

    def mark_dirty_nodes(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Heights at these grid nodes changed: their leaves (and neighbours sharing the node)."""
        if len(rows) == 0:
            return
        shape = self._dirty.shape
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        # A node on a block border belongs to the blocks on both sides.
        for dr in (0, -1):
            for dc in (0, -1):
                br = np.clip((rows + dr) // LEAF, 0, shape[0] - 1)
                bc = np.clip((cols + dc) // LEAF, 0, shape[1] - 1)
                self._dirty[br, bc] = True

    def mark_all_dirty(self) -> None:
        self._dirty[:] = True

    def refit(self) -> None:
        if not self.lazy:
            self._dirty[:] = True
        leaf_r, leaf_c = np.nonzero(self._dirty)
        if len(leaf_r) == 0:
            return
        _refit_leaves(self.surface, leaf_r.astype(np.int64), leaf_c.astype(np.int64), LEAF,
                      self.zmin[0], self.zmax[0])
        self.refits += len(leaf_r)
        self._dirty[:] = False
        for level in range(1, self.levels):
            prows, pcols = np.unique(np.stack([leaf_r // (1 << level), leaf_c // (1 << level)]),
                                     axis=1)
            child_min, child_max = self.zmin[level - 1], self.zmax[level - 1]
            cy, cx = child_min.shape
            lo = np.full(len(prows), np.inf)
            hi = np.full(len(prows), -np.inf)
            for dr in (0, 1):
                for dc in (0, 1):
                    r = 2 * prows + dr
                    c = 2 * pcols + dc
                    ok = (r < cy) & (c < cx)
                    lo[ok] = np.minimum(lo[ok], child_min[r[ok], c[ok]])
                    hi[ok] = np.maximum(hi[ok], child_max[r[ok], c[ok]])
            self.zmin[level][prows, pcols] = lo
            self.zmax[level][prows, pcols] = hi

    def query_cells(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Flat indices (row * (size_x-1) + col) of grid cells whose box overlaps [lo, hi]."""
        self.refit()
        g = self.geometry
        res = g.resolution
        # Cell (r, c) spans node centres x in [x_c, x_c + res], y likewise.
        x0 = g.origin_x + 0.5 * res
        y0 = g.origin_y + 0.5 * res
        cells_x = g.size_x - 1
        cells_y = g.size_y - 1
        found = []
        top = self.levels - 1
        stack = [(top, 0, 0)]
        while stack:
            level, br, bc = stack.pop()
            self.nodes_visited += 1
            if br >= self.zmin[level].shape[0] or bc >= self.zmin[level].shape[1]:
                continue
            if self.zmin[level][br, bc] > hi[2] or self.zmax[level][br, bc] < lo[2]:
                continue
            span = LEAF << level  # cells per box side at this level
            cx0 = x0 + bc * span * res
            cy0 = y0 + br * span * res
            if cx0 > hi[0] or cx0 + span * res < lo[0] or cy0 > hi[1] or cy0 + span * res < lo[1]:
                continue
            if level == 0:
                found.append((br, bc))
            else:
                for dr in (0, 1):
                    for dc in (0, 1):
                        stack.append((level - 1, 2 * br + dr, 2 * bc + dc))
        if not found:
            return np.zeros(0, dtype=np.int64)
        # Cells inside the hit leaves, clipped to the box and tested on their own z range.
        c_lo = max(int(np.floor((lo[0] - x0) / res)), 0)
        c_hi = min(int(np.floor((hi[0] - x0) / res)), cells_x - 1)
        r_lo = max(int(np.floor((lo[1] - y0) / res)), 0)
        r_hi = min(int(np.floor((hi[1] - y0) / res)), cells_y - 1)
        if c_lo > c_hi or r_lo > r_hi:
            return np.zeros(0, dtype=np.int64)
        leaf_hit = np.zeros(self.zmin[0].shape, dtype=bool)
        for br, bc in found:
            leaf_hit[br, bc] = True
        rr, cc = np.meshgrid(np.arange(r_lo, r_hi + 1), np.arange(c_lo, c_hi + 1), indexing="ij")
        rr = rr.ravel()
        cc = cc.ravel()
        keep = leaf_hit[rr // LEAF, cc // LEAF]
        rr, cc = rr[keep], cc[keep]
        s = self.surface
        quad = np.stack([s[rr, cc], s[rr, cc + 1], s[rr + 1, cc], s[rr + 1, cc + 1]])
        keep = (quad.min(axis=0) <= hi[2]) & (quad.max(axis=0) >= lo[2])
        return (rr[keep] * cells_x + cc[keep]).astype(np.int64)
