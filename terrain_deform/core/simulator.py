"""TerrainSimulator: owns the height grid, the surface particles, the bodies and the blasts.

One call of step() advances the world by dt (default 1/60 s) in six timed stages:
  1. activation: detonate queued charges (kick exposed bodies, start or join a blast patch, a
     simulator of its own at the crater's level of detail, craters.py); step every patch and add
     its height change to the terrain; kinematic bodies that jumped are teleported;
  2. broad_phase: query the BVH with each body's swept box, free the particles under it and
     collect the contact samples (soil columns) under it (broad_phase.py, activation.py);
  3. neighbours: keep a ring of pinned particles around the free ones (the static terrain they
     bond to) and give new particles their bonds (the grid stencil, neighbors.py);
  4. substeps: inside compiled code (kernels.run_substeps);
  5. write_back: the free particles' heights into the surface the BVH and the node read;
  6. retirement: particles that have come to rest return their heights to the grid; pinned
     particles no free one bonds to are dropped now and then.
The constants are a frozen Model (model.py), the time-varying arrays grouped in state.py.
Nothing here imports ROS; the node converts messages to and from these calls.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels
from .activation import activate_nodes, add_halo, compact
from .bodies import BodyReport, BodyState, RigidBody, unit_quaternion, wheel_terms
from .broad_phase import all_free, cell_corners, cell_sample_pattern, cell_samples, node_samples, particles_of
from .bulldozing import push_aside, slump
from .bvh import TerrainBVH
from .contact_law import LAW_GAP, contact_law_from_columns
from .craters import PATCH_HALF_SIZE, BlastPatch, Charge, add_sampled, relax_slopes
from .edits import EditError, EditResult, TerrainEdit, check_edit, edited_heights, footprint
from .explosion import Blast
from .grid import GridGeometry, bilinear_heights, flat_surface, union_box
from .materials import Material
from .model import BLAST_LOAD_CAP, build_model
from .neighbors import BondList
from .shapes import SHAPES, lowest_point, rotation, world_half_extents
from .state import (
    HEIGHT_DTYPE,
    MODE_KINEMATIC,
    MODES,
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
    no_samples,
    read_box,
    set_at_nodes,
    step_loads,
)
from .write_back import reset_non_finite, retire, write_surface

log = logging.getLogger(__name__)

SAFETY = 0.5  # fraction of the explicit stability limit a substep may use
RK4_LIMIT = 2.785  # RK4 stability bound on the negative real axis, times 1/omega
COMPRESSION_STIFFENING = 5.9  # Phi''(0.8 r0) / Phi''(r0) for (m, n) = (2, 4)
REST_SPEED_RATIO = 0.25  # particle at rest below this many grid spacings per second
RETIRE_AFTER_STEPS = 4  # steps at rest before a particle returns to the grid
COMPACT_EVERY_STEPS = 10
BERM_PERIOD_STEPS = 5  # berms are updated every this many steps (COMPACT_EVERY_STEPS is a multiple)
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
# A milligram of TNT: smaller charges are below the model's range (a denormal mass makes eq. 12's
# pressure 0 and eq. 13's epicentre radius a division by zero).
MIN_TNT_MASS_KG = 1e-6
BLAST_DAMPING_RATIO = 1.0  # critical for the soil's approach to the yield surface: no overshoot
BLAST_CFL = 0.25  # a blast substep moves a particle at most this many grid spacings
MAX_BERM_SWEEPS = 64  # most cells displaced soil travels from the column it left
BERM_MARGIN_CELLS = 4  # ... beyond the widest contact patch
SLUMP_SWEEPS = 4  # relaxation sweeps of the berms a step (they settle over a few steps)
STAGES = ("activation", "broad_phase", "neighbours", "substeps", "write_back", "retirement")


@dataclass(eq=False)  # one blast is itself only: its fields hold arrays
class ActiveBlast:
    blast: Blast
    position: np.ndarray
    ends_at: float
    predicted_width: float
    predicted_depth: float


class _StageClock:
    """Context manager adding the time spent inside it to one stage's total."""

    __slots__ = ("times", "name", "t0")

    def __init__(self, times: StageTimes, name: str):
        self.times = times
        self.name = name
        self.t0 = 0.0

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        self.times.seconds[self.name] += time.perf_counter() - self.t0


class StageTimes:
    """Seconds spent per stage and counters, accumulated since construction or reset()."""

    def __init__(self):
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.clocks = {name: _StageClock(self, name) for name in STAGES}
        self.steps = 0
        self.substep_count = 0
        self.neighbour_builds = 0

    def reset(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.steps = self.substep_count = self.neighbour_builds = 0

    def stage(self, name: str) -> _StageClock:
        return self.clocks[name]

    def as_dict(self) -> dict:
        return {**self.seconds, "steps": self.steps, "substep_count": self.substep_count,
                "neighbour_builds": self.neighbour_builds}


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
    loaded_box: tuple | None = None  # nodes bodies pressed on this step (contact_pressure changed)
    teleported: list[str] = field(default_factory=list)  # kinematic bodies moved without a sweep


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


def _box(box: np.ndarray):
    return None if box[0] < 0 else (int(box[0]), int(box[1]), int(box[2]), int(box[3]))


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
        self.model = build_model(geometry, material, particle_mass)
        self.rest_speed = REST_SPEED_RATIO * geometry.resolution
        self.bodies: list[RigidBody] = []
        self._body_index: dict[str, int] = {}
        self._initial = self._checked_heights(flat_surface(geometry) if heights is None else heights)
        self.timers = StageTimes()
        self.reset()

    def _checked_heights(self, heights) -> np.ndarray:
        g = self.geometry
        heights = np.asarray(heights)
        if heights.shape != (g.size_y, g.size_x) or not np.all(np.isfinite(heights)):
            raise ValueError("heights must be a finite (size_y, size_x) array")
        return np.array(heights, dtype=HEIGHT_DTYPE)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial surface, no particles, bodies at their initial states."""
        g = self.geometry
        self.time = 0.0
        self._heights = self._initial.copy()  # static terrain (grid + written-back)
        self._surface = self._heights.copy()  # what is seen: static + free particles
        self._node_x, self._node_y = g.node_xy()
        self.store = ParticleStore()
        self.nodes = NodeIndexMap(g.size_x, g.size_y)
        self.disturbance = TileMap(g.size_x, g.size_y, np.float32, 0.0)  # blasts' change of the surface
        self.pressure = TileMap(g.size_x, g.size_y, np.float32, 0.0)  # last contact pressure a body put on a node
        self.neighbours = BondList()
        self._halo_needed = False
        self.bvh = TerrainBVH(g, self._surface, lazy=self.optimise)
        self._activation_centre: dict[int, np.ndarray] = {}
        self.blasts: list[ActiveBlast] = []
        self._queued: list[tuple[np.ndarray, float, float | None]] = []
        self.patches: list[BlastPatch] = []
        # (crater, ejecta) volume in m^3 of the last blast patch that ended.
        self.last_crater_volumes: tuple[float, float] = (0.0, 0.0)
        self._held = np.zeros(0, dtype=np.int64)
        self._berm_mark = np.zeros(0)  # rest heights at the last berm update, per particle
        self._berm_pressed = np.zeros(0, dtype=np.bool_)  # pressed by a body since then
        self._kin_target = np.array([b.position for b in self.bodies], dtype=np.float64).reshape(-1, 3)
        self._body_arrays()
        self.timers.reset()

    def _body_arrays(self) -> None:
        """Body state from each body's initial state, and the per-body constants."""
        b = self.bodies
        n = len(b)
        material = self.material
        self.body_arrays = Bodies(
            pos=np.array([x.position for x in b], dtype=np.float64).reshape(n, 3),
            vel=np.array([x.velocity for x in b], dtype=np.float64).reshape(n, 3),
            quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            omega=np.zeros((n, 3)),
            path_start=np.zeros((n, 3)),
            path_velocity=np.zeros((n, 3)),
            shape=np.array([SHAPES[x.shape] for x in b], dtype=np.int64),
            dims=np.array([x.dimensions for x in b], dtype=np.float64).reshape(n, 3),
            bound=np.array([x.radius if x.shape != "cylinder" else math.hypot(x.radius, 0.5 * x.width)
                            for x in b], dtype=np.float64),
            mass=np.array([x.mass for x in b], dtype=np.float64),
            inertia=np.array([x.principal_inertia for x in b], dtype=np.float64).reshape(n, 3),
            mode=np.array([MODES[x.mode] for x in b], dtype=np.int64),
            damping_ratio=np.array([x.contact_damping_ratio for x in b], dtype=np.float64),
            friction=np.array([material.friction if x.friction is None else x.friction for x in b], dtype=np.float64),
            bekker_k=np.array([material.bekker_modulus(x.footprint[0]) if material.hardens else 0.0 for x in b],
                              dtype=np.float64))

    @property
    def particles(self) -> Particles:
        """The live particle arrays (views: they change as the simulator steps)."""
        return self.store.live

    @property
    def body_positions(self) -> np.ndarray:
        """(bodies, 3) positions, read-only (body_state(name) for one body's full state)."""
        return _read_only(self.body_arrays.pos)

    @property
    def surface(self) -> np.ndarray:
        """Visible heights (static terrain and free particles), read-only, float32 (rows, cols)."""
        return _read_only(self._surface)

    @property
    def heights(self) -> np.ndarray:
        """Static terrain heights (what free particles rest on when retired), read-only."""
        return _read_only(self._heights)

    @property
    def initial_heights(self) -> np.ndarray:
        return _read_only(self._initial)

    @property
    def charges_pending(self) -> int:
        """Charges accepted and not detonated yet (they go off at the next step)."""
        return len(self._queued)

    @property
    def settled(self) -> bool:
        """Nothing in motion: no charge pending, no blast or patch running, no particle free."""
        return not (self._queued or self.blasts or self.patches or np.any(self.store.live.free))

    @property
    def memory_bytes(self) -> int:
        """Bytes the terrain holds: height grids, node index, BVH and particles."""
        grids = self._heights.nbytes + self._surface.nbytes + self._initial.nbytes
        maps = self.nodes.nbytes + self.disturbance.nbytes + self.pressure.nbytes
        return grids + maps + self.bvh.nbytes + sum(a.nbytes for a in self.store.buffer)

    def replace_terrain(self, heights: np.ndarray) -> None:
        """Make heights the initial surface and reset onto it (bodies to their initial states)."""
        self._initial = self._checked_heights(heights)
        self.reset()

    def add_to_terrain(self, delta: np.ndarray) -> None:
        """Add a height change everywhere (no particle may be free)."""
        self._heights += delta.astype(HEIGHT_DTYPE)
        self._surface[:] = self._heights
        self.bvh.mark_all_dirty()

    def relax_terrain(self, tan_limit: float, sweeps: int, tolerance: float) -> float:
        """Slump slopes steeper than tan_limit (craters.relax_slopes; no particle may be free).
        Returns the largest excess left (m)."""
        worst = relax_slopes(self._heights, self.geometry.resolution, tan_limit, sweeps, tolerance)
        self._surface[:] = self._heights
        self.bvh.mark_all_dirty()
        return worst

    def add_body(self, body: RigidBody) -> int:
        if body.name in self._body_index:
            raise ValueError(f"body {body.name!r} already exists")
        if not self.bodies:
            self.bvh.mark_all_dirty()  # heights changed unmarked while no body needed the tree
        old = self.body_arrays
        self.bodies.append(body)
        self._body_index[body.name] = len(self.bodies) - 1
        self._body_arrays()
        n = len(old.pos)
        for live, kept in zip(self.body_arrays[:4], old[:4]):  # pos, vel, quat, omega go on
            live[:n] = kept
        self._kin_target = np.vstack([self._kin_target, np.asarray(body.position, dtype=np.float64)])
        return len(self.bodies) - 1

    def body_index(self, name: str) -> int:
        if name not in self._body_index:
            raise KeyError(f"unknown body {name!r}")
        return self._body_index[name]

    def body_state(self, name: str) -> BodyState:
        """A copy of the body's pose and velocities."""
        i = self.body_index(name)
        b = self.body_arrays
        return BodyState(b.pos[i].copy(), b.vel[i].copy(), b.quat[i].copy(), b.omega[i].copy())

    def set_body_pose(self, name: str, position, orientation=None, angular_velocity=None) -> None:
        """Target pose of a kinematic body at the end of the next step; its angular velocity
        (rad/s, terrain frame: a wheel's spin, which sets its slip) when given."""
        i = self.body_index(name)
        if self.bodies[i].mode != "kinematic":
            raise ValueError(f"body {name!r} is {self.bodies[i].mode}; its pose is integrated, not set")
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("position must be three finite numbers")
        w = None
        if angular_velocity is not None:
            w = np.asarray(angular_velocity, dtype=np.float64)
            if w.shape != (3,) or not np.all(np.isfinite(w)):
                raise ValueError("angular velocity must be three finite numbers")
        quat = unit_quaternion(orientation) if orientation is not None else None
        self._kin_target[i] = p
        if quat is not None:
            self.body_arrays.quat[i] = quat
        if w is not None:
            self.body_arrays.omega[i] = w

    def place_body(self, name: str, position, velocity=(0.0, 0.0, 0.0), angular_velocity=None) -> None:
        """Teleport a body (either mode) and set its velocity (and angular velocity, rad/s)."""
        i = self.body_index(name)
        p = np.asarray(position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        if p.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise ValueError("position and velocity must be three finite numbers each")
        if angular_velocity is not None:
            w = np.asarray(angular_velocity, dtype=np.float64)
            if w.shape != (3,) or not np.all(np.isfinite(w)):
                raise ValueError("angular velocity must be three finite numbers")
            self.body_arrays.omega[i] = w
        self.body_arrays.pos[i] = p
        self.body_arrays.vel[i] = v
        self._kin_target[i] = p

    # ------------------------------------------------------------- explosions
    def blast_for(self, tnt_mass_kg: float) -> Blast:
        return Blast(float(tnt_mass_kg), self.material.for_blast())

    def predict_crater(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Quasi-static (width, depth) the model predicts for a charge at this position."""
        p = np.asarray(position, dtype=np.float64)
        ground = float(bilinear_heights(self.geometry, self._surface, p[:1], p[1:2])[0][0])
        if not np.isfinite(ground):
            return 0.0, 0.0
        return self.blast_for(tnt_mass_kg).predicted_crater(p[2] - ground)

    def explode(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Queue a charge to detonate at the start of the next step; returns predicted (W, D)."""
        p = np.asarray(position, dtype=np.float64)
        m = float(tnt_mass_kg)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("charge position must be three finite numbers")
        if not (np.isfinite(m) and m >= MIN_TNT_MASS_KG):
            raise ValueError(f"tnt_mass_kg must be finite and at least {MIN_TNT_MASS_KG:g} kg")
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
                dz = self._surface[rr, cc] - position[2]
                kappa = self.material.blast_depth_attenuation
                inside = dx * dx + dy * dy + (kappa * dz) ** 2 < reach * reach
                self.free_nodes((rr[inside] * g.size_x + cc[inside]).astype(np.int64))
        bodies = self.body_arrays
        for i, body in enumerate(self.bodies):
            offset = bodies.pos[i] - position
            distance = float(np.linalg.norm(offset))
            if body.blast_exposure <= 0.0 or distance < 1e-6:
                continue
            j = blast.body_impulse(max(distance, body.radius), body.radius) * body.blast_exposure
            impulse = j * offset / distance
            impulses[i] += impulse
            if body.mode == "dynamic":
                bodies.vel[i] += impulse / body.mass
        self.blasts.append(active)
        return active

    # -------------------------------------------------------------- particles
    def free_nodes(self, nodes: np.ndarray) -> None:
        """Make the particles of these grid nodes (flat indices) free, creating them where needed."""
        nodes = np.asarray(nodes, dtype=np.int64)
        if len(nodes) == 0:
            return
        self.store.reserve(len(nodes))
        self.nodes.ensure_tiles(nodes)
        count, created, freed = activate_nodes(self.nodes.index, self.store.buffer, self.store.count, nodes,
                                               self._heights, self._undisturbed(), self._node_x, self._node_y,
                                               self.model.particle_mass)
        self.store.set_count(count)
        # New particles get their bonds at the next step; freed pinned ones already have theirs.
        self._halo_needed |= created or freed

    def _ensure_halo(self) -> None:
        store = self.store
        free_homes = store.live.home[store.live.free]
        self.nodes.ensure_tiles(free_homes, ring=True)
        while True:
            count, complete = add_halo(self.nodes.index, store.buffer, store.count, self._heights,
                                       self._undisturbed(), self._node_x, self._node_y, self.model.particle_mass)
            store.set_count(count)
            if complete:
                break
            store.reserve(store.capacity)

    def _compact(self) -> None:
        """Drop pinned particles that no free particle bonds to."""
        count = compact(self.nodes.index, self.store.buffer, self.store.count)
        if count != self.store.count:
            self.store.set_count(count)
            self.neighbours.invalidate()

    def _undisturbed(self) -> UndisturbedSurface:
        return UndisturbedSurface(self._initial, self.disturbance.index)

    def rebuild_bonds(self, full: bool = True) -> None:
        """Bonds of the current particle set: all of them, or (full=False, what the step does)
        only those of particles added since the last call."""
        if self.neighbours.update(self.store.live.home, self.nodes.index, full):
            self.timers.neighbour_builds += 1

    # -------------------------------------------------------------- stepping
    def step(self) -> StepReport:
        clock = self.timers.stage
        n_bodies = len(self.bodies)
        bodies = self.body_arrays
        with clock("activation"):
            impulses = np.zeros((n_bodies, 3))
            # Taken off the queue first: a charge that fails to detonate must not fail every step.
            queued, self._queued = self._queued, []
            detonations = [self._detonate(p, m, impulses, d) for p, m, d in queued]
            patch_box = self._advance_patches()
            if not self.blast_patches:
                self.blasts = [b for b in self.blasts if b.ends_at > self.time]
            blast_on = bool(self.blasts) and not self.blast_patches
            teleported = self._teleport_fast_bodies()
            bodies.path_start[:] = bodies.pos
            kinematic = (bodies.mode == MODE_KINEMATIC)[:, None]
            bodies.path_velocity[:] = np.where(kinematic, (self._kin_target - bodies.pos) / self.dt, 0.0)
        with clock("broad_phase"):
            samples = self._broad_phase()
        with clock("neighbours"):
            # Only newly freed particles can lack pinned neighbours.
            if self._halo_needed:
                self._ensure_halo()
                self._halo_needed = False
            self.rebuild_bonds(full=not self.optimise)
        with clock("substeps"):
            blast = self._blast_field() if blast_on else NO_BLAST
            h_max = self._substep_length(blast_on, len(samples.body))
            n_sub = min(max(1, int(math.ceil(self.dt / h_max))), MAX_SUBSTEPS)
            particles = self.store.live
            totals = step_loads(n_bodies, len(particles.pos))
            if len(particles.pos) or n_bodies:  # an idle terrain skips even the call
                kernels.run_substeps(n_sub, self.dt / n_sub, self.model, particles, self.neighbours.bonds, blast,
                                     samples, bodies, totals)
            self._note_pressed(totals.touched)  # the columns a body pressed on
            loaded_box = self._note_pressure(particles, totals.push)
            totals.touched[self._held] = True  # and those it holds free (not retired under it)
        self.time += self.dt
        self.timers.steps += 1
        self.timers.substep_count += n_sub
        mark = bool(self.bodies)  # only bodies query the BVH: a patch refits it whole when one comes
        size_x = self.geometry.size_x
        with clock("write_back"):
            if n_bodies and not blast_on and self.timers.steps % BERM_PERIOD_STEPS == 0:
                self._push_aside(particles)
            self._guard_finite()
            changed = _box(write_surface(particles, self._surface, self.bvh.dirty, mark, size_x))
        with clock("retirement"):
            retired = _box(retire(particles, totals.touched, blast_on, self.rest_speed, RETIRE_AFTER_STEPS,
                                  self._heights, self._surface, self.bvh.dirty, mark, size_x))
            # Dropping unused pinned particles forces a neighbour rebuild: do it now and then, on a
            # berm update's step (it reorders the particles the berm marks follow).
            if self.timers.steps % COMPACT_EVERY_STEPS == 0:
                self._compact()
                self._berm_mark = self.store.live.z_rest.copy()
                self._berm_pressed = np.zeros(self.store.count, dtype=np.bool_)
        changed = union_box(union_box(changed, retired), patch_box)
        reports = self._body_reports(totals, impulses)
        free = self.store.live.free
        return StepReport(self.time, n_sub, int(np.count_nonzero(free)), len(free),
                          self.timers.neighbour_builds, reports, detonations, changed, loaded_box, teleported)

    def _note_pressure(self, particles: Particles, push: np.ndarray):
        """Keep the mean pressure of this step on every node a body pressed (the sinkage_load
        layer); returns the box of those nodes."""
        loaded = np.nonzero(push > 0.0)[0]
        if len(loaded) == 0:
            return None
        nodes = particles.home[loaded]
        self.pressure.ensure_tiles(nodes)
        set_at_nodes(self.pressure.index, nodes, push[loaded] / (self.dt * self.model.area))
        rows, cols = np.divmod(nodes, self.geometry.size_x)
        return int(rows.min()), int(cols.min()), int(rows.max()), int(cols.max())

    def contact_pressure(self, box=None) -> np.ndarray:
        """Last contact pressure bodies put on each node of the (row0, col0, row1, col1) box
        (default: the whole grid), Pa, float32 (rows, cols); 0 where no body has pressed."""
        g = self.geometry
        r0, c0, r1, c1 = box if box is not None else (0, 0, g.size_y - 1, g.size_x - 1)
        out = np.empty((r1 - r0 + 1, c1 - c0 + 1), dtype=np.float32)
        read_box(self.pressure.index, r0, c0, out)
        return out

    def _note_pressed(self, pressed: np.ndarray) -> None:
        """Mark the columns bodies pressed since the last berm update, and give particles created
        since then their rest height as it was (they have lost nothing yet)."""
        n = len(pressed)
        if len(self._berm_mark) < n:
            # A new particle started at its column's static height (and may have yielded since).
            rows, cols = np.divmod(self.store.live.home[len(self._berm_mark):n], self.geometry.size_x)
            self._berm_mark = np.concatenate([self._berm_mark, self._heights[rows, cols].astype(np.float64)])
            self._berm_pressed = np.concatenate([self._berm_pressed, np.zeros(n - len(self._berm_pressed), bool)])
        self._berm_pressed[:n] |= pressed

    def _push_aside(self, particles: Particles) -> None:
        """Berms, every BERM_PERIOD_STEPS steps: the uncompacted share of what the columns under
        bodies lost since the last time (bulldozing.py), pushed beside the body nearest to each
        column, relaxed towards the angle of repose. Compaction, which reorders the particles,
        runs only on these steps, after it."""
        z_rest_before, pressed = self._berm_mark, self._berm_pressed
        self._berm_mark = particles.z_rest.copy()
        self._berm_pressed = np.zeros(len(particles.z_rest), dtype=np.bool_)
        share = 1.0 - self.material.compaction_fraction
        if share <= 0.0 or not np.any(pressed):
            return
        b = self.body_arrays
        under = np.nonzero(pressed)[0]
        offsets = particles.home_xy[under, None, :] - b.pos[None, :, :2]
        nearest = np.argmin(np.einsum("tbk,tbk->tb", offsets, offsets), axis=1)
        velocity = b.vel[nearest, :2]
        speed = np.linalg.norm(velocity, axis=1)
        heading = np.zeros((len(particles.pos), 2))
        moving = speed > 1e-3
        heading[under[moving]] = velocity[moving] / speed[moving, None]
        offset = offsets[np.arange(len(under)), nearest]
        distance = np.linalg.norm(offset, axis=1)
        outward = np.zeros((len(particles.pos), 2))
        off_centre = distance > 1e-9
        outward[under[off_centre]] = offset[off_centre] / distance[off_centre, None]
        step = math.tan(math.radians(self.material.angle_of_repose_deg)) * self.geometry.resolution
        # Displaced soil travels out of the contact patch and a little beyond, not across the map.
        sweeps = int(min(MAX_BERM_SWEEPS, float(distance.max()) / self.geometry.resolution + BERM_MARGIN_CELLS))
        push_aside(particles, self.neighbours.bonds, z_rest_before, pressed, heading, outward, share, step, sweeps)
        slump(particles, self.neighbours.bonds, pressed, step, SLUMP_SWEEPS)
        self._berm_mark[:] = particles.z_rest

    def _blast_field(self) -> BlastField:
        b = self.blasts
        return BlastField(np.array([x.position for x in b]), np.array([x.blast.total_pressure_pa for x in b]),
                          np.array([x.blast.epicentre_radius_m for x in b]),
                          np.array([self._blast_damping(x) for x in b]),
                          np.array([BLAST_REACH * x.blast.yield_radius_m for x in b]))

    def _substep_length(self, blast_on: bool, n_contacts: float) -> float:
        model = self.model
        m = model.particle_mass
        stiffen = COMPRESSION_STIFFENING if blast_on else 1.0
        k_bond = 8.0 * self.material.bond_stiffness() * stiffen
        k_contact = model.contact_modulus * model.area if n_contacts else 0.0
        omega = math.sqrt((model.support_k + k_bond + k_contact) / m)
        limit = (RK4_LIMIT if blast_on else 2.0) * SAFETY / omega
        # Global damping is implicit in Euler steps; the neighbours' viscous damping is not.
        # In a blast patch every free particle is the blast's and feels its damping, not gamma.
        blast_only = blast_on and not self.bodies
        damping = 8.0 * model.bond_damping + (model.gamma if blast_on and not blast_only else 0.0)
        if blast_on:
            gamma_blast = min(self._blast_damping(b) for b in self.blasts)
            damping = max(damping, max(self._blast_damping(b) for b in self.blasts) + 8.0 * model.bond_damping)
            # Fastest soil flow under the capped load: (cap - 1) sigma A / gamma_blast.
            flow = (BLAST_LOAD_CAP - 1.0) * self.material.bearing_capacity * model.area / gamma_blast
            limit = min(limit, BLAST_CFL * self.geometry.resolution / flow)
        limit = min(limit, m / damping)
        for body in self.bodies:
            # Contact stiffness of a quarter of the largest area the body presses with.
            k_body = model.contact_modulus * body.footprint[1] * 0.25
            limit = min(limit, SAFETY * 2.0 / math.sqrt(k_body / body.mass))
        return limit

    def _blast_damping(self, active: ActiveBlast) -> float:
        """Global damping (eq. 3) added while a blast acts: critical for the soil's approach to the
        yield surface (Blast.response_rate), so the crater settles without overshoot."""
        return 2.0 * BLAST_DAMPING_RATIO * self.model.particle_mass * active.blast.response_rate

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
        patch = BlastPatch(g, self._surface, self.material, charges, self.time, self.dt,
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
        """Add a patch's height change over a terrain node box (_shift_terrain)."""
        row0, col0, row1, col1 = box
        pg = patch.geometry
        rows, cols = slice(row0, row1 + 1), slice(col0, col1 + 1)
        change = np.zeros((row1 - row0 + 1, col1 - col0 + 1))
        add_sampled(delta, pg.origin_x, pg.origin_y, pg.resolution, self._node_x[cols], self._node_y[rows],
                    change, np.zeros_like(change))
        self._shift_terrain(box, change)

    def _shift_terrain(self, box, change: np.ndarray, new_ground: bool = False) -> None:
        """Add a height change (rows, cols, m) over a node box: heights, the visible surface, the
        undisturbed surface and every particle there with its rest height, so bodies and ruts
        ride along. With new_ground (an edit: dug down to soil no body has loaded, or fresh
        deposit) the changed columns also forget hardening and shear."""
        row0, col0, row1, col1 = box
        rows, cols = slice(row0, row1 + 1), slice(col0, col1 + 1)
        before = self._heights[rows, cols].copy()
        self._heights[rows, cols] = self._heights[rows, cols] + change  # summed in float64, stored float32
        self._surface[rows, cols] = self._surface[rows, cols] + change
        self.disturbance.ensure_box(row0, col0, row1, col1)
        add_to_box(self.disturbance.index, row0, col0, self._heights[rows, cols] - before)
        p = self.store.live
        if len(p.home):
            r, c = np.divmod(p.home, self.geometry.size_x)
            inside = np.nonzero((r >= row0) & (r <= row1) & (c >= col0) & (c <= col1))[0]
            if len(inside):
                dz = change[r[inside] - row0, c[inside] - col0]
                p.pos[inside, 2] += dz
                p.z_rest[inside] += dz
                p.z_virgin[inside] += dz
                if len(self._berm_mark) == len(p.z_rest):  # a dig is not a column's plastic drop
                    self._berm_mark[inside] += dz
                if new_ground:
                    renewed = inside[dz != 0.0]
                    p.bekker_k[renewed] = 0.0
                    p.shear[renewed] = 0.0
        self.bvh.mark_dirty_box(row0, col0, row1, col1)

    # ----------------------------------------------------------------- edits
    def modify(self, edit: TerrainEdit) -> EditResult:
        """Apply a terrain edit (core.edits) between steps; raises EditError when it is refused
        (nothing changed then). Bodies stand where they are and meet the new ground next step."""
        check_edit(edit, self.geometry)
        if self.patches or self._queued or self.blasts:
            raise EditError("busy", "a blast is in progress: edit once it has settled")
        fp = footprint(edit, self.geometry)
        row0, col0, row1, col1 = fp.box
        current = self._surface[row0:row1 + 1, col0:col1 + 1]
        change = edited_heights(current, fp.covered, fp.amount, edit.operation) - current
        changed = np.nonzero(np.abs(change) > 0.0)
        area = self.geometry.resolution * self.geometry.resolution
        result = EditResult(None, float(np.sum(np.maximum(-change, 0.0)) * area),
                            float(np.sum(np.maximum(change, 0.0)) * area), int(np.count_nonzero(fp.covered)))
        if len(changed[0]) == 0:
            return result
        self._shift_terrain(fp.box, change, new_ground=True)
        box = (row0 + int(changed[0].min()), col0 + int(changed[1].min()),
               row0 + int(changed[0].max()), col0 + int(changed[1].max()))
        return EditResult(box, result.removed_m3, result.added_m3, result.nodes)

    def _teleport_fast_bodies(self) -> list[str]:
        """Kinematic bodies whose next pose implies more than max_body_speed jump there: a
        stack that repositions a body is not driving it through the ground at that speed."""
        names = []
        b = self.body_arrays
        for i, body in enumerate(self.bodies):
            if b.mode[i] != MODE_KINEMATIC:
                continue
            if np.linalg.norm(self._kin_target[i] - b.pos[i]) > self.max_body_speed * self.dt:
                b.pos[i] = self._kin_target[i]
                b.vel[i] = 0.0
                self._activation_centre.pop(i, None)
                names.append(body.name)
        return names

    def _guard_finite(self) -> None:
        """Particles or bodies that went non-finite (never expected) go back to rest."""
        reset = reset_non_finite(self.store.live, self._heights, self.geometry.size_x)
        if reset:
            log.warning("reset %d non-finite particles to the grid", reset)
        b = self.body_arrays
        for i in range(len(self.bodies)):
            if not (np.all(np.isfinite(b.pos[i])) and np.all(np.isfinite(b.vel[i]))):
                log.warning("body %s went non-finite; placed back at its start", self.bodies[i].name)
                b.pos[i] = self.bodies[i].position
                b.vel[i] = 0.0
                b.omega[i] = 0.0

    def _body_reports(self, totals: StepLoads, impulses) -> list[BodyReport]:
        reports = []
        b = self.body_arrays
        grounds = bilinear_heights(self.geometry, self._heights, b.pos[:, 0], b.pos[:, 1])[0]
        for i, body in enumerate(self.bodies):
            force = totals.force[i] / self.dt
            torque = totals.torque[i] / self.dt
            weight = totals.patch[i, 3]
            in_contact = weight > 0.0
            lowest = lowest_point(b.shape[i], b.dims[i], rotation(b.quat[i]), b.pos[i, 2])
            point = totals.patch[i, :3] / weight if in_contact else np.array([b.pos[i, 0], b.pos[i, 1], lowest])
            ground = grounds[i]
            sinkage = max(float(ground - lowest), 0.0) if np.isfinite(ground) and in_contact else 0.0
            wheel = wheel_terms(b.quat[i], b.vel[i], b.omega[i], force, torque, body.radius) \
                if body.shape == "cylinder" else None
            law_row = totals.law[i]
            if not np.isfinite(law_row[LAW_GAP]):  # no sample under it: clearance to the ground
                law_row[LAW_GAP] = max(float(lowest - ground), 0.0) if np.isfinite(ground) else 0.0
            law = contact_law_from_columns(law_row, b.pos[i], b.vel[i], point)
            reports.append(BodyReport(body.name, b.pos[i].copy(), b.vel[i].copy(), b.quat[i].copy(),
                                      b.omega[i].copy(), force, torque, np.asarray(point, dtype=np.float64),
                                      sinkage, bool(in_contact), contact_area=float(totals.patch[i, 4] / self.dt),
                                      blast_impulse=impulses[i].copy(), normal_load=float(max(force[2], 0.0)),
                                      wheel=wheel, law=law))
        return reports

    def _broad_phase(self) -> ContactSamples:
        """Free the particles under each body's swept box (its shape's box as oriented now, grown
        by its travel and half a cell); the contact samples of its cells."""
        g = self.geometry
        b = self.body_arrays
        held, samples = [], []
        extents = world_half_extents(b.shape, b.dims, b.quat)
        for i in range(len(self.bodies)):
            pos = b.pos[i]
            kinematic = b.mode[i] == MODE_KINEMATIC
            travel = np.abs(self._kin_target[i] - pos) if kinematic else np.abs(b.vel[i]) * self.dt
            longest = float(travel.max())
            margin = extents[i] + travel + 0.5 * g.resolution
            reach = float(b.bound[i] + longest + 0.5 * g.resolution)
            slack = max(ACTIVATION_SLACK * g.resolution, 2.0 * longest)
            centre = self._activation_centre.get(i)
            if centre is None or float(np.abs(pos - centre).max()) > 0.5 * slack - longest:
                wide = self.bvh.query_cells(pos - margin - slack, pos + margin + slack, pos, reach + slack)
                self._activation_centre[i] = pos.copy()
                self.free_nodes(cell_corners(wide, g.size_x))
            cells = self.bvh.query_cells(pos - margin, pos + margin, pos, reach)
            if len(cells) == 0:
                continue
            # The wide box can miss nodes whose height was outside it; free them too.
            corners = cell_corners(cells, g.size_x)
            # free_nodes may grow the node index and the particle store: read both afresh.
            if not all_free(self.nodes.index, self.store.live.free, corners):
                self.free_nodes(corners)
            held.append(particles_of(self.nodes.index, corners))
            samples.append(self._contact_samples(cells, corners, i))
        # Nodes under a body stay free while it is there: retiring them would only re-free them.
        if not held:
            self._held = np.zeros(0, dtype=np.int64)
            return no_samples()
        self._held = np.concatenate(held) if len(held) > 1 else held[0]
        if len(samples) == 1:
            return samples[0]
        return ContactSamples(*(np.concatenate(parts) for parts in zip(*samples)))

    def _contact_samples(self, cells: np.ndarray, corners: np.ndarray, body: int) -> ContactSamples:
        """Contact samples for one body: its nodes, or where the body spans few columns (coarse
        grids), points inside its cells: for a sphere at a spacing of at most a third of its
        radius, for flat-bottomed shapes at most their half-width (a plate's columns are its
        nodes, so that the area it presses on is its own, not the cells it touches)."""
        model = self.model
        res = self.geometry.resolution
        dims = self.body_arrays.dims[body]
        if self.body_arrays.shape[body] == SHAPES["sphere"]:
            fineness = 3.0 * res / dims[0]
        else:
            fineness = res / min(dims[0], dims[1])
        per_side = int(min(MAX_SAMPLES_PER_SIDE, max(1, math.ceil(fineness))))
        area = model.area / (per_side * per_side)
        k = model.contact_modulus * area
        share = CONTACT_LOAD_CAP / (per_side * per_side)
        index = self.nodes.index
        if per_side == 1:
            return ContactSamples(*node_samples(index, corners, self._node_x, self._node_y, k, share, area, body))
        offset, weight = cell_sample_pattern(per_side)
        return ContactSamples(*cell_samples(index, cells, self._node_x, self._node_y, res, offset, weight,
                                            k, share, area, body))

    # --------------------------------------------------------------- queries
    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        return bilinear_heights(self.geometry, self._surface, x, y)
