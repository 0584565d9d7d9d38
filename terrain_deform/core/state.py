"""Time-varying arrays of the simulator, grouped for the compiled kernels.

Each group is a NamedTuple of arrays: numba takes it as one argument and reads its fields by name,
so a kernel's signature names groups (particles, bodies, blast field) rather than thirty arrays.
The constants they are integrated with live in model.py.

Particles are stored with spare capacity (ParticleStore): the compiled activation and halo stages
write new particles past the live count, and the kernels see views of the live part.
Which grid node holds which particle is a tiled map (NodeIndex): 32 x 32 node tiles, each an
int32 block allocated when a particle first lives there, so a 16M-node grid pays 4 bytes a node
only where bodies or blasts have been, not an int64 for every node.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .contact_law import LAW_GAP, LAW_WIDTH
from .types import BodyMode

HEIGHT_DTYPE = np.float32  # grid heights: 2 cm cells need 1e-7 m, not 1e-16 m


class Particles(NamedTuple):
    """The surface particles (live part of a ParticleStore, or the whole buffer)."""

    pos: np.ndarray  # (n, 3) m
    vel: np.ndarray  # (n, 3) m/s
    mass: np.ndarray  # (n,) kg
    free: np.ndarray  # (n,) bool; pinned particles stand for the static terrain
    home: np.ndarray  # (n,) int64 flat node index of the particle's column
    home_xy: np.ndarray  # (n, 2) m, plan position of that node
    z_rest: np.ndarray  # (n,) m, rest height of the column (falls as it yields)
    rest_steps: np.ndarray  # (n,) int64 steps spent at rest
    z_virgin: np.ndarray  # (n,) m, the undisturbed surface of the column (the initial heights)
    bekker_k: np.ndarray  # (n,) N/m^(n+2), k_c / b + k_phi of the body that loaded it; 0: none
    shear: np.ndarray  # (n,) m, Janosi shear displacement j of the column under a body


def _empty_particles(capacity: int) -> Particles:
    return Particles(np.zeros((capacity, 3)), np.zeros((capacity, 3)), np.zeros(capacity),
                     np.zeros(capacity, dtype=np.bool_), np.zeros(capacity, dtype=np.int64),
                     np.zeros((capacity, 2)), np.zeros(capacity), np.zeros(capacity, dtype=np.int64),
                     np.zeros(capacity), np.zeros(capacity), np.zeros(capacity))


class ParticleStore:
    """Particle arrays with spare capacity; `live` is the view the kernels step."""

    def __init__(self, capacity: int = 1024):
        self.buffer = _empty_particles(capacity)
        self.count = 0
        self.live = self._view()

    @property
    def capacity(self) -> int:
        return len(self.buffer.mass)

    def _view(self) -> Particles:
        n = self.count
        return Particles(*(a[:n] for a in self.buffer))

    def set_count(self, count: int) -> None:
        self.count = count
        self.live = self._view()

    def reserve(self, extra: int) -> None:
        """Room for `extra` more particles (capacity doubles, so appends cost O(1) amortised)."""
        needed = self.count + extra
        if needed <= self.capacity:
            return
        grown = _empty_particles(max(needed, 2 * self.capacity))
        for old, new in zip(self.buffer, grown):
            new[:self.count] = old[:self.count]
        self.buffer = grown
        self.live = self._view()

    def take(self, keep: np.ndarray) -> None:
        """Keep only the particles where keep is True, in their order."""
        kept = int(keep.sum())
        for array in self.buffer:
            array[:kept] = array[:self.count][keep]
        self.set_count(kept)


class NodeIndex(NamedTuple):
    """Tiled per-node values (TileMap): from grid node to particle index (-1: the node has no
    particle), or a float field."""

    tile_block: np.ndarray  # (tiles,) int32 block of each tile, -1 if none
    blocks: np.ndarray  # (capacity, TILE * TILE) int32 particle index per node of the block
    size_x: int
    size_y: int
    tiles_x: int


TILE_SHIFT = 5
TILE = 1 << TILE_SHIFT
TILE_MASK = TILE - 1


@njit(cache=True, inline="always")
def particle_at(index, row, col):
    """Particle of node (row, col), -1 if none (the node must be inside the grid)."""
    block = index.tile_block[(row >> TILE_SHIFT) * index.tiles_x + (col >> TILE_SHIFT)]
    if block < 0:
        return -1
    return index.blocks[block, ((row & TILE_MASK) << TILE_SHIFT) | (col & TILE_MASK)]


@njit(cache=True, inline="always")
def set_particle_at(index, row, col, particle):
    """The node's tile must have its block (TileMap.ensure_tiles)."""
    block = index.tile_block[(row >> TILE_SHIFT) * index.tiles_x + (col >> TILE_SHIFT)]
    index.blocks[block, ((row & TILE_MASK) << TILE_SHIFT) | (col & TILE_MASK)] = particle


@njit(cache=True)
def _tiles_without_block(index, nodes, ring):
    """Tiles that nodes (and, with ring, their 8-neighbours) fall in and that have no block."""
    out = np.empty(0, dtype=np.int64)
    found = []
    seen = {-1: True}
    reach = 1 if ring else 0
    for k in range(nodes.shape[0]):
        row = nodes[k] // index.size_x
        col = nodes[k] % index.size_x
        for dr in (-reach, reach):
            for dc in (-reach, reach):
                r = min(max(row + dr, 0), index.size_y - 1)
                c = min(max(col + dc, 0), index.size_x - 1)
                t = (r >> TILE_SHIFT) * index.tiles_x + (c >> TILE_SHIFT)
                if index.tile_block[t] < 0 and t not in seen:
                    seen[t] = True
                    found.append(t)
    if len(found):
        out = np.array(found, dtype=np.int64)
    return out


class TileMap:
    """A per-node value stored in 32 x 32 tiles that get their block when first written (the
    others read `fill`); `index` is the NamedTuple the kernels read and write through."""

    def __init__(self, size_x: int, size_y: int, dtype=np.int32, fill=-1):
        tiles_x = -(-size_x // TILE)
        tiles_y = -(-size_y // TILE)
        self.fill = fill
        self.index = NodeIndex(np.full(tiles_x * tiles_y, -1, dtype=np.int32),
                               np.full((16, TILE * TILE), fill, dtype=dtype), size_x, size_y, tiles_x)
        self.blocks_used = 0

    @property
    def nbytes(self) -> int:
        return self.index.tile_block.nbytes + self.index.blocks.nbytes

    def _allocate(self, tiles: np.ndarray) -> None:
        if len(tiles) == 0:
            return
        needed = self.blocks_used + len(tiles)
        blocks = self.index.blocks
        if needed > len(blocks):
            grown = np.full((max(needed, 2 * len(blocks)), TILE * TILE), self.fill, dtype=blocks.dtype)
            grown[:len(blocks)] = blocks
            self.index = self.index._replace(blocks=grown)
        self.index.tile_block[tiles] = np.arange(self.blocks_used, needed, dtype=np.int32)
        self.blocks_used = needed

    def ensure_tiles(self, nodes: np.ndarray, ring: bool = False) -> None:
        """Blocks for the tiles of these nodes (with ring: and of their 8-neighbours)."""
        self._allocate(_tiles_without_block(self.index, nodes, ring))

    def ensure_box(self, row0: int, col0: int, row1: int, col1: int) -> None:
        """Blocks for every tile of the node box [row0, row1] x [col0, col1]."""
        tr, tc = np.meshgrid(np.arange(row0 >> TILE_SHIFT, (row1 >> TILE_SHIFT) + 1),
                             np.arange(col0 >> TILE_SHIFT, (col1 >> TILE_SHIFT) + 1), indexing="ij")
        tiles = (tr * self.index.tiles_x + tc).ravel()
        self._allocate(tiles[self.index.tile_block[tiles] < 0])

    def to_dense(self) -> np.ndarray:
        """Every node's value as a (size_y, size_x) array (`fill` where a tile has no block)."""
        ix = self.index
        tiles_y = len(ix.tile_block) // ix.tiles_x
        blocks = np.vstack([ix.blocks, np.full((1, TILE * TILE), self.fill, dtype=ix.blocks.dtype)])
        tiled = blocks[np.where(ix.tile_block >= 0, ix.tile_block, len(ix.blocks))]
        dense = tiled.reshape(tiles_y, ix.tiles_x, TILE, TILE).transpose(0, 2, 1, 3)
        return dense.reshape(tiles_y * TILE, ix.tiles_x * TILE)[:ix.size_y, :ix.size_x].copy()

    def fill_from(self, dense: np.ndarray) -> None:
        """Take every node's value from a (size_y, size_x) array; only tiles holding a value other
        than `fill` get a block (the map must be empty)."""
        ix = self.index
        tiles_y = len(ix.tile_block) // ix.tiles_x
        padded = np.full((tiles_y * TILE, ix.tiles_x * TILE), self.fill, dtype=ix.blocks.dtype)
        padded[:ix.size_y, :ix.size_x] = dense
        tiled = padded.reshape(tiles_y, TILE, ix.tiles_x, TILE).transpose(0, 2, 1, 3).reshape(-1, TILE * TILE)
        used = np.nonzero((tiled != self.fill).any(axis=1))[0]
        self._allocate(used)
        self.index.blocks[self.index.tile_block[used]] = tiled[used]

    def lookup(self, nodes: np.ndarray) -> np.ndarray:
        """The value at each flat node index, `fill` where the tile has no block (vectorised)."""
        nodes = np.asarray(nodes, dtype=np.int64)
        rows, cols = np.divmod(nodes, self.index.size_x)
        blocks = self.index.tile_block[(rows >> TILE_SHIFT) * self.index.tiles_x + (cols >> TILE_SHIFT)]
        out = np.full(len(nodes), self.fill, dtype=self.index.blocks.dtype)
        has = blocks >= 0
        out[has] = self.index.blocks[blocks[has], ((rows[has] & TILE_MASK) << TILE_SHIFT) | (cols[has] & TILE_MASK)]
        return out


class NodeIndexMap(TileMap):
    """Which particle each node holds (-1: none)."""

    def __init__(self, size_x: int, size_y: int):
        super().__init__(size_x, size_y, np.int32, -1)

    def fill_from_nodes(self, nodes: np.ndarray, particles: np.ndarray) -> None:
        """Each of these flat node indices holds that particle (vectorised; the nodes distinct)."""
        rows, cols = np.divmod(np.asarray(nodes, dtype=np.int64), self.index.size_x)
        tiles = (rows >> TILE_SHIFT) * self.index.tiles_x + (cols >> TILE_SHIFT)
        self._allocate(np.unique(tiles[self.index.tile_block[tiles] < 0]))
        offsets = ((rows & TILE_MASK) << TILE_SHIFT) | (cols & TILE_MASK)
        self.index.blocks[self.index.tile_block[tiles], offsets] = particles

    def lookup(self, nodes: np.ndarray) -> np.ndarray:
        return super().lookup(nodes).astype(np.int64)


@njit(cache=True, inline="always")
def value_at(field, row, col):
    """A float TileMap's value at node (row, col): 0 where its tile has no block."""
    block = field.tile_block[(row >> TILE_SHIFT) * field.tiles_x + (col >> TILE_SHIFT)]
    if block < 0:
        return 0.0
    return field.blocks[block, ((row & TILE_MASK) << TILE_SHIFT) | (col & TILE_MASK)]


@njit(cache=True)
def add_to_box(field, row0, col0, delta):
    """Add a (rows, cols) array to a float TileMap from node (row0, col0) (the tiles exist)."""
    for r in range(delta.shape[0]):
        for c in range(delta.shape[1]):
            row = row0 + r
            col = col0 + c
            block = field.tile_block[(row >> TILE_SHIFT) * field.tiles_x + (col >> TILE_SHIFT)]
            field.blocks[block, ((row & TILE_MASK) << TILE_SHIFT) | (col & TILE_MASK)] += delta[r, c]


@njit(cache=True)
def read_box(field, row0, col0, out):
    """Copy a float TileMap's values from node (row0, col0) into a (rows, cols) array (0 where a
    tile has no block)."""
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = value_at(field, row0 + r, col0 + c)


@njit(cache=True)
def set_at_nodes(field, nodes, values):
    """Write values at flat node indices of a float TileMap (their tiles exist)."""
    for k in range(nodes.shape[0]):
        row = nodes[k] // field.size_x
        col = nodes[k] % field.size_x
        block = field.tile_block[(row >> TILE_SHIFT) * field.tiles_x + (col >> TILE_SHIFT)]
        field.blocks[block, ((row & TILE_MASK) << TILE_SHIFT) | (col & TILE_MASK)] = values[k]


class UndisturbedSurface(NamedTuple):
    """The surface bodies' sinkage is measured from (Bekker's z): the initial heights, plus the
    change blasts made (a crater's floor is new, loose ground, not ground pressed down)."""

    initial: np.ndarray  # (rows, cols) float32
    disturbance: NodeIndex  # float32 TileMap of the blasts' height change, 0 elsewhere


# The kernels' ints of the body modes (types.BodyMode).
MODE_KINEMATIC = int(BodyMode.KINEMATIC)
MODE_DYNAMIC = int(BodyMode.DYNAMIC)
MODE_RIG = int(BodyMode.RIG)


class Bodies(NamedTuple):
    """Rigid bodies: state integrated each substep, and their per-body constants."""

    pos: np.ndarray  # (b, 3) m
    vel: np.ndarray  # (b, 3) m/s
    quat: np.ndarray  # (b, 4) (w, x, y, z)
    omega: np.ndarray  # (b, 3) rad/s
    path_start: np.ndarray  # (b, 3) m, kinematic bodies: pose at the start of the step
    path_velocity: np.ndarray  # (b, 3) m/s, kinematic bodies: velocity along the step
    shape: np.ndarray  # (b,) int64, types.BodyShape
    dims: np.ndarray  # (b, 3) m, RigidBody.dimensions
    bound: np.ndarray  # (b,) m, radius of the bounding sphere
    mass: np.ndarray  # (b,) kg
    inertia: np.ndarray  # (b, 3) kg m^2, principal moments about the body axes
    mode: np.ndarray  # (b,) int64, types.BodyMode
    damping_ratio: np.ndarray  # (b,) of the penalty contact (from the restitution)
    friction: np.ndarray  # (b,) tan(phi) against the soil
    bekker_k: np.ndarray  # (b,) N/m^(n+2), k_c / b + k_phi for the body's footprint; 0: no hardening


class BlastField(NamedTuple):
    """Charges whose pressure field acts this step (empty: no blast)."""

    position: np.ndarray  # (k, 3) m
    total_pressure: np.ndarray  # (k,) Pa, eq. 12
    epicentre_radius: np.ndarray  # (k,) m, R_N of eq. 13
    damping: np.ndarray  # (k,) N s/m, global damping inside the blast's reach
    reach: np.ndarray  # (k,) m


NO_BLAST = BlastField(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))


class Bonds(NamedTuple):
    """Bond slots: particle i bonds to neighbour[i, k] for the stencil's eight k where that is >= 0."""

    neighbour: np.ndarray  # (n, 8) int64


# StepLoads.patch's columns: the normal force's moments sum f_n q (x, y, z), the normal force
# sum f_n (their quotient is the contact centroid) and the plan area in contact.
PATCH_MX, PATCH_MY, PATCH_MZ, PATCH_LOAD, PATCH_AREA = range(5)
PATCH_WIDTH = 5
PATCH_MOMENT = slice(PATCH_MX, PATCH_MZ + 1)


class StepLoads(NamedTuple):
    """Time integrals over a step of each body's contact load, and which particles it touched;
    law holds each body's contact law of the last substep (the LAW_* columns)."""

    force: np.ndarray  # (b, 3) N s
    torque: np.ndarray  # (b, 3) N m s about the body origin
    patch: np.ndarray  # (b, PATCH_WIDTH) s, the PATCH_* columns: for the contact centroid and area
    touched: np.ndarray  # (n,) bool
    push: np.ndarray  # (n,) N s, downward force bodies pressed each particle's column with
    law: np.ndarray  # (b, LAW_WIDTH), at the last substep




def step_loads(n_bodies: int, n_particles: int) -> StepLoads:
    """Zeroed step loads (the gap column starts at infinity: no clearance seen)."""
    law = np.zeros((n_bodies, LAW_WIDTH))
    law[:, LAW_GAP] = np.inf
    return StepLoads(np.zeros((n_bodies, 3)), np.zeros((n_bodies, 3)), np.zeros((n_bodies, PATCH_WIDTH)),
                     np.zeros(n_particles, dtype=np.bool_), np.zeros(n_particles), law)


class ContactSamples(NamedTuple):
    """Points of the ground bodies are tested against: plan position, the particles whose
    heights they blend (bilinear weights; a node sample is its own particle with weight 1), the
    penalty stiffness (N/m), the most normal force it transmits (a multiple of its columns' yield
    force), the plan area it stands for and the body whose broad phase found them."""

    xy: np.ndarray  # (T, 2) m
    particle: np.ndarray  # (T, 4) int64
    weight: np.ndarray  # (T, 4)
    stiffness: np.ndarray  # (T,)
    share: np.ndarray  # (T,) the most normal force it transmits, in its columns' yield forces
    area: np.ndarray  # (T,) m^2, plan area the sample stands for
    body: np.ndarray  # (T,) int64


def no_samples() -> ContactSamples:
    return ContactSamples(np.zeros((0, 2)), np.zeros((0, 4), dtype=np.int64), np.zeros((0, 4)),
                          np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))


def no_bodies() -> Bodies:
    """No rigid body (a blast patch's soil)."""
    vec = np.zeros((0, 3))
    return Bodies(vec, vec.copy(), np.zeros((0, 4)), vec.copy(), vec.copy(), vec.copy(), np.zeros(0, dtype=np.int64),
                  vec.copy(), np.zeros(0), np.zeros(0), vec.copy(), np.zeros(0, dtype=np.int64), np.zeros(0),
                  np.zeros(0), np.zeros(0))
