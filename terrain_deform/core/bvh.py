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

from typing import NamedTuple

import numpy as np
from numba import njit

from .grid import GridGeometry

LEAF = 8


class TreeLevels(NamedTuple):
    """The implicit quadtree's z bounds, all levels in one flat array each."""

    zmin: np.ndarray  # (boxes,)
    zmax: np.ndarray  # (boxes,)
    offsets: np.ndarray  # (levels + 1,) int64, first box of each level (0: leaves)
    shapes: np.ndarray  # (levels, 2) int64, boxes per level as (rows, cols)


@njit(cache=True)
def _refit(tree, surface, leaf_r, leaf_c):
    """Refit the given leaves from the surface, then their ancestors level by level."""
    zmin = tree.zmin
    zmax = tree.zmax
    offsets = tree.offsets
    shapes = tree.shapes
    leaf = LEAF
    ny, nx = surface.shape
    width0 = shapes[0, 1]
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
                lo = min(lo, z)
                hi = max(hi, z)
        zmin[offsets[0] + br * width0 + bc] = lo
        zmax[offsets[0] + br * width0 + bc] = hi
    # Parents level by level, from the sorted unique parents of the level below: no array the
    # size of a level (a 16M-node grid's leaf level has 262 144 boxes).
    keys = np.empty(leaf_r.shape[0], dtype=np.int64)
    for k in range(leaf_r.shape[0]):
        keys[k] = leaf_r[k] * width0 + leaf_c[k]
    for level in range(1, shapes.shape[0]):
        w = shapes[level, 1]
        ch = shapes[level - 1, 0]
        cw = shapes[level - 1, 1]
        for k in range(keys.shape[0]):
            keys[k] = (keys[k] // cw // 2) * w + (keys[k] % cw) // 2
        keys = np.unique(keys)
        for k in range(keys.shape[0]):
            pr = keys[k] // w
            pc = keys[k] % w
            lo = np.inf
            hi = -np.inf
            for dr in range(2):
                for dc in range(2):
                    r = 2 * pr + dr
                    c = 2 * pc + dc
                    if r < ch and c < cw:
                        child = offsets[level - 1] + r * cw + c
                        lo = min(lo, zmin[child])
                        hi = max(hi, zmax[child])
            zmin[offsets[level] + keys[k]] = lo
            zmax[offsets[level] + keys[k]] = hi


class DirtyLeaves(NamedTuple):
    """Leaves whose heights changed since their last refit: a flag per leaf, and the flagged
    leaves as a list, so that a refit visits them without scanning every flag."""

    flags: np.ndarray  # (leaf rows, leaf cols) bool
    leaves: np.ndarray  # (leaf count,) int64 flat leaf indices, the first flagged[0] valid
    flagged: np.ndarray  # (1,) int64, how many leaves are flagged


@njit(cache=True, inline="always")
def _flag_leaf(dirty, br, bc):
    if not dirty.flags[br, bc]:
        dirty.flags[br, bc] = True
        dirty.leaves[dirty.flagged[0]] = br * dirty.flags.shape[1] + bc
        dirty.flagged[0] += 1


@njit(cache=True)
def mark_node_dirty(dirty, row, col):
    """The height of node (row, col) changed: its leaf, and the leaves sharing it on a border."""
    h, w = dirty.flags.shape
    for dr in (0, -1):
        br = min(max((row + dr) // LEAF, 0), h - 1)
        for dc in (0, -1):
            _flag_leaf(dirty, br, min(max((col + dc) // LEAF, 0), w - 1))


@njit(cache=True)
def _mark_nodes_dirty(dirty, rows, cols):
    for k in range(rows.shape[0]):
        mark_node_dirty(dirty, rows[k], cols[k])


@njit(cache=True)
def _mark_box_dirty(dirty, br0, bc0, br1, bc1):
    for br in range(br0, br1 + 1):
        for bc in range(bc0, bc1 + 1):
            _flag_leaf(dirty, br, bc)


@njit(cache=True)
def _take_dirty(dirty):
    """The flagged leaves as (rows, cols), flags cleared."""
    n = dirty.flagged[0]
    w = dirty.flags.shape[1]
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    for k in range(n):
        rows[k] = dirty.leaves[k] // w
        cols[k] = dirty.leaves[k] % w
        dirty.flags[rows[k], cols[k]] = False
    dirty.flagged[0] = 0
    return rows, cols


class TerrainBVH:
    def __init__(self, geometry: GridGeometry, surface: np.ndarray, lazy: bool = True):
        self.geometry = geometry
        self.surface = surface  # shared with the simulator: the current surface heights
        self.lazy = lazy
        cells_y = geometry.size_y - 1
        cells_x = geometry.size_x - 1
        shapes = [(-(-cells_y // LEAF), -(-cells_x // LEAF))]
        while shapes[-1] != (1, 1):
            shapes.append((-(-shapes[-1][0] // 2), -(-shapes[-1][1] // 2)))
        self._shapes = np.array(shapes, dtype=np.int64)
        self._offsets = np.zeros(len(shapes) + 1, dtype=np.int64)
        self._offsets[1:] = np.cumsum([a * b for a, b in shapes])
        # One flat array per bound; zmin[level] / zmax[level] are views into it.
        self._zmin_flat = np.empty(self._offsets[-1], dtype=surface.dtype)
        self._zmax_flat = np.empty(self._offsets[-1], dtype=surface.dtype)
        self.tree = TreeLevels(self._zmin_flat, self._zmax_flat, self._offsets, self._shapes)
        spans = [(self._offsets[k], self._offsets[k + 1], shapes[k]) for k in range(len(shapes))]
        self.zmin = [self._zmin_flat[a:b].reshape(shape) for a, b, shape in spans]
        self.zmax = [self._zmax_flat[a:b].reshape(shape) for a, b, shape in spans]
        leaf_count = shapes[0][0] * shapes[0][1]
        self.dirty = DirtyLeaves(np.zeros(shapes[0], dtype=np.bool_), np.zeros(leaf_count, dtype=np.int64),
                                 np.zeros(1, dtype=np.int64))
        self.mark_all_dirty()
        self.refits = 0  # leaves refitted, for the benchmark
        self.nodes_visited = 0

    @property
    def levels(self) -> int:
        return len(self.zmin)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.tree) + sum(a.nbytes for a in self.dirty)

    def mark_dirty_nodes(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Heights at these grid nodes changed: their leaves (and neighbours sharing the node)."""
        if len(rows):
            _mark_nodes_dirty(self.dirty, np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64))

    def mark_dirty_box(self, row0: int, col0: int, row1: int, col1: int) -> None:
        """Heights in the node box [row0, row1] x [col0, col1] changed."""
        h, w = self.dirty.flags.shape
        _mark_box_dirty(self.dirty, max((row0 - 1) // LEAF, 0), max((col0 - 1) // LEAF, 0),
                        min(row1 // LEAF, h - 1), min(col1 // LEAF, w - 1))

    def mark_all_dirty(self) -> None:
        h, w = self.dirty.flags.shape
        _mark_box_dirty(self.dirty, 0, 0, h - 1, w - 1)

    def refit(self) -> None:
        if not self.lazy:
            self.mark_all_dirty()
        if self.dirty.flagged[0] == 0:
            return
        leaf_r, leaf_c = _take_dirty(self.dirty)
        _refit(self.tree, self.surface, leaf_r, leaf_c)
        self.refits += len(leaf_r)

    def query_cells(self, lo: np.ndarray, hi: np.ndarray, sphere_centre=None,
                    sphere_radius: float = -1.0) -> np.ndarray:
        """Flat indices (row * (size_x-1) + col) of grid cells whose box overlaps [lo, hi] and,
        when a sphere is given, lies within sphere_radius of its centre."""
        self.refit()
        g = self.geometry
        centre = np.zeros(3) if sphere_centre is None else np.asarray(sphere_centre, dtype=np.float64)
        cells, visited = _query(self.tree, self.surface, np.asarray(lo, dtype=np.float64),
                                np.asarray(hi, dtype=np.float64), centre, float(sphere_radius),
                                g.origin_x + 0.5 * g.resolution, g.origin_y + 0.5 * g.resolution, g.resolution)
        self.nodes_visited += visited
        return cells


@njit(cache=True)
def _query(tree, surface, lo, hi, centre, radius, x0, y0, res):
    """Stack traversal of the implicit quadtree; leaf cells tested one by one."""
    zmin = tree.zmin
    zmax = tree.zmax
    offsets = tree.offsets
    shapes = tree.shapes
    leaf = LEAF
    ny, nx = surface.shape
    cells_x = nx - 1
    levels = shapes.shape[0]
    stack = np.empty((64 * levels + 8, 3), dtype=np.int64)
    top = 0
    stack[0, 0] = levels - 1
    stack[0, 1] = 0
    stack[0, 2] = 0
    top = 1
    out = np.empty(64, dtype=np.int64)
    count = 0
    visited = 0
    r2 = radius * radius
    while top > 0:
        top -= 1
        level = stack[top, 0]
        br = stack[top, 1]
        bc = stack[top, 2]
        visited += 1
        if br >= shapes[level, 0] or bc >= shapes[level, 1]:
            continue
        k = offsets[level] + br * shapes[level, 1] + bc
        if zmin[k] > hi[2] or zmax[k] < lo[2]:
            continue
        span = leaf << level
        bx0 = x0 + bc * span * res
        by0 = y0 + br * span * res
        if bx0 > hi[0] or bx0 + span * res < lo[0] or by0 > hi[1] or by0 + span * res < lo[1]:
            continue
        if level > 0:
            for dr in range(2):
                for dc in range(2):
                    stack[top, 0] = level - 1
                    stack[top, 1] = 2 * br + dr
                    stack[top, 2] = 2 * bc + dc
                    top += 1
            continue
        r_lo = br * leaf
        c_lo = bc * leaf
        for r in range(r_lo, min(r_lo + leaf, ny - 1)):
            cy0 = y0 + r * res
            if cy0 > hi[1] or cy0 + res < lo[1]:
                continue
            for c in range(c_lo, min(c_lo + leaf, cells_x)):
                cx0 = x0 + c * res
                if cx0 > hi[0] or cx0 + res < lo[0]:
                    continue
                z00 = surface[r, c]
                z01 = surface[r, c + 1]
                z10 = surface[r + 1, c]
                z11 = surface[r + 1, c + 1]
                cz0 = min(min(z00, z01), min(z10, z11))
                cz1 = max(max(z00, z01), max(z10, z11))
                if cz0 > hi[2] or cz1 < lo[2]:
                    continue
                if radius >= 0.0:
                    # Sphere against the cell's box: squared distance from the centre.
                    d2 = 0.0
                    v = centre[0]
                    if v < cx0:
                        d2 += (cx0 - v) ** 2
                    elif v > cx0 + res:
                        d2 += (v - cx0 - res) ** 2
                    v = centre[1]
                    if v < cy0:
                        d2 += (cy0 - v) ** 2
                    elif v > cy0 + res:
                        d2 += (v - cy0 - res) ** 2
                    v = centre[2]
                    if v < cz0:
                        d2 += (cz0 - v) ** 2
                    elif v > cz1:
                        d2 += (v - cz1) ** 2
                    if d2 > r2:
                        continue
                if count == out.shape[0]:
                    grown = np.empty(2 * count, dtype=np.int64)
                    grown[:count] = out
                    out = grown
                out[count] = r * cells_x + c
                count += 1
    return out[:count].copy(), visited
