"""Compiled broad phase: from a body's cells (BVH query) to the nodes it must free and the
contact samples it is tested against (state.ContactSamples). The *_of_bodies functions do it for
every body in one call, their results concatenated in body order with offsets (B + 1): a step
with many bodies pays one compiled call a stage, not one a body."""
from __future__ import annotations

import functools

import numpy as np
from numba import njit

from .bvh import _query
from .shapes import world_half_extents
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
def particles_of(index, nodes):
    out = np.empty(nodes.shape[0], dtype=np.int64)
    for k in range(nodes.shape[0]):
        out[k] = particle_at(index, nodes[k] // index.size_x, nodes[k] % index.size_x)
    return out


@njit(cache=True)
def node_samples(index, corners, node_x, node_y, stiffness, share, area, body):
    """One sample per node that holds a particle: its own particle with weight 1."""
    return node_samples_of_bodies(index, corners, np.array([0, corners.shape[0]]), node_x, node_y, stiffness,
                                  share, area, body)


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


@njit(cache=True)
def cells_of_bodies(tree, surface, lo, hi, centre, reach, x0, y0, res):
    """Each body's BVH query (bvh.BVH.query_cells, the tree refitted): (cells, offsets, nodes
    visited)."""
    n = lo.shape[0]
    offsets = np.zeros(n + 1, dtype=np.int64)
    parts = []
    visited = 0
    for b in range(n):
        cells, seen = _query(tree, surface, lo[b], hi[b], centre[b], reach[b], x0, y0, res)
        parts.append(cells)
        visited += seen
        offsets[b + 1] = offsets[b] + cells.shape[0]
    out = np.empty(offsets[n], dtype=np.int64)
    for b in range(n):
        out[offsets[b]:offsets[b + 1]] = parts[b]
    return out, offsets, visited


@njit(cache=True)
def corners_of_bodies(cells, offsets, size_x):
    """cell_corners of each body's cells: (corners, offsets)."""
    n = offsets.shape[0] - 1
    out_offsets = np.zeros(n + 1, dtype=np.int64)
    parts = []
    for b in range(n):
        corners = cell_corners(cells[offsets[b]:offsets[b + 1]], size_x)
        parts.append(corners)
        out_offsets[b + 1] = out_offsets[b] + corners.shape[0]
    out = np.empty(out_offsets[n], dtype=np.int64)
    for b in range(n):
        out[out_offsets[b]:out_offsets[b + 1]] = parts[b]
    return out, out_offsets


@njit(cache=True)
def nodes_within(nodes, offsets, surface, node_x, node_y, centre, reach, band, by_node):
    """Of each body's nodes (offsets B + 1), where by_node[b] those whose point (x, y, surface)
    lies within reach[b] of its centre, and those within reach[b] + band; the others' kept whole
    in both: (near, near offsets, banded, banded offsets). For a body sampled at its nodes the
    near ones are all it can touch this step (a static node's point stays where it is)."""
    n = offsets.shape[0] - 1
    size_x = surface.shape[1]
    near = np.empty(nodes.shape[0], dtype=np.int64)
    banded = np.empty(nodes.shape[0], dtype=np.int64)
    near_offsets = np.zeros(n + 1, dtype=np.int64)
    banded_offsets = np.zeros(n + 1, dtype=np.int64)
    m = 0
    mb = 0
    for b in range(n):
        r2 = reach[b] * reach[b]
        rb2 = (reach[b] + band) * (reach[b] + band)
        for k in range(offsets[b], offsets[b + 1]):
            node = nodes[k]
            d2 = 0.0
            if by_node[b]:
                row = node // size_x
                col = node % size_x
                dx = node_x[col] - centre[b, 0]
                dy = node_y[row] - centre[b, 1]
                dz = surface[row, col] - centre[b, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 > rb2:
                    continue
            banded[mb] = node
            mb += 1
            if d2 <= r2:
                near[m] = node
                m += 1
        near_offsets[b + 1] = m
        banded_offsets[b + 1] = mb
    return near[:m].copy(), near_offsets, banded[:mb].copy(), banded_offsets


@njit(cache=True)
def interleave(first, first_offsets, first_of, second, second_offsets):
    """Body by body, its part of `first` (row first_of[b] of it; none where < 0) then its part of
    `second`: the nodes to free in the order a body-by-body loop frees them."""
    n = second_offsets.shape[0] - 1
    total = second.shape[0]
    for b in range(n):
        k = first_of[b]
        if k >= 0:
            total += first_offsets[k + 1] - first_offsets[k]
    out = np.empty(total, dtype=np.int64)
    m = 0
    for b in range(n):
        k = first_of[b]
        if k >= 0:
            for t in range(first_offsets[k], first_offsets[k + 1]):
                out[m] = first[t]
                m += 1
        for t in range(second_offsets[b], second_offsets[b + 1]):
            out[m] = second[t]
            m += 1
    return out


@njit(cache=True)
def missing_particles(index, nodes):
    """How many of these nodes hold no particle (an upper bound of the particles freeing them
    creates: a node listed twice counts twice)."""
    count = 0
    for k in range(nodes.shape[0]):
        if particle_at(index, nodes[k] // index.size_x, nodes[k] % index.size_x) < 0:
            count += 1
    return count


@njit(cache=True)
def node_samples_of_bodies(index, corners, offsets, node_x, node_y, stiffness, share, area, first_body=0):
    """node_samples of each body's corners (offsets B + 1; body first_body + b), with the same
    stiffness, share and area for all; a node without a particle has no sample."""
    n = corners.shape[0]
    xy = np.empty((n, 2))
    particle = np.empty((n, 4), dtype=np.int64)
    weight = np.zeros((n, 4))
    body = np.empty(n, dtype=np.int64)
    m = 0
    for b in range(offsets.shape[0] - 1):
        for k in range(offsets[b], offsets[b + 1]):
            row = corners[k] // index.size_x
            col = corners[k] % index.size_x
            j = particle_at(index, row, col)
            if j < 0:
                continue
            xy[m, 0] = node_x[col]
            xy[m, 1] = node_y[row]
            for q in range(4):
                particle[m, q] = j
            weight[m, 0] = 1.0
            body[m] = first_body + b
            m += 1
    return (xy[:m].copy(), particle[:m].copy(), weight[:m].copy(), np.full(m, stiffness), np.full(m, share),
            np.full(m, area), body[:m].copy())


@njit(cache=True)
def swept_boxes(shape, dims, quat, kinematic, pos, vel, target, bound, centre, dt, half_cell, min_slack, floor_gap):
    """Each body's boxes for the step: its shape's box as oriented now (shapes.world_half_extents)
    grown by its travel (to its target where kinematic, else its velocity over dt) and half a
    cell, as (lo, hi, reach of its bounding sphere), the same grown by its activation slack
    (min_slack, or twice its travel), and whether it needs that wider box freed: no centre yet
    (NaN), or it moved farther from the centre than the slack covers (never for a body that
    travels half the least slack or more a step: it would every step). A body whose floor_gap is
    positive (a cutting body: it has cut the ground below it to that far under its lowest point)
    reaches down by its travel and half that gap only, in both boxes: the floor it leaves
    touches nothing."""
    extents = world_half_extents(shape, dims, quat)
    n = pos.shape[0]
    lo = np.empty((n, 3))
    hi = np.empty((n, 3))
    reach = np.empty(n)
    wide_lo = np.empty((n, 3))
    wide_hi = np.empty((n, 3))
    wide_reach = np.empty(n)
    wide = np.zeros(n, dtype=np.bool_)
    margin = np.empty(3)
    for b in range(n):
        longest = 0.0
        for a in range(3):
            travel = abs(target[b, a] - pos[b, a]) if kinematic[b] else abs(vel[b, a]) * dt
            margin[a] = extents[b, a] + travel + half_cell
            longest = max(longest, travel)
        reach[b] = bound[b] + longest + half_cell
        slack = max(min_slack, 2.0 * longest)
        moved = 0.0
        for a in range(3):
            lo[b, a] = pos[b, a] - margin[a]
            hi[b, a] = pos[b, a] + margin[a]
            wide_lo[b, a] = lo[b, a] - slack
            wide_hi[b, a] = hi[b, a] + slack
            moved = max(moved, abs(pos[b, a] - centre[b, a]))
        if floor_gap[b] > 0.0:
            lo[b, 2] = pos[b, 2] - margin[2] + half_cell - 0.5 * floor_gap[b]
            wide_lo[b, 2] = lo[b, 2]
        wide_reach[b] = reach[b] + slack
        # The wider box pays while the steps after it stay inside it: a body that travels half
        # the least slack or more a step would free it every step, so it frees its own box only.
        wide[b] = np.isnan(centre[b, 0]) or (moved > 0.5 * slack - longest and 2.0 * longest < min_slack)
    return lo, hi, reach, wide_lo, wide_hi, wide_reach, wide
