"""Compiled write-back: free particles' heights into the visible surface, and the retirement of
particles at rest into the static terrain. Both flag the BVH leaves they change and return the
node box they changed, (row0, col0, row1, col1), or row0 = -1 for none."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bvh import mark_node_dirty


@njit(cache=True, inline="always")
def _grow(box, row, col):
    if box[0] < 0:
        box[0] = row
        box[1] = col
        box[2] = row
        box[3] = col
    else:
        box[0] = min(box[0], row)
        box[1] = min(box[1], col)
        box[2] = max(box[2], row)
        box[3] = max(box[3], col)


@njit(cache=True)
def reset_non_finite(particles, heights, size_x):
    """Particles that went non-finite (never expected) go back to rest on their node. Returns
    how many."""
    reset = 0
    for i in range(particles.pos.shape[0]):
        ok = math.isfinite(particles.z_rest[i])
        for d in range(3):
            ok = ok and math.isfinite(particles.pos[i, d]) and math.isfinite(particles.vel[i, d])
        if ok:
            continue
        row = particles.home[i] // size_x
        col = particles.home[i] % size_x
        particles.pos[i, 0] = particles.home_xy[i, 0]
        particles.pos[i, 1] = particles.home_xy[i, 1]
        particles.pos[i, 2] = heights[row, col]
        particles.z_rest[i] = heights[row, col]
        for d in range(3):
            particles.vel[i, d] = 0.0
        reset += 1
    return reset


@njit(cache=True)
def write_surface(particles, surface, dirty, mark, size_x):
    """Free particles' heights into the surface; leaves of changed nodes flagged when mark."""
    box = np.full(4, -1, dtype=np.int64)
    for i in range(particles.pos.shape[0]):
        if not particles.free[i]:
            continue
        row = particles.home[i] // size_x
        col = particles.home[i] % size_x
        old = surface[row, col]
        surface[row, col] = particles.pos[i, 2]
        if surface[row, col] != old:
            _grow(box, row, col)
            if mark:
                mark_node_dirty(dirty, row, col)
    return box


@njit(cache=True)
def retire(particles, touched, hold, rest_speed, retire_after, heights, surface, dirty, mark, size_x):
    """Free particles at rest (slower than rest_speed, untouched by bodies, and not held, as
    during a blast) for retire_after steps return their height to the grid. A retired particle
    stays where it settled, also sideways: moving it home would kick the free neighbours still
    bonded to it. A column no body touched this step has its shear displacement reset."""
    box = np.full(4, -1, dtype=np.int64)
    limit = rest_speed * rest_speed
    for i in range(particles.pos.shape[0]):
        if not touched[i]:
            particles.shear[i] = 0.0  # shear displacement builds up under a body only
        v = particles.vel
        resting = (particles.free[i] and not touched[i] and not hold
                   and v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2] < limit)
        if not resting:
            particles.rest_steps[i] = 0
            continue
        particles.rest_steps[i] += 1
        if particles.rest_steps[i] < retire_after:
            continue
        row = particles.home[i] // size_x
        col = particles.home[i] % size_x
        z = particles.pos[i, 2]
        heights[row, col] = z
        surface[row, col] = z
        particles.z_rest[i] = z
        for d in range(3):
            v[i, d] = 0.0
        particles.free[i] = False
        particles.rest_steps[i] = 0
        _grow(box, row, col)
        if mark:
            mark_node_dirty(dirty, row, col)
    return box
