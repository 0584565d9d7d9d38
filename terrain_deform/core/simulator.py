"""TerrainSimulator: owns the height grid, the surface particles, the bodies and the blasts.

One call of step() advances the world by dt (default 1/60 s):
  1. detonate queued charges: kick exposed bodies and start (or join) a blast patch, a
     simulator of its own at the crater's level of detail (craters.py); step every patch and
     add its height change to the terrain (a patch frees the particles its blast moves);
  2. broad phase: query the BVH with each body's swept box, free the particles under it and
     collect the contact samples (soil columns) under it;
  3. keep a ring of pinned particles around the free ones (the static terrain they bond to) and
     rebuild the bond lists (the grid stencil) if the particle set changed;
  4. substeps inside compiled code (kernels.run_substeps);
  5. write the free particles' heights into the surface the BVH and the node read;
  6. retire particles that have come to rest: their heights go back into the grid.
Nothing here imports ROS; the node converts messages to and from these calls.
"""
from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels
from .bodies import BodyReport, SphereBody, unit_quaternion
from .bvh import TerrainBVH
from .craters import PATCH_HALF_SIZE, BlastPatch, Charge, add_sampled, sample_at
from .explosion import Blast
from .grid import GridGeometry, bilinear_heights, flat_surface, union_box
from .materials import Material
from .neighbors import BondList

log = logging.getLogger(__name__)

GRAVITY = 9.81
CONTACT_STIFFNESS_RATIO = 4.0  # body contact modulus / support modulus
SAFETY = 0.5  # fraction of the explicit stability limit a substep may use
RK4_LIMIT = 2.785  # RK4 stability bound on the negative real axis, times 1/omega
COMPRESSION_STIFFENING = 5.9  # Phi''(0.8 r0) / Phi''(r0) for (m, n) = (2, 4)
REST_SPEED_RATIO = 0.25  # particle at rest below this many grid spacings per second
RETIRE_AFTER_STEPS = 4  # steps at rest before a particle returns to the grid
COMPACT_EVERY_STEPS = 10
# Particles are freed around a body with this much slack (grid spacings), and freed again only
# when the body has used half of it: the particle set, and so the neighbour list, changes
# every few steps rather than every step.
ACTIVATION_SLACK = 2.0
MAX_SUBSTEPS = 4000
# A contact sample transmits at most this multiple of its column's bearing force: overloaded
# soil flows at a bounded rate instead of being shot away.
CONTACT_LOAD_CAP = 4.0
MAX_SAMPLES_PER_SIDE = 4  # contact samples per cell side where a body spans few columns
BLAST_REACH = 1.15  # particles freed out to this multiple of the yield radius
MAX_QUEUED_BLASTS = 64
BLAST_DAMPING_RATIO = 1.0  # critical for the soil's approach to the yield surface: no overshoot
# The ground load of a blast is capped at this multiple of the bearing capacity: stress beyond
# the soil's strength goes into ejecta, which a surface model does not carry. The cap leaves the
# yield surface (where the load equals the bearing capacity) and so the crater unchanged.
BLAST_LOAD_CAP = 2.0
BLAST_CFL = 0.25  # a blast substep moves a particle at most this many grid spacings


@dataclass(eq=False)  # one blast is itself only: its fields hold arrays
class ActiveBlast:
    blast: Blast
    position: np.ndarray
    ends_at: float
    predicted_width: float
    predicted_depth: float


@dataclass
class PhaseTimes:
    """Seconds spent per phase, accumulated since the last reset()."""

    neighbours: float = 0.0
    bvh: float = 0.0
    substeps: float = 0.0
    write_back: float = 0.0
    bookkeeping: float = 0.0
    steps: int = 0
    substep_count: int = 0
    neighbour_builds: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class StepReport:
    time: float
    substeps: int
    free_particles: int
    total_particles: int
    neighbour_builds: int
    bodies: list[BodyReport] = field(default_factory=list)
    detonations: list[ActiveBlast] = field(default_factory=list)
    changed_box: tuple | None = None  # (row0, col0, row1, col1) of heights changed, inclusive
    teleported: list[str] = field(default_factory=list)  # kinematic bodies moved without a sweep


class TerrainSimulator:
    def __init__(self, geometry: GridGeometry, material: Material, heights: np.ndarray | None = None,
                 dt: float = 1.0 / 60.0, particle_mass: float | None = None, optimise: bool = True,
                 blast_patches: bool = True, max_body_speed: float = 30.0):
        if not (np.isfinite(dt) and 1e-5 <= dt <= 0.1):
            raise ValueError(f"dt must be in [1e-5, 0.1] s, got {dt}")
        self.geometry = geometry
        self.material = material
        self.dt = float(dt)
        self.optimise = optimise
        # A kinematic pose that implies a faster motion is a teleport: no swept contact.
        if not (np.isfinite(max_body_speed) and max_body_speed > 0.0):
            raise ValueError("max_body_speed must be positive")
        self.max_body_speed = float(max_body_speed)
        # Blasts on patches of their own (craters.py), or on this grid's particles (a patch).
        self.blast_patches = blast_patches
        self._explicit_particle_mass = particle_mass
        res = geometry.resolution
        self.area = res * res
        self.particle_mass = float(particle_mass) if particle_mass else material.areal_density * self.area
        if not (np.isfinite(self.particle_mass) and self.particle_mass > 0.0):
            raise ValueError("particle mass must be positive")
        self.support_k = material.support_modulus * self.area
        # The bearing capacity is what the soil carries beyond the layer's own weight.
        self.yield_force = material.bearing_capacity * self.area + self.particle_mass * GRAVITY
        self.gamma = 2.0 * material.damping_ratio * math.sqrt(self.support_k * self.particle_mass)
        k_bond = material.bond_stiffness()
        self.bond_damping = 2.0 * material.bond_damping_ratio * math.sqrt(k_bond * self.particle_mass)
        self.e0_scale = material.dissociation_energy / material.e0_reference_spacing ** 2
        self.contact_modulus = CONTACT_STIFFNESS_RATIO * material.support_modulus
        self.rest_speed = REST_SPEED_RATIO * res
        self.bodies: list[SphereBody] = []
        self._body_index: dict[str, int] = {}
        if heights is None:
            heights = flat_surface(geometry)
        heights = np.array(heights, dtype=np.float64)
        if heights.shape != (geometry.size_y, geometry.size_x) or not np.all(np.isfinite(heights)):
            raise ValueError("heights must be a finite (size_y, size_x) array")
        self.initial_heights = heights.copy()
        self.timers = PhaseTimes()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial surface, no particles, bodies at their initial states."""
        g = self.geometry
        self.time = 0.0
        self.heights = self.initial_heights.copy()  # static terrain (grid + written-back)
        self.surface = self.heights.copy()  # what is seen: static + free particles
        xs, ys = g.node_xy()
        self._node_x = xs
        self._node_y = ys
        self.node_particle = np.full(g.node_count, -1, dtype=np.int64)
        self.pos = np.zeros((0, 3))
        self.vel = np.zeros((0, 3))
        self.free = np.zeros(0, dtype=np.bool_)
        self.home = np.zeros(0, dtype=np.int64)  # flat node index
        self.home_xy = np.zeros((0, 2))
        self.z_rest = np.zeros(0)
        self.mass = np.zeros(0)
        self.rest_steps = np.zeros(0, dtype=np.int64)
        self.neighbours = BondList()
        self._neighbours_stale = True
        self._halo_needed = False
        self.bvh = TerrainBVH(g, self.surface, lazy=self.optimise)
        self._activation_centre: dict[int, np.ndarray] = {}
        self._activation_nodes: dict[int, np.ndarray] = {}
        self.blasts: list[ActiveBlast] = []
        self._queued: list[tuple[np.ndarray, float, float | None]] = []
        self.patches: list[BlastPatch] = []
        # (crater, ejecta) volume in m^3 of the last blast patch that ended.
        self.last_crater_volumes: tuple[float, float] = (0.0, 0.0)
        n = len(self.bodies)
        self.body_pos = np.zeros((n, 3))
        self.body_vel = np.zeros((n, 3))
        self.body_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.body_omega = np.zeros((n, 3))
        self._kin_target = np.zeros((n, 3))
        for i, body in enumerate(self.bodies):
            self.body_pos[i] = body.position
            self.body_vel[i] = body.velocity
            self._kin_target[i] = body.position
        self._refresh_body_constants()
        self.timers = PhaseTimes()

    @property
    def charges_pending(self) -> int:
        """Charges accepted and not detonated yet (they go off at the next step)."""
        return len(self._queued)

    @property
    def settled(self) -> bool:
        """Nothing in motion: no charge pending, no blast or patch running, no particle free."""
        return not (self._queued or self.blasts or self.patches or np.any(self.free))

    def replace_terrain(self, heights: np.ndarray) -> None:
        """Make heights the initial surface and reset onto it (bodies to their initial states)."""
        heights = np.array(heights, dtype=np.float64)
        if heights.shape != self.initial_heights.shape or not np.all(np.isfinite(heights)):
            raise ValueError("heights must be a finite (size_y, size_x) array")
        self.initial_heights = heights
        self.reset()

    def add_body(self, body: SphereBody) -> int:
        if body.name in self._body_index:
            raise ValueError(f"body {body.name!r} already exists")
        if not self.bodies:
            self.bvh.mark_all_dirty()  # heights changed unmarked while no body needed the tree
        self.bodies.append(body)
        self._body_index[body.name] = len(self.bodies) - 1
        self.body_pos = np.vstack([self.body_pos, np.asarray(body.position, dtype=np.float64)])
        self.body_vel = np.vstack([self.body_vel, np.asarray(body.velocity, dtype=np.float64)])
        self.body_quat = np.vstack([self.body_quat, [1.0, 0.0, 0.0, 0.0]])
        self.body_omega = np.vstack([self.body_omega, np.zeros(3)])
        self._kin_target = np.vstack([self._kin_target, np.asarray(body.position, dtype=np.float64)])
        self._refresh_body_constants()
        return len(self.bodies) - 1

    def body_index(self, name: str) -> int:
        if name not in self._body_index:
            raise KeyError(f"unknown body {name!r}")
        return self._body_index[name]

    def _refresh_body_constants(self) -> None:
        b = self.bodies
        self.body_radius = np.array([x.radius for x in b], dtype=np.float64)
        self.body_mass = np.array([x.mass for x in b], dtype=np.float64)
        self.body_inertia = np.array([x.inertia for x in b], dtype=np.float64)
        self.body_dynamic = np.array([x.mode == "dynamic" for x in b], dtype=np.bool_)

    def set_body_pose(self, name: str, position, orientation=None) -> None:
        """Target pose of a kinematic body at the end of the next step."""
        i = self.body_index(name)
        if self.bodies[i].mode != "kinematic":
            raise ValueError(f"body {name!r} is dynamic; its pose is integrated, not set")
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("position must be three finite numbers")
        self._kin_target[i] = p
        if orientation is not None:
            self.body_quat[i] = unit_quaternion(orientation)

    def place_body(self, name: str, position, velocity=(0.0, 0.0, 0.0)) -> None:
        """Teleport a body (either mode) and set its velocity."""
        i = self.body_index(name)
        p = np.asarray(position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        if p.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise ValueError("position and velocity must be three finite numbers each")
        self.body_pos[i] = p
        self.body_vel[i] = v
        self._kin_target[i] = p

    # ------------------------------------------------------------- explosions
    def blast_for(self, tnt_mass_kg: float) -> Blast:
        return Blast(float(tnt_mass_kg), self.material.for_blast())

    def predict_crater(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Quasi-static (width, depth) the model predicts for a charge at this position."""
        p = np.asarray(position, dtype=np.float64)
        ground = float(bilinear_heights(self.geometry, self.surface, p[:1], p[1:2])[0][0])
        if not np.isfinite(ground):
            return 0.0, 0.0
        return self.blast_for(tnt_mass_kg).predicted_crater(p[2] - ground)

    def explode(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Queue a charge to detonate at the start of the next step; returns predicted (W, D)."""
        p = np.asarray(position, dtype=np.float64)
        m = float(tnt_mass_kg)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("charge position must be three finite numbers")
        if not (np.isfinite(m) and m > 0.0):
            raise ValueError("tnt_mass_kg must be positive and finite")
        if len(self._queued) >= MAX_QUEUED_BLASTS:
            raise ValueError("too many charges queued for one step")
        self._queued.append((p, m, None))
        return self.predict_crater(p, m)

    def queue_charge(self, position, tnt_mass_kg: float, duration_s: float) -> None:
        """A charge whose field acts for duration_s from the next step (a blast patch's own)."""
        self._queued.append((np.asarray(position, dtype=np.float64), float(tnt_mass_kg), float(duration_s)))

    def _detonate(self, position: np.ndarray, tnt_mass_kg: float, impulses: np.ndarray,
                  duration_s: float | None = None) -> ActiveBlast:
        blast = self.blast_for(tnt_mass_kg)
        width, depth = self.predict_crater(position, tnt_mass_kg)
        duration = blast.duration_s if duration_s is None else duration_s
        active = ActiveBlast(blast, position, self.time + duration, width, depth)
        g = self.geometry
        reach = BLAST_REACH * blast.yield_radius_m
        if self.blast_patches:
            self._start_patch(active)
        elif reach > 0.0:
            res = g.resolution
            c_lo = max(int((position[0] - reach - g.origin_x) / res), 0)
            c_hi = min(int((position[0] + reach - g.origin_x) / res) + 1, g.size_x - 1)
            r_lo = max(int((position[1] - reach - g.origin_y) / res), 0)
            r_hi = min(int((position[1] + reach - g.origin_y) / res) + 1, g.size_y - 1)
            if c_lo <= c_hi and r_lo <= r_hi:
                rr, cc = np.meshgrid(np.arange(r_lo, r_hi + 1), np.arange(c_lo, c_hi + 1), indexing="ij")
                dx = self._node_x[cc] - position[0]
                dy = self._node_y[rr] - position[1]
                dz = self.surface[rr, cc] - position[2]
                kappa = self.material.blast_depth_attenuation
                inside = dx * dx + dy * dy + (kappa * dz) ** 2 < reach * reach
                self._activate((rr[inside] * g.size_x + cc[inside]).astype(np.int64))
        for i, body in enumerate(self.bodies):
            offset = self.body_pos[i] - position
            distance = float(np.linalg.norm(offset))
            if body.blast_exposure <= 0.0 or distance < 1e-6:
                continue
            j = blast.body_impulse(max(distance, body.radius), body.radius) * body.blast_exposure
            impulse = j * offset / distance
            impulses[i] += impulse
            if body.mode == "dynamic":
                self.body_vel[i] += impulse / body.mass
        self.blasts.append(active)
        return active

    # -------------------------------------------------------------- particles
    def _activate(self, nodes: np.ndarray) -> None:
        """Make the particles of these grid nodes free, creating them where needed."""
        if len(nodes) == 0:
            return
        nodes = np.unique(nodes)
        existing = self.node_particle[nodes]
        has = existing >= 0
        # Freeing a pinned particle keeps the neighbour list valid: pinned ones are in it.
        newly_freed = existing[has][~self.free[existing[has]]]
        if len(newly_freed):
            self.free[newly_freed] = True
            self._halo_needed = True
            self.rest_steps[newly_freed] = 0
        if not np.all(has):
            self._add_particles(nodes[~has], free=True)
            self._halo_needed = True

    def _add_particles(self, nodes: np.ndarray, free: bool) -> None:
        if len(nodes) == 0:
            return
        g = self.geometry
        rows = nodes // g.size_x
        cols = nodes % g.size_x
        start = len(self.pos)
        z = self.heights[rows, cols]
        xy = np.stack([self._node_x[cols], self._node_y[rows]], axis=1)
        self.pos = np.vstack([self.pos, np.column_stack([xy, z])])
        self.vel = np.vstack([self.vel, np.zeros((len(nodes), 3))])
        self.free = np.concatenate([self.free, np.full(len(nodes), free)])
        self.home = np.concatenate([self.home, nodes])
        self.home_xy = np.vstack([self.home_xy, xy])
        self.z_rest = np.concatenate([self.z_rest, z])
        self.mass = np.concatenate([self.mass, np.full(len(nodes), self.particle_mass)])
        self.rest_steps = np.concatenate([self.rest_steps, np.zeros(len(nodes), dtype=np.int64)])
        self.node_particle[nodes] = np.arange(start, start + len(nodes))
        self._neighbours_stale = True

    def _ring_nodes(self, nodes: np.ndarray) -> np.ndarray:
        """The 8-neighbourhood (and the nodes themselves) of these nodes, inside the grid."""
        g = self.geometry
        rows = nodes // g.size_x
        cols = nodes % g.size_x
        out = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r = rows + dr
                c = cols + dc
                ok = (r >= 0) & (r < g.size_y) & (c >= 0) & (c < g.size_x)
                out.append(r[ok] * g.size_x + c[ok])
        return np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=np.int64)

    def _ensure_halo(self) -> None:
        ring = self._ring_nodes(self.home[self.free])
        missing = ring[self.node_particle[ring] < 0]
        self._add_particles(missing, free=False)

    def _compact(self) -> None:
        """Drop pinned particles that no free particle bonds to."""
        ring = self._ring_nodes(self.home[self.free])
        keep = self.free.copy()
        keep[self.node_particle[ring]] = True
        if keep.all():
            return
        self.node_particle[self.home[~keep]] = -1
        for name in ("pos", "vel", "free", "home", "home_xy", "z_rest", "mass", "rest_steps"):
            setattr(self, name, getattr(self, name)[keep])
        self.node_particle[self.home] = np.arange(len(self.home))
        self._neighbours_stale = True

    def _rebuild_neighbours(self) -> None:
        t0 = time.perf_counter()
        g = self.geometry
        self.neighbours.build(self.home, self.node_particle, g.size_x, g.size_y)
        self._neighbours_stale = False
        self.timers.neighbours += time.perf_counter() - t0
        self.timers.neighbour_builds += 1

    # -------------------------------------------------------------- stepping
    def _substep_length(self, blast_on: bool, n_contacts: float) -> float:
        m = self.particle_mass
        stiffen = COMPRESSION_STIFFENING if blast_on else 1.0
        k_bond = 8.0 * self.material.bond_stiffness() * stiffen
        k_contact = self.contact_modulus * self.area if n_contacts else 0.0
        omega = math.sqrt((self.support_k + k_bond + k_contact) / m)
        limit = (RK4_LIMIT if blast_on else 2.0) * SAFETY / omega
        # Global damping is implicit in Euler steps; the neighbours' viscous damping is not.
        # In a blast patch every free particle is the blast's and feels its damping, not gamma.
        blast_only = blast_on and not self.bodies
        damping = 8.0 * self.bond_damping + (self.gamma if blast_on and not blast_only else 0.0)
        if blast_on:
            gamma_blast = min(self._blast_damping(b) for b in self.blasts)
            damping = max(damping, max(self._blast_damping(b) for b in self.blasts) + 8.0 * self.bond_damping)
            # Fastest soil flow under the capped load: (cap - 1) sigma A / gamma_blast.
            flow = (BLAST_LOAD_CAP - 1.0) * self.material.bearing_capacity * self.area / gamma_blast
            limit = min(limit, BLAST_CFL * self.geometry.resolution / flow)
        limit = min(limit, m / damping)
        for i in range(len(self.bodies)):
            r = self.body_radius[i]
            k_body = self.contact_modulus * math.pi * r * r * 0.25
            limit = min(limit, SAFETY * 2.0 / math.sqrt(k_body / self.body_mass[i]))
        return limit

    def _blast_damping(self, active: ActiveBlast) -> float:
        """Global damping (eq. 3) added while a blast acts: critical for the soil's approach to the
        yield surface (Blast.response_rate), so the crater settles without overshoot."""
        return 2.0 * BLAST_DAMPING_RATIO * self.particle_mass * active.blast.response_rate

    def _broad_phase(self) -> kernels.ContactSamples:
        """Free the particles under each body's swept box; the contact samples of its cells."""
        t0 = time.perf_counter()
        g = self.geometry
        nodes, samples = [], []
        for i in range(len(self.bodies)):
            travel = np.abs(self.body_vel[i]) * self.dt
            if not self.body_dynamic[i]:
                travel = np.abs(self._kin_target[i] - self.body_pos[i])
            margin = self.body_radius[i] + travel + 0.5 * g.resolution
            slack = max(ACTIVATION_SLACK * g.resolution, 2.0 * float(np.max(travel)))
            centre = self._activation_centre.get(i)
            if (centre is None
                    or np.max(np.abs(self.body_pos[i] - centre)) > 0.5 * slack - float(np.max(travel))):
                wide = self.bvh.query_cells(self.body_pos[i] - margin - slack, self.body_pos[i] + margin + slack,
                                            self.body_pos[i], float(np.max(margin)) + slack)
                self._activation_centre[i] = self.body_pos[i].copy()
                self._activation_nodes[i] = _cell_corners(wide, g)
                self._activate(self._activation_nodes[i])
            cells = self.bvh.query_cells(self.body_pos[i] - margin, self.body_pos[i] + margin,
                                         self.body_pos[i], float(np.max(margin)))
            if len(cells) == 0:
                continue
            # The wide box can miss nodes whose height was outside it; free them too.
            corners = _cell_corners(cells, g)
            if np.any(self.node_particle[corners] < 0) or not np.all(self.free[self.node_particle[corners]]):
                self._activate(corners)
            nodes.append(corners)
            samples.append(self._contact_samples(cells, corners, i))
        self.timers.bvh += time.perf_counter() - t0
        # Nodes under a body stay free while it is there: retiring them would only re-free them.
        if not nodes:
            self._held_nodes = np.zeros(0, dtype=np.int64)
            return _no_samples()
        self._held_nodes = np.unique(np.concatenate(nodes))
        return kernels.ContactSamples(*(np.concatenate(parts) for parts in zip(*samples)))

    def _contact_samples(self, cells: np.ndarray, corners: np.ndarray, body: int):
        """Contact samples for one body: its nodes, or where the body spans few columns (coarse
        grids), points inside its cells at a spacing of at most a third of its radius."""
        g = self.geometry
        res = g.resolution
        per_side = int(min(MAX_SAMPLES_PER_SIDE, max(1, math.ceil(3.0 * res / self.body_radius[body]))))
        k = self.contact_modulus * self.area / (per_side * per_side)
        capacity = CONTACT_LOAD_CAP * self.yield_force / (per_side * per_side)
        if per_side == 1:
            part = self.node_particle[corners]
            rows, cols = np.divmod(corners, g.size_x)
            xy = np.column_stack([self._node_x[cols], self._node_y[rows]])
            weight = np.zeros((len(corners), 4))
            weight[:, 0] = 1.0
            return (xy, np.repeat(part[:, None], 4, axis=1), weight, np.full(len(corners), k),
                    np.full(len(corners), capacity), np.full(len(corners), body, dtype=np.int64))
        rows, cols = np.divmod(cells, g.size_x - 1)
        n00 = rows * g.size_x + cols
        quad = self.node_particle[np.stack([n00, n00 + 1, n00 + g.size_x, n00 + g.size_x + 1], axis=1)]
        offset, weight = _cell_sample_pattern(per_side)
        n_sub = len(weight)
        corner = np.stack([self._node_x[cols], self._node_y[rows]], axis=1)
        xy = (corner[:, None, :] + res * offset[None, :, :]).reshape(-1, 2)
        n = len(xy)
        return (xy, np.repeat(quad, n_sub, axis=0), np.tile(weight, (len(cells), 1)),
                np.full(n, k), np.full(n, capacity), np.full(n, body, dtype=np.int64))

    def step(self) -> StepReport:
        t_start = time.perf_counter()
        n_bodies = len(self.bodies)
        impulses = np.zeros((n_bodies, 3))
        detonations = [self._detonate(p, m, impulses, d) for p, m, d in self._queued]
        self._queued.clear()
        patch_box = self._advance_patches()
        if not self.blast_patches:
            self.blasts = [b for b in self.blasts if b.ends_at > self.time]
        blast_on = bool(self.blasts) and not self.blast_patches
        teleported = self._teleport_fast_bodies()
        kin_start = self.body_pos.copy()
        kin_velocity = np.where(self.body_dynamic[:, None], 0.0, (self._kin_target - self.body_pos) / self.dt)
        self.timers.bookkeeping += time.perf_counter() - t_start

        samples = self._broad_phase()
        t0 = time.perf_counter()
        # Only newly freed particles can lack pinned neighbours.
        if self._halo_needed:
            self._ensure_halo()
            self._halo_needed = False
        self.timers.bookkeeping += time.perf_counter() - t0
        if self._neighbours_stale or not self.optimise:
            self._rebuild_neighbours()

        if blast_on:
            charge = np.array([b.position for b in self.blasts])
            p_total = np.array([b.blast.total_pressure_pa for b in self.blasts])
            r_epi = np.array([b.blast.epicentre_radius_m for b in self.blasts])
            gamma_blast = np.array([self._blast_damping(b) for b in self.blasts])
            blast_reach = np.array([BLAST_REACH * b.blast.yield_radius_m for b in self.blasts])
        else:
            charge = np.zeros((0, 3))
            p_total = r_epi = gamma_blast = blast_reach = np.zeros(0)
        p_cap = BLAST_LOAD_CAP * self.material.bearing_capacity
        h_max = self._substep_length(blast_on, len(samples.body))
        n_sub = min(max(1, int(math.ceil(self.dt / h_max))), MAX_SUBSTEPS)
        h = self.dt / n_sub
        acc_force = np.zeros((n_bodies, 3))
        acc_torque = np.zeros((n_bodies, 3))
        acc_patch = np.zeros((n_bodies, 4))
        touched = np.zeros(len(self.pos), dtype=np.bool_)
        touched[self.node_particle[self._held_nodes]] = True
        friction = self.material.friction
        damping_ratio = float(np.mean([b.contact_damping_ratio for b in self.bodies])) if self.bodies else 0.0
        mass_spring = self.material.bond_model == "mass_spring"
        bond_model = kernels.BOND_MASS_SPRING if mass_spring else kernels.BOND_LENNARD_JONES
        t0 = time.perf_counter()
        kernels.run_substeps(
            n_sub, h, blast_on, self.pos, self.vel, self.mass, self.free, self.home_xy,
            self.z_rest, self.neighbours.start, self.neighbours.index, GRAVITY, self.support_k,
            self.yield_force, self.gamma, self.bond_damping, self.e0_scale,
            self.material.lj_m, self.material.lj_n, bond_model, self.area,
            blast_on, charge, p_total, r_epi, self.material.blast_depth_attenuation,
            gamma_blast, blast_reach, p_cap, samples, self.body_pos, self.body_vel, self.body_quat,
            self.body_omega, self.body_radius, self.body_mass, self.body_inertia,
            self.body_dynamic, kin_start, kin_velocity, 0.0,
            damping_ratio, friction,
            0.05, acc_force, acc_torque, acc_patch, touched)
        self.timers.substeps += time.perf_counter() - t0
        self.time += self.dt
        self.timers.steps += 1
        self.timers.substep_count += n_sub

        t0 = time.perf_counter()
        self._guard_finite()
        changed = self._write_surface()
        retired_box = self._retire(touched, blast_on)
        # Dropping unused pinned particles forces a neighbour rebuild: do it now and then.
        if self.timers.steps % COMPACT_EVERY_STEPS == 0:
            self._compact()
        self.timers.write_back += time.perf_counter() - t0
        changed = union_box(union_box(changed, retired_box), patch_box)

        reports = self._body_reports(acc_force, acc_torque, acc_patch, impulses)
        return StepReport(self.time, n_sub, int(self.free.sum()), len(self.pos),
                          self.timers.neighbour_builds, reports, detonations, changed, teleported)

    # ---------------------------------------------------------- blast patches
    def _start_patch(self, active: ActiveBlast) -> None:
        """A patch for this charge, merged with an overlapping patch that is still blasting, so
        that their fields superpose."""
        charge = Charge(active.position, active.blast.tnt_mass_kg, active.ends_at, 0.5 * active.predicted_width)
        reach = PATCH_HALF_SIZE * active.blast.yield_radius_m
        g = self.geometry
        if not (g.origin_x - reach < charge.position[0] < g.origin_x + g.extent_x + reach
                and g.origin_y - reach < charge.position[1] < g.origin_y + g.extent_y + reach):
            return  # too far outside the terrain to touch it
        charges, carried, blasts = [charge], 0.0, [active]
        for patch in list(self.patches):
            if not patch.deposited and patch.overlaps(charge.position, reach):
                # The merged patch starts from the terrain as it is; the change the old one has
                # handed over stays, its crater volume is carried for the ejecta.
                charges = patch.charges + charges
                carried += patch.crater_volume()
                blasts = patch.active_blasts + blasts
                self.patches.remove(patch)
        patch = BlastPatch(g, self.surface, self.material, charges, self.time, self.dt,
                           self._explicit_particle_mass, self.optimise, carried)
        patch.active_blasts = blasts
        self.patches.append(patch)

    def _advance_patches(self):
        """Step every patch and add its change to the terrain; finished patches end."""
        changed = None
        for patch in list(self.patches):
            delta, box = patch.advance()
            if box is not None:
                self._add_patch_change(patch, delta, box)
                changed = union_box(changed, box)
            if patch.finished:
                self.last_crater_volumes = (patch.crater_volume_m3, patch.ejecta_volume_m3)
                self.patches.remove(patch)
                for active in patch.active_blasts:
                    if active in self.blasts:
                        self.blasts.remove(active)
        return changed

    def _add_patch_change(self, patch: BlastPatch, delta: np.ndarray, box) -> None:
        """Add a patch's height change over a terrain node box: heights, the visible surface and
        every particle there with its rest height, so bodies and ruts ride along."""
        row0, col0, row1, col1 = box
        pg = patch.geometry
        add_sampled(delta, pg.origin_x, pg.origin_y, pg.resolution, self._node_x[col0:col1 + 1],
                    self._node_y[row0:row1 + 1], self.heights[row0:row1 + 1, col0:col1 + 1],
                    self.surface[row0:row1 + 1, col0:col1 + 1])
        if len(self.home):
            r, c = np.divmod(self.home, self.geometry.size_x)
            inside = np.nonzero((r >= row0) & (r <= row1) & (c >= col0) & (c <= col1))[0]
            if len(inside):
                dz = np.empty(len(inside))
                sample_at(delta, pg.origin_x, pg.origin_y, pg.resolution, self._node_x[c[inside]],
                          self._node_y[r[inside]], dz)
                self.pos[inside, 2] += dz
                self.z_rest[inside] += dz
        self.bvh.mark_dirty_box(row0, col0, row1, col1)

    def _teleport_fast_bodies(self) -> list[str]:
        """Kinematic bodies whose next pose implies more than max_body_speed jump there: a
        stack that repositions a body is not driving it through the ground at that speed."""
        names = []
        for i, body in enumerate(self.bodies):
            if self.body_dynamic[i]:
                continue
            if np.linalg.norm(self._kin_target[i] - self.body_pos[i]) > self.max_body_speed * self.dt:
                self.body_pos[i] = self._kin_target[i]
                self.body_vel[i] = 0.0
                self._activation_centre.pop(i, None)
                names.append(body.name)
        return names

    def _mark_dirty(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Heights changed at these nodes. Only bodies query the BVH: without them (a blast
        patch) it is refitted whole when the first body arrives."""
        if self.bodies:
            self.bvh.mark_dirty_nodes(rows, cols)

    def _guard_finite(self) -> None:
        """Particles or bodies that went non-finite (never expected) go back to rest."""
        bad = ~(np.all(np.isfinite(self.pos), axis=1) & np.all(np.isfinite(self.vel), axis=1)
                & np.isfinite(self.z_rest))
        if np.any(bad):
            log.warning("reset %d non-finite particles to the grid", int(bad.sum()))
            rows, cols = np.divmod(self.home[bad], self.geometry.size_x)
            self.pos[bad, :2] = self.home_xy[bad]
            self.pos[bad, 2] = self.heights[rows, cols]
            self.z_rest[bad] = self.heights[rows, cols]
            self.vel[bad] = 0.0
        for i in range(len(self.bodies)):
            if not (np.all(np.isfinite(self.body_pos[i])) and np.all(np.isfinite(self.body_vel[i]))):
                log.warning("body %s went non-finite; placed back at its start", self.bodies[i].name)
                self.body_pos[i] = self.bodies[i].position
                self.body_vel[i] = 0.0
                self.body_omega[i] = 0.0

    def _write_surface(self):
        """Free particles' heights into the visible surface; mark the BVH leaves dirty."""
        if not np.any(self.free):
            return None
        nodes = self.home[self.free]
        rows, cols = np.divmod(nodes, self.geometry.size_x)
        z = self.pos[self.free, 2]
        old = self.surface[rows, cols]
        moved = old != z
        if not np.any(moved):
            return None
        self.surface[rows[moved], cols[moved]] = z[moved]
        self._mark_dirty(rows[moved], cols[moved])
        return (int(rows[moved].min()), int(cols[moved].min()), int(rows[moved].max()), int(cols[moved].max()))

    def _retire(self, touched: np.ndarray, blast_on: bool):
        """Particles at rest for RETIRE_AFTER_STEPS steps return their height to the grid."""
        if not np.any(self.free):
            return None
        speed = np.linalg.norm(self.vel, axis=1)
        resting = self.free & (speed < self.rest_speed) & ~touched
        if blast_on:
            resting[:] = False
        self.rest_steps = np.where(resting, self.rest_steps + 1, 0)
        retire = self.free & (self.rest_steps >= RETIRE_AFTER_STEPS)
        if not np.any(retire):
            return None
        rows, cols = np.divmod(self.home[retire], self.geometry.size_x)
        self.heights[rows, cols] = self.pos[retire, 2]
        self.surface[rows, cols] = self.pos[retire, 2]
        # A retired particle stays where it settled (also sideways): moving it home would kick
        # the free neighbours still bonded to it.
        self.z_rest[retire] = self.pos[retire, 2]
        self.vel[retire] = 0.0
        self.free[retire] = False
        self.rest_steps[retire] = 0
        self._mark_dirty(rows, cols)
        return (int(rows.min()), int(cols.min()), int(rows.max()), int(cols.max()))

    def _body_reports(self, acc_force, acc_torque, acc_patch, impulses) -> list[BodyReport]:
        reports = []
        for i, body in enumerate(self.bodies):
            force = acc_force[i] / self.dt
            torque = acc_torque[i] / self.dt
            weight = acc_patch[i, 3]
            in_contact = weight > 0.0
            point = acc_patch[i, :3] / weight if in_contact else self.body_pos[i] - [0.0, 0.0, body.radius]
            lowest = self.body_pos[i, 2] - body.radius
            ground = bilinear_heights(self.geometry, self.heights, self.body_pos[i, :1], self.body_pos[i, 1:2])[0][0]
            sinkage = max(float(ground - lowest), 0.0) if np.isfinite(ground) and in_contact else 0.0
            reports.append(BodyReport(body.name, self.body_pos[i].copy(), self.body_vel[i].copy(),
                                      self.body_quat[i].copy(), self.body_omega[i].copy(), force,
                                      torque, np.asarray(point, dtype=np.float64), sinkage,
                                      bool(in_contact), impulses[i].copy()))
        return reports

    # --------------------------------------------------------------- queries
    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        return bilinear_heights(self.geometry, self.surface, x, y)


@functools.lru_cache(maxsize=None)
def _cell_sample_pattern(per_side: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample offsets inside a cell (fractions of the spacing) and their bilinear weights on the
    cell's corners (r, c), (r, c+1), (r+1, c), (r+1, c+1)."""
    t = (np.arange(per_side) + 0.5) / per_side
    ty, tx = (a.ravel() for a in np.meshgrid(t, t, indexing="ij"))
    weight = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], axis=1)
    return np.stack([tx, ty], axis=1), weight


def _no_samples() -> kernels.ContactSamples:
    return kernels.ContactSamples(np.zeros((0, 2)), np.zeros((0, 4), dtype=np.int64), np.zeros((0, 4)),
                                  np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))


def _cell_corners(cells: np.ndarray, g: GridGeometry) -> np.ndarray:
    r = cells // (g.size_x - 1)
    c = cells % (g.size_x - 1)
    n00 = r * g.size_x + c
    return np.unique(np.concatenate([n00, n00 + 1, n00 + g.size_x, n00 + g.size_x + 1]))

