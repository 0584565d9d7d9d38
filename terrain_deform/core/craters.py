"""Blasts at a level of detail set by the crater (docs/MODEL.md, "Craters at any resolution").

A charge's particles live on a grid of their own, a *blast patch*, whose spacing follows the crater
(W/48, or the terrain's spacing where that is coarser) over a square around the charges. The patch
is a soil grid of its own (a SurfaceSim), stepped with the terrain; each step its height change is
interpolated onto the terrain grid and added there, so the terrain keeps its own detail (ruts,
bodies' particles) and the crater is the same at any terrain resolution. When the charges have
acted and the patch's particles have settled, the soil the crater lost, less the material's
compaction, is laid around it as a rim and ejecta blanket, and the slopes relax to the angle of
repose; then the patch hands its last change over and ends.

Charges whose patches overlap in space and time share one patch, so their pressure fields
superpose (kernels: the sum over active charges).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .explosion import Charge, crater_width
from .grid import GridGeometry, bilinear_heights
from .materials import Material
from .state import BlastField, no_bodies, no_samples, step_loads
from .surface import COMPACT_EVERY_STEPS, MAX_SUBSTEPS, SurfaceSim

CELLS_ACROSS_CRATER = 48  # patch spacing: the crater's width over this, or the terrain's spacing
# ... and never finer than eq. 10's width (the sand crater of the charge) over this: a strong
# material's small, fast crater would otherwise cost more a step than sand's.
CELLS_ACROSS_EQ10 = 64
PATCH_HALF_SIZE = 1.8  # patch half-width in yield radii: the blast's reach and the blanket fit
BLANKET_OUTER = 1.3  # the ejecta blanket ends at this many crater radii
RELAX_SWEEPS_PER_STEP = 40
RELAX_TOLERANCE = 1e-3  # of the patch spacing: slopes within this of the limit are settled
# Bilinear interpolation of a field whose 8-neighbour slopes are within tan(phi) can slope up to
# 1.08 tan(phi) inside a cell; relaxing to tan(phi) / 1.08 keeps the terrain's slopes within phi.
BILINEAR_SLOPE_MARGIN = 1.08
BLAST_REACH = 1.15  # particles freed out to this multiple of the yield radius
BLAST_DAMPING_RATIO = 1.0  # critical for the soil's approach to the yield surface: no overshoot


def patch_spacing(terrain_spacing: float, yield_radius: float, tnt_kg: float) -> float:
    return max(terrain_spacing, 2.0 * yield_radius / CELLS_ACROSS_CRATER,
               float(crater_width(tnt_kg / 1000.0)) / CELLS_ACROSS_EQ10)


@njit(cache=True, inline="always")
def _bilinear(field, x0, y0, spacing, x, y):
    """Bilinear sample of a patch field (node (r, c) at x0 + (c + 1/2) H, y0 + (r + 1/2) H);
    zero outside the patch's nodes (on their hull for aligned patches)."""
    rows, cols = field.shape
    fy = (y - y0) / spacing - 0.5
    fx = (x - x0) / spacing - 0.5
    r = int(math.floor(fy))
    c = int(math.floor(fx))
    ty = fy - r
    tx = fx - c
    if r < 0 or c < 0 or r + 1 >= rows or c + 1 >= cols:
        # On the last row or column of nodes (aligned patches) the sample is the node.
        if 0 <= r < rows and 0 <= c < cols and ty < 1e-9 and tx < 1e-9:
            return field[r, c]
        return 0.0
    return ((1.0 - ty) * ((1.0 - tx) * field[r, c] + tx * field[r, c + 1])
            + ty * ((1.0 - tx) * field[r + 1, c] + tx * field[r + 1, c + 1]))


@njit(cache=True, parallel=True)
def add_sampled(field, x0, y0, spacing, xs, ys, heights, surface):
    """heights[i, j] and surface[i, j] += the patch field at terrain node (xs[j], ys[i])."""
    for i in prange(ys.shape[0]):
        for j in range(xs.shape[0]):
            dz = _bilinear(field, x0, y0, spacing, xs[j], ys[i])
            heights[i, j] += dz
            surface[i, j] += dz


@njit(cache=True)
def sample_at(field, x0, y0, spacing, px, py, out):
    for k in range(px.shape[0]):
        out[k] = _bilinear(field, x0, y0, spacing, px[k], py[k])


class BlastPatch:
    """One group of charges on a soil grid of its own (a SurfaceSim under their pressure field),
    stepped alongside the terrain."""

    def __init__(self, terrain: GridGeometry, surface: np.ndarray, material: Material,
                 charges: list[Charge], time: float, dt: float, particle_mass: float | None,
                 optimise: bool, carried_volume: float = 0.0):
        self.material = material
        self.charges = charges  # the terrain's charges, detonated: their fields act until ends_at
        self.carried_volume = carried_volume  # crater volume of patches merged into this one
        radii = [c.blast.yield_radius_m for c in charges]
        largest = int(np.argmax(radii))
        spacing = patch_spacing(terrain.resolution, radii[largest], charges[largest].tnt_mass_kg)
        lo = np.min([c.position[:2] - PATCH_HALF_SIZE * x for c, x in zip(charges, radii)], axis=0)
        hi = np.max([c.position[:2] + PATCH_HALF_SIZE * x for c, x in zip(charges, radii)], axis=0)
        t_lo = np.array([terrain.origin_x, terrain.origin_y])
        t_hi = t_lo + [terrain.extent_x, terrain.extent_y]
        lo = np.maximum(lo, t_lo)
        hi = np.minimum(hi, t_hi)
        if spacing == terrain.resolution:
            # Patch nodes are terrain nodes: the hand-over is exact.
            h = terrain.resolution
            c0, r0 = np.floor((lo - t_lo) / h).astype(int)
            c1, r1 = np.ceil((hi - t_lo) / h).astype(int) - 1
            c1 = min(max(c1, c0 + 1), terrain.size_x - 1)
            r1 = min(max(r1, r0 + 1), terrain.size_y - 1)
            c0, r0 = min(c0, c1 - 1), min(r0, r1 - 1)
            origin = t_lo + h * np.array([c0, r0])
            size = (c1 - c0 + 1, r1 - r0 + 1)
        else:
            nx, ny = (int(max(2, math.ceil(e / spacing))) for e in hi - lo)
            size = (nx, ny)
            origin = lo
        self.geometry = GridGeometry(size[0], size[1], spacing, float(origin[0]), float(origin[1]))
        xs, ys = self.geometry.node_xy()
        gx, gy = np.meshgrid(xs, ys)
        heights, _ = bilinear_heights(terrain, surface, gx.ravel(), gy.ravel())
        heights = np.where(np.isfinite(heights), heights, 0.0).reshape(gx.shape)
        mass = None if particle_mass is None else particle_mass * (spacing / terrain.resolution) ** 2
        self.soil = SurfaceSim(self.geometry, material.for_blast(), heights, particle_mass=mass, optimise=optimise)
        self.time = time
        self.dt = dt
        self.steps = 0
        self._bodies = no_bodies()
        # Charges whose reach is freed at the patch's first step (those still acting).
        self._to_free = [c for c in charges if c.acting(time)]
        self.reference = heights.copy()
        # The terrain nodes this patch can change, and the change handed over so far.
        txs, tys = terrain.node_xy()
        self.cols = np.nonzero((txs >= origin[0]) & (txs <= origin[0] + size[0] * spacing))[0]
        self.rows = np.nonzero((tys >= origin[1]) & (tys <= origin[1] + size[1] * spacing))[0]
        self._xs = txs[self.cols]
        self._ys = tys[self.rows]
        self._handed_over = heights.copy()  # the patch surface the terrain has been given
        self.deposited = False
        self.crater_volume_m3 = 0.0  # at the end of the blast, before the ejecta went out
        self.ejecta_volume_m3 = 0.0
        self.finished = False

    def overlaps(self, position: np.ndarray, reach: float) -> bool:
        g = self.geometry
        return (g.origin_x - reach <= position[0] <= g.origin_x + g.extent_x + reach
                and g.origin_y - reach <= position[1] <= g.origin_y + g.extent_y + reach)

    def crater_volume(self) -> float:
        deficit = np.maximum(self.reference - self.soil.surface, 0.0)
        return float(deficit.sum()) * self.geometry.resolution ** 2 + self.carried_volume

    def advance(self):
        """One step of the patch. Returns its height change since the last call on the patch grid
        and the terrain node box (row0, col0, row1, col1) that change reaches, or None."""
        if not self.deposited:
            acting = self._step_soil()
            if not acting and not self.soil.particles.free.any():
                self._deposit_ejecta()
                self.deposited = True
        else:
            g = self.geometry
            tan_limit = math.tan(math.radians(self.material.angle_of_repose_deg)) / BILINEAR_SLOPE_MARGIN
            worst = self.soil.relax(tan_limit, RELAX_SWEEPS_PER_STEP, RELAX_TOLERANCE * g.resolution)
            self.finished = worst < RELAX_TOLERANCE * g.resolution
        # Bilinear interpolation is linear: the terrain's increment is the sample of the patch's.
        delta = self.soil.surface - self._handed_over
        self._handed_over = self.soil.surface.copy()
        rows, cols = np.nonzero(delta)
        if len(rows) == 0:
            return delta, None
        g = self.geometry
        # Terrain nodes within one patch cell of the changed patch nodes.
        x_lo = g.origin_x + (cols.min() - 0.5) * g.resolution
        x_hi = g.origin_x + (cols.max() + 1.5) * g.resolution
        y_lo = g.origin_y + (rows.min() - 0.5) * g.resolution
        y_hi = g.origin_y + (rows.max() + 1.5) * g.resolution
        c0, c1 = np.searchsorted(self._xs, [x_lo, x_hi])
        r0, r1 = np.searchsorted(self._ys, [y_lo, y_hi])
        if c1 <= c0 or r1 <= r0:
            return delta, None
        return delta, (int(self.rows[r0]), int(self.cols[c0]), int(self.rows[r1 - 1]), int(self.cols[c1 - 1]))

    def _damping(self, charge: Charge) -> float:
        """Global damping (eq. 3) added while a charge acts: critical for the soil's approach to
        the yield surface (Blast.response_rate), so the crater settles without overshoot."""
        return 2.0 * BLAST_DAMPING_RATIO * self.soil.model.particle_mass * charge.blast.response_rate

    def _step_soil(self) -> bool:
        """One step of the patch's soil under the charges' field: the stages of the terrain's
        step, without bodies (RK4 while a field acts: kernels._integrate_particles). Returns
        whether a field acted."""
        soil = self.soil
        for charge in self._to_free:  # activation: the first step frees each charge's reach
            soil.free_within(charge.position, BLAST_REACH * charge.blast.yield_radius_m)
        self._to_free = []
        acting = [c for c in self.charges if c.acting(self.time)]
        soil.bond_new_particles()
        dampings = [self._damping(c) for c in acting]
        field = BlastField(np.array([c.position for c in acting]).reshape(-1, 3),
                           np.array([c.blast.total_pressure_pa for c in acting]),
                           np.array([c.blast.epicentre_radius_m for c in acting]), np.array(dampings),
                           np.array([BLAST_REACH * c.blast.yield_radius_m for c in acting]))
        n_sub = min(max(1, int(math.ceil(self.dt / soil.substep_limit(dampings, None)))), MAX_SUBSTEPS)
        totals = step_loads(0, len(soil.particles.pos))
        soil.run_substeps(n_sub, self.dt / n_sub, field, no_samples(), self._bodies, totals)
        self.time += self.dt
        self.steps += 1
        soil.write_back(mark=False)  # no body queries the patch's tree
        soil.retire(totals.touched, bool(acting), mark=False)
        if self.steps % COMPACT_EVERY_STEPS == 0:
            soil.compact()
        return bool(acting)

    def _deposit_ejecta(self) -> None:
        """The crater's volume, less compaction, as a rim and blanket thinning as r^-3 from the
        crater's edge out to BLANKET_OUTER radii, outside every crater of the patch."""
        self.crater_volume_m3 = self.crater_volume()
        volume = (1.0 - self.material.compaction_fraction) * self.crater_volume_m3
        self.ejecta_volume_m3 = 0.0
        if volume <= 0.0:
            return
        g = self.geometry
        xs, ys = g.node_xy()
        gx, gy = np.meshgrid(xs, ys)
        weight = np.zeros_like(gx)
        outside = np.ones(gx.shape, dtype=bool)
        for charge in self.charges:
            radius = charge.radius
            if radius <= 0.0:
                continue
            r = np.hypot(gx - charge.position[0], gy - charge.position[1])
            outside &= r >= radius
            ring = (r >= radius) & (r <= BLANKET_OUTER * radius)
            weight += np.where(ring, radius ** 3 * (radius / np.maximum(r, 1e-9)) ** 3, 0.0)
        weight *= outside
        total = weight.sum() * g.resolution ** 2
        if total <= 0.0:
            return
        self.ejecta_volume_m3 = volume
        self.soil.add_everywhere(volume * weight / total)
