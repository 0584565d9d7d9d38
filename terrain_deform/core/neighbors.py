"""Bond lists of the surface particles: the grid's 8-neighbourhood of their home nodes.

Every particle belongs to one grid node (its column) and bonds to the particles of the eight
nodes around it. At rest this is exactly the set a kd-tree finds within the 1.75 h cutoff (the
paper's §3.5 search: neighbours at h and sqrt(2) h, none at 2 h); under deformation it keeps the
bonds of the surface's own topology, where a distance search loses bonds that stretched past the
cutoff and makes bonds between columns that were never adjacent, with rest lengths of several
cells: that was what made large deformations blow up (docs/MODEL.md, "Large deformation").

The list depends only on which nodes hold particles, so it is rebuilt when particles are
created or compacted away, never because particles moved.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .state import Bonds, NodeIndex, particle_at

# The eight neighbour offsets (d_row, d_col), in a fixed order so that sums are deterministic.
STENCIL = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)],
                   dtype=np.int64)


@njit(cache=True)
def stencil_bonds(home, index, stencil):
    """CSR lists (start, index): for each particle, the particles of its home node's
    8-neighbourhood that exist (index: state.NodeIndex), in stencil order."""
    n = home.shape[0]
    size_x = index.size_x
    size_y = index.size_y
    start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        row = home[i] // size_x
        col = home[i] % size_x
        count = 0
        for k in range(stencil.shape[0]):
            r = row + stencil[k, 0]
            c = col + stencil[k, 1]
            if 0 <= r < size_y and 0 <= c < size_x and particle_at(index, r, c) >= 0:
                count += 1
        start[i + 1] = start[i] + count
    bonded = np.empty(start[n], dtype=np.int64)
    for i in range(n):
        row = home[i] // size_x
        col = home[i] % size_x
        cursor = start[i]
        for k in range(stencil.shape[0]):
            r = row + stencil[k, 0]
            c = col + stencil[k, 1]
            if 0 <= r < size_y and 0 <= c < size_x:
                j = particle_at(index, r, c)
                if j >= 0:
                    bonded[cursor] = j
                    cursor += 1
    return start, bonded


class BondList:
    """The particles' bonds as CSR lists (both directions); rebuilt when the particle set
    changes."""

    def __init__(self):
        self.bonds = Bonds(np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self.builds = 0

    @property
    def start(self) -> np.ndarray:
        return self.bonds.start

    @property
    def index(self) -> np.ndarray:
        return self.bonds.neighbour

    def build(self, home: np.ndarray, index: NodeIndex) -> None:
        self.bonds = Bonds(*stencil_bonds(home, index, STENCIL))
        self.builds += 1

    def pairs(self) -> set[tuple[int, int]]:
        """All bonds (i < j), for tests."""
        out = set()
        for i in range(len(self.start) - 1):
            for j in self.index[self.start[i]:self.start[i + 1]]:
                if i < j:
                    out.add((i, int(j)))
        return out


def brute_force_pairs(pos: np.ndarray, radius: float) -> set[tuple[int, int]]:
    """All pairs (i < j) closer than radius, by the O(n^2) definition (for tests)."""
    diff = pos[:, None, :] - pos[None, :, :]
    dist = np.sqrt((diff * diff).sum(axis=2))
    i, j = np.nonzero(np.triu(dist < radius, k=1))
    return set(zip(i.tolist(), j.tolist()))
