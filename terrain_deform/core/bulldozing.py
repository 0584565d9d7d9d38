"""Soil a body pushes aside: the part of a rut's volume that is not compacted becomes berms.

The columns under a body yield (their rest heights fall, kernels._yield_limit): that is
compaction only. Of the volume a column loses in a step below the undisturbed surface, the share
1 - compaction_fraction is displaced instead, and all of what it loses above it (loose soil of a
berm the body runs over); it moves, from neighbour to neighbour through the bond slots, out of the
contact patch to the first free columns that no body touches and that are not in a rut, beside
the body (not behind it, where the rut is left, nor straight ahead, where it would pile up a bow
wave the body runs over), and raises them. A receiving column
rises at most one repose step (tan(phi) times the spacing) above the column it came from or above
its own undisturbed surface, whichever is higher; the rest moves on outwards, no higher. Soil that
finds no free column to go to, or none within its travel, stays where it was (its column is not
compacted by it).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .neighbors import STENCIL

RUT_TOLERANCE = 1e-3  # m: a column this far below its undisturbed surface is part of a rut
MIN_DROP = 1e-6  # m a step: smaller plastic drops (the creep of a loaded column) stay compaction


@njit(cache=True, inline="always")
def _receives(pos, z_virgin, touched, yielded, j):
    """Whether column j takes displaced soil: free, under no body, and not in a rut (soil pushed
    aside does not fill the rut behind the body)."""
    return not touched[j] and not yielded[j] and pos[j, 2] >= z_virgin[j] - RUT_TOLERANCE


@njit(cache=True, inline="always")
def _aside(home_xy, direction, outward, i, j):
    """Whether soil at i may move on to neighbour j. While the body moves (direction: its unit
    heading): beside it, not behind and at least 45 degrees off the heading (a rolling wheel
    leaves berms at its sides and pushes no growing bow wave ahead), towards the side of the
    path that i is on. At rest: away from the body (outward: the unit plan vector from its
    centre to i)."""
    dx = home_xy[j, 0] - home_xy[i, 0]
    dy = home_xy[j, 1] - home_xy[i, 1]
    hx = direction[i, 0]
    hy = direction[i, 1]
    if hx == 0.0 and hy == 0.0:
        if outward[i, 0] == 0.0 and outward[i, 1] == 0.0:
            return True
        return dx * outward[i, 0] + dy * outward[i, 1] > 0.0
    along = dx * hx + dy * hy
    across = dy * hx - dx * hy  # towards the heading's left
    if along < 0.0 or along > abs(across):
        return False
    side = outward[i, 1] * hx - outward[i, 0] * hy
    if side > 1e-9:
        return across > 0.0
    if side < -1e-9:
        return across < 0.0
    return True


BLOCKED = 0
PASSES = 1  # under the body or in a rut: the soil moves on through it
RECEIVES = 2


@njit(cache=True, inline="always")
def _way(free, pos, z_virgin, j, home_xy, direction, away, touched, yielded, i):
    """What neighbour j (-1: none) is to soil leaving i: BLOCKED, PASSES or RECEIVES."""
    if j < 0 or not free[j] or not _aside(home_xy, direction, away, i, j):
        return BLOCKED
    return RECEIVES if _receives(pos, z_virgin, touched, yielded, j) else PASSES


@njit(cache=True)
def push_aside(particles, bonds, z_rest_before, touched, heading, outward, displaced_share, straight_step, sweeps):
    """Move the displaced share of this step's plastic drops to berms. heading (n, 2): unit plan
    direction of the body over each touched column (zero: not moving); outward (n, 2): unit plan
    vector from that body's centre to the column. Returns the height (m, times the column area
    for a volume) that was moved."""
    free = particles.free
    home_xy = particles.home_xy
    pos = particles.pos
    z_rest = particles.z_rest
    z_virgin = particles.z_virgin
    neighbour = bonds.neighbour
    n = free.shape[0]
    carry = np.zeros(n)
    source = np.zeros(n)  # what each column gave
    direction = np.zeros((n, 2))
    away = np.zeros((n, 2))
    base = np.zeros(n)  # height of the column the carried soil came from
    yielded = np.zeros(n, dtype=np.bool_)
    active = np.empty(n, dtype=np.int64)  # the columns carrying soil this sweep
    n_active = 0
    for i in range(n):
        if free[i]:
            drop = z_rest_before[i] - z_rest[i]
            if drop > MIN_DROP and touched[i]:
                # Loose soil above the undisturbed surface (a berm run over) is pushed on whole.
                loose = max(0.0, z_rest_before[i] - max(z_rest[i], z_virgin[i]))
                carry[i] = loose + displaced_share * (drop - loose)
                source[i] = carry[i]
                yielded[i] = True
                direction[i, 0] = heading[i, 0]
                direction[i, 1] = heading[i, 1]
                away[i, 0] = outward[i, 0]
                away[i, 1] = outward[i, 1]
                base[i] = pos[i, 2]
                active[n_active] = i
                n_active += 1
    added = np.zeros(n)
    moved = 0.0
    nxt = np.zeros(n)
    nxt_dir = np.zeros((n, 2))
    nxt_away = np.zeros((n, 2))
    nxt_base = np.zeros(n)
    queued = np.empty(n, dtype=np.int64)
    stuck = 0.0
    for _ in range(sweeps):
        if n_active == 0:
            break
        n_queued = 0
        for a in range(n_active):
            i = active[a]
            c = carry[i]
            carry[i] = 0.0
            if c <= 0.0:
                continue
            # Receivers (_receives) beside the body's heading; through the others it passes on.
            # Soil passing through goes on whole to the passer farthest out (one path, not a
            # spreading front), so a sweep costs what the sources are, not the patch.
            receivers = 0
            best = -1
            best_out = -np.inf
            for k in range(STENCIL.shape[0]):
                j = neighbour[i, k]
                way = _way(free, pos, z_virgin, j, home_xy, direction, away, touched, yielded, i)
                if way == RECEIVES:
                    receivers += 1
                elif way == PASSES:
                    out = (home_xy[j, 0] - home_xy[i, 0]) * away[i, 0] + (home_xy[j, 1] - home_xy[i, 1]) * away[i, 1]
                    if out > best_out:
                        best_out = out
                        best = k
            if receivers == 0 and best < 0:
                stuck += c  # nowhere to go: back to where it came from
                continue
            share = c / receivers if receivers else c
            for k in range(STENCIL.shape[0]):
                j = neighbour[i, k]
                way = _way(free, pos, z_virgin, j, home_xy, direction, away, touched, yielded, i)
                receiving = way == RECEIVES
                if way == BLOCKED or (receivers and not receiving) or (not receivers and k != best):
                    continue
                rest = share
                if receiving:
                    diagonal = STENCIL[k, 0] != 0 and STENCIL[k, 1] != 0
                    # Up one repose step from the source, or from the undisturbed ground beside
                    # a deep rut (whose wall stands, in the column model).
                    limit = max(base[i], z_virgin[j]) + straight_step * (1.4142135623730951 if diagonal else 1.0)
                    room = max(0.0, limit - (pos[j, 2] + added[j]))
                    taken = min(share, room)
                    added[j] += taken
                    moved += taken
                    rest = share - taken
                if rest > 0.0:
                    if nxt[j] == 0.0:
                        queued[n_queued] = j
                        n_queued += 1
                    nxt[j] += rest
                    nxt_dir[j, 0] = direction[i, 0]
                    nxt_dir[j, 1] = direction[i, 1]
                    nxt_away[j, 0] = away[i, 0]
                    nxt_away[j, 1] = away[i, 1]
                    # On from a full receiver the berm descends: the next column rises no higher
                    # than this one (its base one repose step below), so no staircase grows.
                    nxt_base[j] = max(nxt_base[j], pos[j, 2] + added[j] - straight_step) if receiving else base[i]
        for q in range(n_queued):
            j = queued[q]
            carry[j] = nxt[j]
            direction[j, 0] = nxt_dir[j, 0]
            direction[j, 1] = nxt_dir[j, 1]
            away[j, 0] = nxt_away[j, 0]
            away[j, 1] = nxt_away[j, 1]
            base[j] = nxt_base[j]
            nxt[j] = 0.0
            nxt_base[j] = 0.0
            active[q] = j
        n_active = n_queued
    for j in range(n):
        if added[j] > 0.0:
            z_rest[j] += added[j]
            pos[j, 2] += added[j]
    # What is still on its way after the last sweep goes back to the columns it left, shared as
    # they gave (it stays uncompacted there) rather than piling where it got to: into their rest
    # height, not their particle, which a body may be holding down (the soil springs back as
    # the body lets it).
    left = stuck
    for a in range(n_active):
        left += carry[active[a]]
    if left > 0.0:
        given = 0.0
        for i in range(n):
            given += source[i]
        for i in range(n):
            if source[i] > 0.0:
                z_rest[i] += left * source[i] / given
    return moved


@njit(cache=True)
def slump(particles, bonds, touched, straight_step, sweeps):
    """Berms relax to the angle of repose: where a free column on the undisturbed side (not in a
    rut, under no body) stands higher above a neighbour of that kind than the repose slope
    allows, half the excess moves down to it (Gauss-Seidel in particle order, deterministic,
    volume kept). Returns the largest excess left (m)."""
    free = particles.free
    pos = particles.pos
    worst = 0.0
    for _ in range(sweeps):
        worst = 0.0
        for i in range(free.shape[0]):
            if not free[i] or touched[i] or pos[i, 2] < particles.z_virgin[i] - RUT_TOLERANCE:
                continue
            for k in range(STENCIL.shape[0]):
                j = bonds.neighbour[i, k]
                if j < 0 or not _receives(pos, particles.z_virgin, touched, touched, j):
                    continue
                diagonal = STENCIL[k, 0] != 0 and STENCIL[k, 1] != 0
                excess = pos[i, 2] - pos[j, 2] - straight_step * (1.4142135623730951 if diagonal else 1.0)
                if excess > 0.0:
                    worst = max(worst, excess)
                    half = 0.5 * excess
                    pos[i, 2] -= half
                    particles.z_rest[i] -= half
                    pos[j, 2] += half
                    particles.z_rest[j] += half
        if worst == 0.0:
            break
    return worst
