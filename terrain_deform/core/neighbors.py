"""Neighbour lists of the surface particles from a kd-tree, rebuilt adaptively (paper §3.5).

The list holds every pair closer than cutoff + skin when it is built (scipy's cKDTree). Bond
forces act only inside the cutoff, so the list stays exact while no pair that was farther than
cutoff + skin can have come inside the cutoff: that needs the two particles together to move
more than skin, which cannot happen while every particle has moved less than skin / 2 since the
build. The substep loop checks that bound and returns early; the simulator then rebuilds. So the
rebuild rate follows the deformation: a resting terrain never rebuilds, a blast rebuilds often.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree


@njit(cache=True)
def _csr_from_pairs(n, pairs):
    """Both-direction CSR lists from (i < j) pairs, each row sorted (deterministic sums).

    Two stable counting sorts of the directed edges, by target then by source: O(n + pairs).
    """
    m = pairs.shape[0]
    src = np.empty(2 * m, dtype=np.int64)
    dst = np.empty(2 * m, dtype=np.int64)
    for k in range(m):
        src[2 * k] = pairs[k, 0]
        dst[2 * k] = pairs[k, 1]
        src[2 * k + 1] = pairs[k, 1]
        dst[2 * k + 1] = pairs[k, 0]
    # Pass 1: order edges by target.
    count = np.zeros(n + 1, dtype=np.int64)
    for e in range(2 * m):
        count[dst[e] + 1] += 1
    for i in range(n):
        count[i + 1] += count[i]
    by_dst = np.empty(2 * m, dtype=np.int64)
    for e in range(2 * m):
        by_dst[count[dst[e]]] = e
        count[dst[e]] += 1
    # Pass 2 (stable): by source; rows come out sorted by target.
    start = np.zeros(n + 1, dtype=np.int64)
    for e in range(2 * m):
        start[src[e] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    cursor = start[:-1].copy()
    index = np.empty(2 * m, dtype=np.int64)
    for k in range(2 * m):
        e = by_dst[k]
        index[cursor[src[e]]] = dst[e]
        cursor[src[e]] += 1
    return start, index


class NeighbourList:
    def __init__(self, cutoff: float, skin: float):
        if cutoff <= 0.0 or skin <= 0.0:
            raise ValueError("cutoff and skin must be positive")
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.start = np.zeros(1, dtype=np.int64)
        self.index = np.zeros(0, dtype=np.int64)
        self.pos_at_build = np.zeros((0, 3))
        self.builds = 0

    @property
    def skin_half(self) -> float:
        return 0.5 * self.skin

    def build(self, pos: np.ndarray) -> None:
        """Full (both directions) CSR lists of all pairs within cutoff + skin."""
        n = len(pos)
        if n < 2:
            pairs = np.zeros((0, 2), dtype=np.int64)
        else:
            tree = cKDTree(pos)
            pairs = tree.query_pairs(self.cutoff + self.skin, output_type="ndarray").astype(np.int64)
        self.start, self.index = _csr_from_pairs(n, np.ascontiguousarray(pairs))
        self.pos_at_build = pos.copy()
        self.builds += 1

    def pair_count(self) -> int:
        return len(self.index) // 2


def brute_force_pairs(pos: np.ndarray, radius: float) -> set[tuple[int, int]]:
    """All pairs (i < j) closer than radius, by the O(n^2) definition (for tests)."""
    diff = pos[:, None, :] - pos[None, :, :]
    dist = np.sqrt((diff * diff).sum(axis=2))
    i, j = np.nonzero(np.triu(dist < radius, k=1))
    return set(zip(i.tolist(), j.tolist()))
