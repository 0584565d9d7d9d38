"""Compiled broad phase: from a body's cells (BVH query) to the nodes it must free and the
contact samples it is tested against (state.ContactSamples)."""
from __future__ import annotations

import functools

import numpy as np
from numba import njit

from .state import particle_at


@njit(cache=True)
def cell_corners(cells, size_x):
    """Sorted flat node indices of the corners of these cells (flat index row * (size_x - 1) + col).
    Marked on a mask over the cells' bounding box: a body's cells are a compact patch."""
    if cells.shape[0] == 0:
        return np.empty(0, dtype=np.int64)
    cells_x = size_x - 1
    r0 = c0 = 1 << 62
    r1 = c1 = -1
    for k in range(cells.shape[0]):
        r = cells[k] // cells_x
        c = cells[k] % cells_x
        r0 = min(r0, r)
        r1 = max(r1, r)
        c0 = min(c0, c)
        c1 = max(c1, c)
    rows = r1 - r0 + 2
    cols = c1 - c0 + 2
    mask = np.zeros((rows, cols), dtype=np.bool_)
    for k in range(cells.shape[0]):
        r = cells[k] // cells_x - r0
        c = cells[k] % cells_x - c0
        mask[r, c] = True
        mask[r, c + 1] = True
        mask[r + 1, c] = True
        mask[r + 1, c + 1] = True
    out = np.empty(4 * cells.shape[0], dtype=np.int64)
    n = 0
    for r in range(rows):
        for c in range(cols):
            if mask[r, c]:
                out[n] = (r0 + r) * size_x + c0 + c
                n += 1
    return out[:n].copy()


@njit(cache=True)
def all_free(index, free, nodes):
    """Whether every node has a particle and it is free."""
    for k in range(nodes.shape[0]):
        j = particle_at(index, nodes[k] // index.size_x, nodes[k] % index.size_x)
        if j < 0 or not free[j]:
            return False
    return True


@njit(cache=True)
def particles_of(index, nodes):
    out = np.empty(nodes.shape[0], dtype=np.int64)
    for k in range(nodes.shape[0]):
        out[k] = particle_at(index, nodes[k] // index.size_x, nodes[k] % index.size_x)
    return out


@njit(cache=True)
def node_samples(index, corners, node_x, node_y, stiffness, share, area, body):
    """One sample per node: its own particle with weight 1."""
    n = corners.shape[0]
    xy = np.empty((n, 2))
    particle = np.empty((n, 4), dtype=np.int64)
    weight = np.zeros((n, 4))
    for k in range(n):
        row = corners[k] // index.size_x
        col = corners[k] % index.size_x
        xy[k, 0] = node_x[col]
        xy[k, 1] = node_y[row]
        j = particle_at(index, row, col)
        for q in range(4):
            particle[k, q] = j
        weight[k, 0] = 1.0
    return (xy, particle, weight, np.full(n, stiffness), np.full(n, share), np.full(n, area),
            np.full(n, body, dtype=np.int64))


@njit(cache=True)
def cell_samples(index, cells, node_x, node_y, resolution, offset, pattern, stiffness, share, area, body):
    """Samples inside each cell at the pattern's offsets (fractions of the spacing), blending
    the cell's corners (r, c), (r, c+1), (r+1, c), (r+1, c+1) with the pattern's weights."""
    per_cell = pattern.shape[0]
    n = cells.shape[0] * per_cell
    xy = np.empty((n, 2))
    particle = np.empty((n, 4), dtype=np.int64)
    weight = np.empty((n, 4))
    cells_x = index.size_x - 1
    for k in range(cells.shape[0]):
        row = cells[k] // cells_x
        col = cells[k] % cells_x
        p00 = particle_at(index, row, col)
        p01 = particle_at(index, row, col + 1)
        p10 = particle_at(index, row + 1, col)
        p11 = particle_at(index, row + 1, col + 1)
        for s in range(per_cell):
            t = k * per_cell + s
            xy[t, 0] = node_x[col] + resolution * offset[s, 0]
            xy[t, 1] = node_y[row] + resolution * offset[s, 1]
            particle[t, 0] = p00
            particle[t, 1] = p01
            particle[t, 2] = p10
            particle[t, 3] = p11
            for q in range(4):
                weight[t, q] = pattern[s, q]
    return (xy, particle, weight, np.full(n, stiffness), np.full(n, share), np.full(n, area),
            np.full(n, body, dtype=np.int64))


@functools.lru_cache(maxsize=None)
def cell_sample_pattern(per_side: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample offsets inside a cell (fractions of the spacing) and their bilinear weights on the
    cell's corners (r, c), (r, c+1), (r+1, c), (r+1, c+1)."""
    t = (np.arange(per_side) + 0.5) / per_side
    ty, tx = (a.ravel() for a in np.meshgrid(t, t, indexing="ij"))
    weight = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], axis=1)
    return np.stack([tx, ty], axis=1), weight
