"""Bond lists of the surface particles: the grid's 8-neighbourhood of their home nodes.

Every particle belongs to one grid node (its column) and bonds to the particles of the eight
nodes around it. At rest this is exactly the set a kd-tree finds within the 1.75 h cutoff (the
paper's §3.5 search: neighbours at h and sqrt(2) h, none at 2 h); under deformation it keeps the
bonds of the surface's own topology, where a distance search loses bonds that stretched past the
cutoff and makes bonds between columns that were never adjacent, with rest lengths of several
cells: that was what made large deformations blow up (docs/MODEL.md, "Large deformation").

The list depends only on which nodes hold particles: it grows when particles are created and is
rebuilt when they are compacted away, never because particles moved.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .state import Bonds, NodeIndex, particle_at

# The eight neighbour offsets (d_row, d_col), in a fixed order so that sums are deterministic;
# offset k and offset 7 - k are opposite.
STENCIL = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)],
                   dtype=np.int64)


@njit(cache=True)
def stencil_bonds(home, index, neighbour, first):
    """Bond slots of particles first.. (index: state.NodeIndex): slot k holds the particle of
    the home node's k-th stencil neighbour, or -1. Each existing particle they neighbour gets
    them in its opposite slot (7 - k), so the lists stay symmetric as particles are added."""
    size_x = index.size_x
    size_y = index.size_y
    for i in range(first, home.shape[0]):
        row = home[i] // size_x
        col = home[i] % size_x
        for k in range(STENCIL.shape[0]):
            r = row + STENCIL[k, 0]
            c = col + STENCIL[k, 1]
            j = -1
            if 0 <= r < size_y and 0 <= c < size_x:
                j = particle_at(index, r, c)
            neighbour[i, k] = j
            if 0 <= j < first:
                neighbour[j, STENCIL.shape[0] - 1 - k] = i


class BondList:
    """The particles' bonds as eight stencil slots each (both directions). Particles added to the
    set get theirs (and their neighbours' slots to them) in place; dropping particles rebuilds."""

    def __init__(self):
        self._slots = np.full((0, STENCIL.shape[0]), -1, dtype=np.int64)
        self.bonds = Bonds(self._slots)
        self.valid = 0  # particles whose slots are up to date
        self.builds = 0

    def update(self, home: np.ndarray, index: NodeIndex, full: bool = False) -> bool:
        """Slots for the particles added since the last update (all of them when full). Returns
        whether anything was built."""
        n = len(home)
        first = 0 if full else min(self.valid, n)
        if first == n and len(self.bonds.neighbour) == n:
            return False
        if len(self._slots) < n:
            grown = np.full((max(n, 2 * len(self._slots)), STENCIL.shape[0]), -1, dtype=np.int64)
            grown[:first] = self._slots[:first]
            self._slots = grown
        stencil_bonds(home, index, self._slots, first)
        self.bonds = Bonds(self._slots[:n])
        self.valid = n
        self.builds += 1
        return True

    def invalidate(self) -> None:
        """The particle set was reordered: the next update rebuilds every slot."""
        self.valid = 0

    def counts(self) -> np.ndarray:
        """Bonds per particle."""
        return np.count_nonzero(self.bonds.neighbour >= 0, axis=1)

    def pairs(self) -> set[tuple[int, int]]:
        """All bonds (i < j), for tests."""
        i, k = np.nonzero(self.bonds.neighbour >= 0)
        j = self.bonds.neighbour[i, k]
        return {(int(a), int(b)) for a, b in zip(i, j) if a < b}


def brute_force_pairs(pos: np.ndarray, radius: float) -> set[tuple[int, int]]:
    """All pairs (i < j) closer than radius, by the O(n^2) definition (for tests)."""
    diff = pos[:, None, :] - pos[None, :, :]
    dist = np.sqrt((diff * diff).sum(axis=2))
    i, j = np.nonzero(np.triu(dist < radius, k=1))
    return set(zip(i.tolist(), j.tolist()))
