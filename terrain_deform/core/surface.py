"""SurfaceSim: one grid's soil and the stages that advance it, with no body in mind.

It holds the static heights, the visible surface (static plus free particles), the undisturbed
surface bodies' sinkage is measured from, the surface particles with their node index and bonds,
and the BVH over the surface. Its stages: free particles at nodes (activation), keep the pinned
ring around them and bond new ones (neighbours), integrate them (substeps, kernels.run_substeps),
write their heights back (write_back), return resting ones to the grid and drop unused pinned
ones (retirement, compaction).

The terrain (simulator.py) is a SurfaceSim with bodies, berms and blast patches on top; a blast
patch (craters.py) is a SurfaceSim under a charge's pressure field. Nothing here imports ROS.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from . import kernels
from .activation import activate_nodes, add_halo, compact
from .broad_phase import missing_particles
from .bulldozing import NO_LAYER, NO_WALL, relax_slopes
from .bvh import TerrainBVH
from .grid import GridGeometry, bilinear_heights, flat_surface
from .materials import Material
from .model import BLAST_LOAD_CAP, build_model
from .neighbors import BondList
from .state import (
    HEIGHT_DTYPE,
    NO_BLAST,
    BlastField,
    Bodies,
    ContactSamples,
    NodeIndexMap,
    Particles,
    ParticleStore,
    StepLoads,
    TileMap,
    UndisturbedSurface,
    add_to_box,
)
from .write_back import reset_non_finite, retire, write_surface

log = logging.getLogger(__name__)

SAFETY = 0.5  # fraction of the explicit stability limit a substep may use
# Fraction of the damped bound of a column under a body (damped_euler_bound, its worst mode
# taken: every bond against it, the penalty's damper at the reduced mass of a particle alone):
# that bound is exact for the linear column, so the margin covers the bonds' nonlinearity.
CONTACT_SAFETY = 0.9
RK4_LIMIT = 2.785  # RK4 stability bound on the negative real axis, times 1/omega
COMPRESSION_STIFFENING = 5.9  # Phi''(0.8 r0) / Phi''(r0) for (m, n) = (2, 4)
REST_SPEED_RATIO = 0.25  # particle at rest below this many grid spacings per second
RETIRE_AFTER_STEPS = 4  # steps at rest before a particle returns to the grid
# Unused pinned particles are dropped this often: compaction reorders the particles, so the bond
# list is rebuilt after it.
COMPACT_EVERY_STEPS = 10
BLAST_CFL = 0.25  # a blast substep moves a particle at most this many grid spacings
MAX_SUBSTEPS = 4000


def damped_euler_bound(omega2: float, beta: float) -> float:
    """Longest stable step (s) of symplectic Euler on x'' = -omega2 x - beta x' with the damping
    explicit: the update's eigenvalues stay in the unit circle while h^2 omega2 + 2 h beta <= 4
    (beta < 0 where an implicit damping outweighs the explicit one)."""
    return 4.0 / (beta + math.sqrt(beta * beta + 4.0 * omega2))


def checked_heights(geometry: GridGeometry, heights) -> np.ndarray:
    heights = np.asarray(heights)
    if heights.shape != (geometry.size_y, geometry.size_x) or not np.all(np.isfinite(heights)):
        raise ValueError("heights must be a finite (size_y, size_x) array")
    return np.array(heights, dtype=HEIGHT_DTYPE)


def shifted(grid: np.ndarray, rows: int, cols: int, fill=0.0) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
    """grid seen from a window moved by (rows, cols) nodes (new[r, c] = grid[r + rows, c + cols]),
    `fill` where that lies outside it; and the node boxes (row0, col0, row1, col1, inclusive) of
    the new window not covered by the old one (at most two)."""
    size_y, size_x = grid.shape
    out = np.full_like(grid, fill)
    r0, r1 = max(0, -rows), min(size_y, size_y - rows)
    c0, c1 = max(0, -cols), min(size_x, size_x - cols)
    if r0 >= r1 or c0 >= c1:
        return out, [(0, 0, size_y - 1, size_x - 1)]
    out[r0:r1, c0:c1] = grid[r0 + rows:r1 + rows, c0 + cols:c1 + cols]
    boxes = [(a, 0, b - 1, size_x - 1) for a, b in ((0, r0), (r1, size_y)) if b > a]
    boxes += [(r0, a, r1 - 1, b - 1) for a, b in ((0, c0), (c1, size_x)) if b > a]
    return out, boxes


def _box(box: np.ndarray):
    return None if box[0] < 0 else (int(box[0]), int(box[1]), int(box[2]), int(box[3]))


class SurfaceSim:
    def __init__(self, geometry: GridGeometry, material: Material, heights: np.ndarray | None = None,
                 particle_mass: float | None = None, optimise: bool = True):
        self.geometry = geometry
        self.material = material
        self.optimise = optimise
        self.model = build_model(geometry, material, particle_mass)
        self.rest_speed = REST_SPEED_RATIO * geometry.resolution
        # A flat start's float64 array is dropped before the grids are built (a 2048^2 grid's is 34 MB).
        self.initial = checked_heights(geometry, flat_surface(geometry) if heights is None else heights)
        self.node_x, self.node_y = geometry.node_xy()
        self.reset()

    def reset(self) -> None:
        """Back to the initial surface, no particles."""
        g = self.geometry
        self.heights = self.initial.copy()  # static terrain (grid + written-back)
        self.surface = self.heights.copy()  # what is seen: static + free particles
        self.store = ParticleStore()
        self.nodes = NodeIndexMap(g.size_x, g.size_y)
        self.disturbance = TileMap(g.size_x, g.size_y, np.float32, 0.0)  # blasts' and edits' change of the surface
        self.neighbours = BondList()
        self.halo_pending = False  # particles were created or freed since the ring was last kept
        self.bvh = TerrainBVH(g, self.surface, lazy=self.optimise)

    @property
    def particles(self) -> Particles:
        """The live particle arrays (views: they change as the soil is stepped)."""
        return self.store.live

    @property
    def memory_bytes(self) -> int:
        """Bytes the soil holds: height grids, node index, BVH and particles."""
        grids = self.heights.nbytes + self.surface.nbytes + self.initial.nbytes
        maps = self.nodes.nbytes + self.disturbance.nbytes
        return grids + maps + self.bvh.nbytes + sum(a.nbytes for a in self.store.buffer)

    def undisturbed(self) -> UndisturbedSurface:
        return UndisturbedSurface(self.initial, self.disturbance.index)

    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Visible heights at plan points (bilinear), and whether each is on the grid."""
        return bilinear_heights(self.geometry, self.surface, x, y)

    # ------------------------------------------------------------ whole grid
    def add_everywhere(self, delta: np.ndarray) -> None:
        """Add a height change everywhere (no particle may be free)."""
        self.heights += delta.astype(HEIGHT_DTYPE)
        self.surface[:] = self.heights
        self.bvh.mark_all_dirty()

    def relax(self, tan_limit: float, sweeps: int, tolerance: float) -> float:
        """Slump slopes steeper than tan_limit (bulldozing.relax_slopes; no particle may be free).
        Returns the largest excess left (m)."""
        worst = relax_slopes(self.heights, self.geometry.resolution, tan_limit, sweeps, tolerance, NO_LAYER, NO_WALL)
        self.surface[:] = self.heights
        self.bvh.mark_all_dirty()
        return worst

    def shift(self, box, change: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add a height change (rows, cols, m) over a node box: heights, the visible surface, the
        undisturbed surface and every particle there with its rest height. Returns the particles
        inside the box and the change each got."""
        row0, col0, row1, col1 = box
        rows, cols = slice(row0, row1 + 1), slice(col0, col1 + 1)
        before = self.heights[rows, cols].copy()
        self.heights[rows, cols] = self.heights[rows, cols] + change  # summed in float64, stored float32
        self.surface[rows, cols] = self.surface[rows, cols] + change
        self.disturbance.ensure_box(row0, col0, row1, col1)
        add_to_box(self.disturbance.index, row0, col0, self.heights[rows, cols] - before)
        p = self.store.live
        inside = np.zeros(0, dtype=np.int64)
        dz = np.zeros(0)
        if len(p.home):
            r, c = np.divmod(p.home, self.geometry.size_x)
            inside = np.nonzero((r >= row0) & (r <= row1) & (c >= col0) & (c <= col1))[0]
            if len(inside):
                dz = change[r[inside] - row0, c[inside] - col0]
                p.pos[inside, 2] += dz
                p.z_rest[inside] += dz
                p.z_virgin[inside] += dz
        self.bvh.mark_dirty_box(row0, col0, row1, col1)
        return inside, dz

    def set_ground(self, heights: np.ndarray, initial: np.ndarray, disturbance: np.ndarray) -> None:
        """New static heights, initial heights and disturbance over the whole grid (no particle
        may exist: after reset())."""
        self.heights = np.array(heights, dtype=HEIGHT_DTYPE)
        self.surface = self.heights.copy()
        self.initial = np.array(initial, dtype=HEIGHT_DTYPE)
        self.disturbance = TileMap(self.geometry.size_x, self.geometry.size_y, np.float32, 0.0)
        self.disturbance.fill_from(disturbance)
        self.bvh = TerrainBVH(self.geometry, self.surface, lazy=self.optimise)

    def move_window(self, geometry: GridGeometry, rows: int, cols: int, incoming) -> None:
        """Move the grid over the world by (rows, cols) nodes to `geometry` (its new node (r, c) is
        the old (r + rows, c + cols); same size and resolution). What stays in view keeps its
        heights, surface, undisturbed surface and particles; incoming(row0, col0, row1, col1), a
        node box of the new grid, gives (heights, initial heights, disturbance) of the ground coming
        into view. Pinned particles that leave the view are dropped; a free one may not leave
        (ValueError: wait until it has come to rest)."""
        old = self.geometry
        if (geometry.size_x, geometry.size_y, geometry.resolution) != (old.size_x, old.size_y, old.resolution):
            raise ValueError("a moved grid keeps its size and resolution")
        p = self.store.live
        row, col = np.divmod(p.home, old.size_x)
        row, col = row - rows, col - cols
        keep = (row >= 0) & (row < geometry.size_y) & (col >= 0) & (col < geometry.size_x)
        if np.any(p.free & ~keep):
            raise ValueError("a free particle would leave the grid")
        heights, new_boxes = shifted(self.heights, rows, cols)
        surface, _ = shifted(self.surface, rows, cols)
        initial, _ = shifted(self.initial, rows, cols)
        disturbance, _ = shifted(self.disturbance.to_dense(), rows, cols)
        for box in new_boxes:
            r0, c0, r1, c1 = box
            h, i, d = incoming(*box)
            heights[r0:r1 + 1, c0:c1 + 1] = h
            surface[r0:r1 + 1, c0:c1 + 1] = h
            initial[r0:r1 + 1, c0:c1 + 1] = i
            disturbance[r0:r1 + 1, c0:c1 + 1] = d
        self.geometry = geometry
        self.node_x, self.node_y = geometry.node_xy()
        self.heights, self.surface, self.initial = heights, surface, initial
        self.disturbance = TileMap(geometry.size_x, geometry.size_y, np.float32, 0.0)
        self.disturbance.fill_from(disturbance)
        self.store.take(keep)
        homes = row[keep] * geometry.size_x + col[keep]
        self.store.live.home[:] = homes
        self.nodes = NodeIndexMap(geometry.size_x, geometry.size_y)
        self.nodes.fill_from_nodes(homes, np.arange(len(homes), dtype=np.int32))
        self.neighbours = BondList()
        self.halo_pending = True
        self.bvh = TerrainBVH(geometry, self.surface, lazy=self.optimise)

    # ------------------------------------------------------------ activation
    def free_nodes(self, nodes: np.ndarray) -> None:
        """Make the particles of these grid nodes (flat indices) free, creating them where needed."""
        nodes = np.asarray(nodes, dtype=np.int64)
        if len(nodes) == 0:
            return
        missing = missing_particles(self.nodes.index, nodes)
        if missing:  # room, and tiles in the node index, for the particles to create
            self.nodes.ensure_tiles(nodes)
            self.store.reserve(missing)
        count, created, freed = activate_nodes(self.nodes.index, self.store.buffer, self.store.count, nodes,
                                               self.heights, self.undisturbed(), self.node_x, self.node_y,
                                               self.model.particle_mass)
        if count != self.store.count:
            self.store.set_count(count)
        # New particles get their bonds at the next step; freed pinned ones already have theirs.
        self.halo_pending |= created or freed

    def free_within(self, centre: np.ndarray, reach: float) -> None:
        """Free the nodes within reach of a charge (the vertical offset scaled by eq. 13's kappa)."""
        if reach <= 0.0:
            return
        g = self.geometry
        res = g.resolution
        c_lo = max(int((centre[0] - reach - g.origin_x) / res), 0)
        c_hi = min(int((centre[0] + reach - g.origin_x) / res) + 1, g.size_x - 1)
        r_lo = max(int((centre[1] - reach - g.origin_y) / res), 0)
        r_hi = min(int((centre[1] + reach - g.origin_y) / res) + 1, g.size_y - 1)
        if c_lo > c_hi or r_lo > r_hi:
            return
        rr, cc = np.meshgrid(np.arange(r_lo, r_hi + 1), np.arange(c_lo, c_hi + 1), indexing="ij")
        dx = self.node_x[cc] - centre[0]
        dy = self.node_y[rr] - centre[1]
        dz = self.surface[rr, cc] - centre[2]
        kappa = self.material.blast_depth_attenuation
        inside = dx * dx + dy * dy + (kappa * dz) ** 2 < reach * reach
        self.free_nodes((rr[inside] * g.size_x + cc[inside]).astype(np.int64))

    # ------------------------------------------------------------ neighbours
    def bond_new_particles(self) -> bool:
        """Keep the pinned ring around the free particles (only newly freed ones can lack it) and
        give new particles their bonds. Returns whether the bond list was built anew."""
        if self.halo_pending:
            self._ensure_halo()
            self.halo_pending = False
        return self.rebuild_bonds(full=not self.optimise)

    def _ensure_halo(self) -> None:
        store = self.store
        free_homes = store.live.home[store.live.free]
        self.nodes.ensure_tiles(free_homes, ring=True)
        while True:
            count, complete = add_halo(self.nodes.index, store.buffer, store.count, self.heights,
                                       self.undisturbed(), self.node_x, self.node_y, self.model.particle_mass)
            store.set_count(count)
            if complete:
                break
            store.reserve(store.capacity)

    def rebuild_bonds(self, full: bool = True) -> bool:
        """Bonds of the current particle set: all of them, or (full=False, what a step does) only
        those of particles added since the last call. Returns whether the list was built anew."""
        return self.neighbours.update(self.store.live.home, self.nodes.index, full)

    # -------------------------------------------------------------- substeps
    def substep_limit(self, blast_dampings: list[float], contact_damping_ratio: float | None) -> float:
        """Longest stable substep of the particles (s): bonds and support (explicit Euler); with
        bodies (contact_damping_ratio: the largest of their penalties' damping ratios) the
        damped bound of a column under one (damped_euler_bound); under a blast's field
        (blast_dampings, N s/m, one per charge: RK4, the bonds stiffened by compression, the flow
        under the capped load)."""
        model = self.model
        m = model.particle_mass
        blast_on = bool(blast_dampings)
        stiffen = COMPRESSION_STIFFENING if blast_on else 1.0
        k_bond = 8.0 * self.material.bond_stiffness() * stiffen
        k_contact = model.contact_modulus * model.area if contact_damping_ratio is not None else 0.0
        # RK4 (a blast's field) takes a body's penalty explicitly in its bound; Euler below.
        omega = math.sqrt((model.support_k + k_bond + (k_contact if blast_on else 0.0)) / m)
        limit = (RK4_LIMIT if blast_on else 2.0) * SAFETY / omega
        # Global damping is implicit in Euler steps; the neighbours' viscous damping is not. Under
        # a blast every free particle feels the blast's damping.
        damping = 8.0 * model.bond_damping
        if blast_on:
            damping = max(damping, max(blast_dampings) + 8.0 * model.bond_damping)
            # Fastest soil flow under the capped load: (cap - 1) sigma A / gamma_blast.
            flow = (BLAST_LOAD_CAP - 1.0) * self.material.bearing_capacity * model.area / min(blast_dampings)
            limit = min(limit, BLAST_CFL * self.geometry.resolution / flow)
        if contact_damping_ratio is not None and not blast_on:
            # The penalty's spring and damper (reduced mass at most the particle's), on a column
            # that bears elastically (its support's spring, the global damping implicit) and on
            # one that flows under the body (no support spring, no global damping).
            c_explicit = damping + 2.0 * contact_damping_ratio * math.sqrt(k_contact * m)
            elastic = damped_euler_bound((model.support_k + k_bond + k_contact) / m, (c_explicit - model.gamma) / m)
            flowing = damped_euler_bound((k_bond + k_contact) / m, c_explicit / m)
            limit = min(limit, CONTACT_SAFETY * min(elastic, flowing))
        return min(limit, m / damping)

    def run_substeps(self, n_sub: int, h: float, blast: BlastField, samples: ContactSamples,
                     bodies: Bodies, totals: StepLoads) -> None:
        if len(self.store.live.pos) or len(bodies.pos):  # an idle terrain skips even the call
            kernels.run_substeps(n_sub, h, self.model, self.store.live, self.neighbours.bonds, blast, samples,
                                 bodies, totals)

    # ------------------------------------------------- write-back, retirement
    def write_back(self, mark: bool):
        """Non-finite particles (never expected) back to rest, then the free particles' heights
        into the visible surface; BVH leaves of changed nodes marked when mark (only bodies query
        the tree). Returns the changed node box or None."""
        size_x = self.geometry.size_x
        reset = reset_non_finite(self.store.live, self.heights, size_x)
        if reset:
            log.warning("reset %d non-finite particles to the grid", reset)
        return _box(write_surface(self.store.live, self.surface, self.bvh.dirty, mark, size_x))

    def retire(self, touched: np.ndarray, hold: bool, mark: bool):
        """Particles at rest for RETIRE_AFTER_STEPS (and not touched, nor held by a blast) return
        their heights to the grid. Returns the changed node box or None."""
        return _box(retire(self.store.live, touched, hold, self.rest_speed, RETIRE_AFTER_STEPS, self.heights,
                           self.surface, self.bvh.dirty, mark, self.geometry.size_x))

    def compact(self) -> None:
        """Drop pinned particles that no free particle bonds to (reorders the particles)."""
        count = compact(self.nodes.index, self.store.buffer, self.store.count)
        if count != self.store.count:
            self.store.set_count(count)
            self.neighbours.invalidate()


__all__ = ["COMPACT_EVERY_STEPS", "MAX_SUBSTEPS", "NO_BLAST", "SurfaceSim", "checked_heights", "shifted"]
