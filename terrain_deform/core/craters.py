"""Blasts at a level of detail set by the crater (docs/MODEL.md, "Craters at any resolution").

A charge's particles live on a grid of their own, a *blast patch*, whose spacing follows the crater
(W/48, or the terrain's spacing where that is coarser) over a square around the charges. The patch
is a TerrainSimulator of its own, stepped with the terrain; each step its height change is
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
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .explosion import Blast, crater_width
from .grid import GridGeometry, bilinear_heights
from .materials import Material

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


@dataclass
class Charge:
    position: np.ndarray
    tnt_mass_kg: float
    ends_at: float  # simulated time the pressure field stops acting
    radius: float  # m, the apparent crater radius predicted against the ground it went off over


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


@njit(cache=True)
def relax_slopes(z, spacing, tan_limit, sweeps, tolerance):
    """Conservative slumping: wherever the drop to one of the 8 neighbours exceeds the limit
    slope, half the excess moves down to it (Gauss-Seidel in a fixed order, so deterministic).
    Returns the largest excess left (m)."""
    rows, cols = z.shape
    straight = tan_limit * spacing
    diagonal = tan_limit * spacing * math.sqrt(2.0)
    worst = 0.0
    for _ in range(sweeps):
        worst = 0.0
        for r in range(rows):
            for c in range(cols):
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        if dr == 0 and dc == 0:
                            continue
                        rr = r + dr
                        cc = c + dc
                        if rr < 0 or cc < 0 or rr >= rows or cc >= cols:
                            continue
                        limit = diagonal if dr != 0 and dc != 0 else straight
                        excess = z[r, c] - z[rr, cc] - limit
                        if excess > 0.0:
                            if excess > worst:
                                worst = excess
                            z[r, c] -= 0.5 * excess
                            z[rr, cc] += 0.5 * excess
        if worst < tolerance:
            break
    return worst


class BlastPatch:
    """One group of charges on its own particle grid, stepped alongside the terrain."""

    def __init__(self, terrain: GridGeometry, surface: np.ndarray, material: Material,
                 charges: list[Charge], time: float, dt: float, particle_mass: float | None,
                 optimise: bool, carried_volume: float = 0.0):
        from .simulator import TerrainSimulator  # the patch is a simulator of its own
        self.material = material
        self.charges = charges
        self.carried_volume = carried_volume  # crater volume of patches merged into this one
        blasts = [Blast(c.tnt_mass_kg, material.for_blast()) for c in charges]
        radii = [b.yield_radius_m for b in blasts]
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
        self.sim = TerrainSimulator(self.geometry, material.for_blast(), heights, dt=dt,
                                    particle_mass=mass, optimise=optimise, blast_patches=False)
        self.sim.time = time
        for charge in charges:
            if charge.ends_at > time:
                self.sim.queue_charge(charge.position, charge.tnt_mass_kg, charge.ends_at - time)
        self.active_blasts: list = []  # the terrain's reports of these charges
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
        deficit = np.maximum(self.reference - self.sim.surface, 0.0)
        return float(deficit.sum()) * self.geometry.resolution ** 2 + self.carried_volume

    def advance(self):
        """One step of the patch. Returns its height change since the last call on the patch grid
        and the terrain node box (row0, col0, row1, col1) that change reaches, or None."""
        if not self.deposited:
            self.sim.step()
            if not self.sim.blasts and not self.sim.particles.free.any():
                self._deposit_ejecta()
                self.deposited = True
        else:
            g = self.geometry
            tan_limit = math.tan(math.radians(self.material.angle_of_repose_deg)) / BILINEAR_SLOPE_MARGIN
            worst = self.sim.relax_terrain(tan_limit, RELAX_SWEEPS_PER_STEP, RELAX_TOLERANCE * g.resolution)
            self.finished = worst < RELAX_TOLERANCE * g.resolution
        # Bilinear interpolation is linear: the terrain's increment is the sample of the patch's.
        delta = self.sim.surface - self._handed_over
        self._handed_over = self.sim.surface.copy()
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
        self.sim.add_to_terrain(volume * weight / total)
