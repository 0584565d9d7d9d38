"""Compiled changes of the particle set: freeing nodes, the pinned halo, and compaction.

All three work on a ParticleStore's whole buffer and live count and keep the NodeIndex in step
with it; new particles take their column's undisturbed surface from state.UndisturbedSurface.
Callers reserve capacity and tiles first (ParticleStore.reserve, TileMap.ensure_tiles); the halo,
whose size is not known in advance, reports when it ran out of room and is called again after the
store has grown.
"""
from __future__ import annotations

from numba import njit

from .neighbors import STENCIL
from .state import particle_at, set_particle_at, value_at


@njit(cache=True, inline="always")
def _create(buffer, i, node, row, col, heights, surface0, node_x, node_y, particle_mass, free):
    z = heights[row, col]
    buffer.pos[i, 0] = node_x[col]
    buffer.pos[i, 1] = node_y[row]
    buffer.pos[i, 2] = z
    for d in range(3):
        buffer.vel[i, d] = 0.0
    buffer.mass[i] = particle_mass
    buffer.free[i] = free
    buffer.home[i] = node
    buffer.home_xy[i, 0] = node_x[col]
    buffer.home_xy[i, 1] = node_y[row]
    buffer.z_rest[i] = z
    buffer.rest_steps[i] = 0
    buffer.z_virgin[i] = surface0.initial[row, col] + value_at(surface0.disturbance, row, col)
    buffer.bekker_k[i] = 0.0
    buffer.shear[i] = 0.0


@njit(cache=True)
def activate_nodes(index, buffer, count, nodes, heights, surface0, node_x, node_y, particle_mass):
    """Free the particles of these nodes, creating free ones where a node has none (room for
    len(nodes) more and their tiles must exist). Returns (count, created any, freed any)."""
    created = False
    freed = False
    for k in range(nodes.shape[0]):
        node = nodes[k]
        row = node // index.size_x
        col = node % index.size_x
        j = particle_at(index, row, col)
        if j >= 0:
            if not buffer.free[j]:
                buffer.free[j] = True
                buffer.rest_steps[j] = 0
                freed = True
        else:
            _create(buffer, count, node, row, col, heights, surface0, node_x, node_y, particle_mass, True)
            set_particle_at(index, row, col, count)
            count += 1
            created = True
    return count, created, freed


@njit(cache=True)
def add_halo(index, buffer, count, heights, surface0, node_x, node_y, particle_mass):
    """Pinned particles on every node of the 8-neighbourhood of a free particle that has none:
    the static terrain free particles bond to. Returns (count, complete); incomplete when the
    buffer ran out of room (call again after growing it: the work done so far stays)."""
    capacity = buffer.mass.shape[0]
    n = count
    for i in range(n):
        if not buffer.free[i]:
            continue
        row = buffer.home[i] // index.size_x
        col = buffer.home[i] % index.size_x
        for k in range(STENCIL.shape[0]):
            r = row + STENCIL[k, 0]
            c = col + STENCIL[k, 1]
            if r < 0 or c < 0 or r >= index.size_y or c >= index.size_x or particle_at(index, r, c) >= 0:
                continue
            if count == capacity:
                return count, False
            _create(buffer, count, r * index.size_x + c, r, c, heights, surface0, node_x, node_y, particle_mass,
                    False)
            set_particle_at(index, r, c, count)
            count += 1
    return count, True


@njit(cache=True)
def compact(index, buffer, count):
    """Drop pinned particles that no free particle bonds to, keeping the others in order.
    Returns the new count (equal to count when nothing was dropped)."""
    keep = buffer.free[:count].copy()
    for i in range(count):
        if not buffer.free[i]:
            continue
        row = buffer.home[i] // index.size_x
        col = buffer.home[i] % index.size_x
        for k in range(STENCIL.shape[0]):
            r = row + STENCIL[k, 0]
            c = col + STENCIL[k, 1]
            if 0 <= r < index.size_y and 0 <= c < index.size_x:
                j = particle_at(index, r, c)
                if j >= 0:
                    keep[j] = True
    if keep.all():
        return count
    kept = 0
    for i in range(count):
        node = buffer.home[i]
        row = node // index.size_x
        col = node % index.size_x
        if not keep[i]:
            set_particle_at(index, row, col, -1)
            continue
        if kept != i:
            for d in range(3):
                buffer.pos[kept, d] = buffer.pos[i, d]
                buffer.vel[kept, d] = buffer.vel[i, d]
            buffer.mass[kept] = buffer.mass[i]
            buffer.free[kept] = buffer.free[i]
            buffer.home[kept] = node
            buffer.home_xy[kept, 0] = buffer.home_xy[i, 0]
            buffer.home_xy[kept, 1] = buffer.home_xy[i, 1]
            buffer.z_rest[kept] = buffer.z_rest[i]
            buffer.rest_steps[kept] = buffer.rest_steps[i]
            buffer.z_virgin[kept] = buffer.z_virgin[i]
            buffer.bekker_k[kept] = buffer.bekker_k[i]
            buffer.shear[kept] = buffer.shear[i]
        set_particle_at(index, row, col, kept)
        kept += 1
    return kept
