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

import math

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
    ways = np.empty(STENCIL.shape[0], dtype=np.int64)  # of the column at hand's neighbours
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
                ways[k] = way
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
                way = ways[k]  # nothing the first loop reads has changed since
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


MAX_BERM_SWEEPS = 64  # most cells displaced soil travels from the column it left
BERM_MARGIN_CELLS = 4  # ... beyond the widest contact patch
SLUMP_SWEEPS = 4  # relaxation sweeps of the berms an update (they settle over a few updates)


class BermMemory:
    """What a berm update compares against: each particle's rest height at the last update, and
    whether a body pressed its column since (per particle, in the particles' order)."""

    def __init__(self, z_rest: np.ndarray):
        self.start(z_rest)

    def start(self, z_rest: np.ndarray) -> None:
        """A new period from these rest heights, no column pressed (after an update, or after
        compaction reordered the particles)."""
        self.mark = np.array(z_rest, dtype=np.float64)
        self.pressed = np.zeros(len(self.mark), dtype=np.bool_)

    def note_pressed(self, pressed: np.ndarray, homes: np.ndarray, heights: np.ndarray) -> None:
        """Mark the columns bodies pressed this step. Particles created since the last call (the
        tail of pressed beyond the memory) join with their columns' static heights (heights at
        their home nodes): they have lost nothing yet."""
        n = len(pressed)
        if len(self.mark) < n:
            rows, cols = np.divmod(homes[len(self.mark):n], heights.shape[1])
            self.mark = np.concatenate([self.mark, heights[rows, cols].astype(np.float64)])
            self.pressed = np.concatenate([self.pressed, np.zeros(n - len(self.pressed), bool)])
        self.pressed[:n] |= pressed

    def follow(self, particles: np.ndarray, dz: np.ndarray, count: int) -> None:
        """Particles whose ground was moved by dz (a crater's or an edit's change; count
        particles in all): that is no plastic drop of their columns."""
        if len(self.mark) == count:
            self.mark[particles] += dz


@njit(cache=True)
def body_directions(home_xy, pressed, body_pos, body_vel):
    """For each pressed column, of the body nearest to it in plan (the first of equals): the
    unit plan heading of that body (zero where it moves slower than 1 mm/s) and the unit plan
    vector from its centre to the column (zero at the centre); (heading, outward, the largest
    distance of a pressed column from its body in m)."""
    n = pressed.shape[0]
    heading = np.zeros((n, 2))
    outward = np.zeros((n, 2))
    farthest = 0.0
    for i in range(n):
        if not pressed[i]:
            continue
        best = np.inf
        nearest = 0
        for b in range(body_pos.shape[0]):
            dx = home_xy[i, 0] - body_pos[b, 0]
            dy = home_xy[i, 1] - body_pos[b, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                nearest = b
        vx = body_vel[nearest, 0]
        vy = body_vel[nearest, 1]
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > 1e-3:
            heading[i, 0] = vx / speed
            heading[i, 1] = vy / speed
        distance = math.sqrt(best)
        if distance > 1e-9:
            outward[i, 0] = (home_xy[i, 0] - body_pos[nearest, 0]) / distance
            outward[i, 1] = (home_xy[i, 1] - body_pos[nearest, 1]) / distance
        farthest = max(farthest, distance)
    return heading, outward, farthest


def update_berms(memory: BermMemory, particles, bonds, body_pos: np.ndarray, body_vel: np.ndarray,
                 compaction_fraction: float, angle_of_repose_deg: float, resolution: float) -> None:
    """The uncompacted share of what the columns under bodies lost since the last update, pushed
    beside the body nearest to each column (push_aside) and relaxed towards the angle of repose
    (slump); a new period starts."""
    z_rest_before, pressed = memory.mark, memory.pressed
    share = 1.0 - compaction_fraction
    if share > 0.0 and pressed.any():
        heading, outward, farthest = body_directions(particles.home_xy, pressed, body_pos, body_vel)
        step = math.tan(math.radians(angle_of_repose_deg)) * resolution
        # Displaced soil travels out of the contact patch and a little beyond, not across the map.
        sweeps = int(min(MAX_BERM_SWEEPS, farthest / resolution + BERM_MARGIN_CELLS))
        push_aside(particles, bonds, z_rest_before, pressed, heading, outward, share, step, sweeps)
        slump(particles, bonds, pressed, step, SLUMP_SWEEPS)
    memory.start(particles.z_rest)  # from the heights the update left


NO_LAYER = np.zeros((0, 0))  # relax_slopes' `loose` where every node may give all it has
NO_WALL = np.zeros((0, 0), dtype=np.bool_)  # and its `wall` where no node is one


@njit(cache=True)
def relax_slopes(z, spacing, tan_limit, sweeps, tolerance, loose, wall):
    """Conservative slumping: wherever the drop to one of the 8 neighbours exceeds the limit
    slope, half the excess moves down to it (Gauss-Seidel in a fixed order, so deterministic).
    With `loose` (z's shape; NO_LAYER: none) a node gives at most its loose soil, and what moves
    stays loose where it lands (the ground under it stands as cut); `wall` nodes (NO_WALL: none)
    neither give nor take.
    Returns the largest excess that moved in the last sweep (m).

    A node is looked at again only once it or a neighbour has changed since it was last looked at
    (otherwise it would move nothing), within a box of such nodes: the same moves in the same order
    as looking at every node every sweep, at the cost of the nodes that move."""
    rows, cols = z.shape
    layered = loose.shape[0] > 0
    walled = wall.shape[0] > 0
    straight = tan_limit * spacing
    diagonal = tan_limit * spacing * math.sqrt(2.0)
    stale = np.ones((rows, cols), dtype=np.bool_)  # changed (or never looked at) since last looked at
    # The box to look at: every node, or with a loose layer those that hold some.
    r_lo, r_hi, c_lo, c_hi = 0, rows - 1, 0, cols - 1
    if layered:
        r_lo, r_hi, c_lo, c_hi = rows, -1, cols, -1
        for r in range(rows):
            for c in range(cols):
                if loose[r, c] > 0.0:
                    r_lo, r_hi, c_lo, c_hi = min(r_lo, r), max(r_hi, r), min(c_lo, c), max(c_hi, c)
    worst = 0.0
    for _ in range(sweeps):
        worst = 0.0
        n_lo, n_hi, m_lo, m_hi = rows, -1, cols, -1  # the box of the nodes this sweep changes
        r = r_lo
        while r <= r_hi:
            c = c_lo
            while c <= c_hi:
                if not stale[r, c] or (walled and wall[r, c]):
                    c += 1
                    continue
                stale[r, c] = False
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        if dr == 0 and dc == 0:
                            continue
                        if layered and loose[r, c] <= 0.0:
                            break
                        rr = r + dr
                        cc = c + dc
                        if rr < 0 or cc < 0 or rr >= rows or cc >= cols or (walled and wall[rr, cc]):
                            continue
                        limit = diagonal if dr != 0 and dc != 0 else straight
                        excess = z[r, c] - z[rr, cc] - limit
                        if excess > 0.0:
                            if excess > worst:
                                worst = excess
                            moved = min(0.5 * excess, loose[r, c]) if layered else 0.5 * excess
                            z[r, c] -= moved
                            z[rr, cc] += moved
                            if layered:
                                loose[r, c] -= moved
                                loose[rr, cc] += moved
                            # Both nodes and their neighbours are to be looked at again.
                            a_lo, a_hi = max(min(r, rr) - 1, 0), min(max(r, rr) + 1, rows - 1)
                            b_lo, b_hi = max(min(c, cc) - 1, 0), min(max(c, cc) + 1, cols - 1)
                            stale[a_lo:a_hi + 1, b_lo:b_hi + 1] = True
                            r_lo, r_hi, c_lo, c_hi = min(r_lo, a_lo), max(r_hi, a_hi), min(c_lo, b_lo), max(c_hi, b_hi)
                            n_lo, n_hi, m_lo, m_hi = min(n_lo, a_lo), max(n_hi, a_hi), min(m_lo, b_lo), max(m_hi, b_hi)
                c += 1
            r += 1
        if worst < tolerance:
            break
        r_lo, r_hi, c_lo, c_hi = n_lo, n_hi, m_lo, m_hi
    return worst
