"""TerrainSimulator: the terrain. Its soil (a SurfaceSim, surface.py), the rigid bodies on it, the
berms they push up, the blast patches of its craters (craters.py) and the edits a stack applies.

One call of step() advances the world by dt (default 1/60 s) in eight timed stages:
  1. activation: detonate queued charges (kick exposed bodies, start or join a blast patch, a
     soil grid of its own at the crater's level of detail); step every patch and add its height
     change to the terrain;
  2. broad_phase: each body's path over the step (kinematic bodies that jumped are teleported);
     query the BVH with its swept box, free the particles under it and collect the contact
     samples (soil columns) under it (broad_phase.py, activation.py);
  3. neighbours: keep a ring of pinned particles around the free ones (the static terrain they
     bond to) and give new particles their bonds (the grid stencil, neighbors.py);
  4. substeps: particles and bodies inside compiled code (kernels.run_substeps);
  5. berms: every BERM_PERIOD_STEPS steps, soil the bodies pressed out goes beside them
     (bulldozing.py);
  6. write_back: the free particles' heights into the surface the BVH and the node read;
  7. retirement: particles that have come to rest return their heights to the grid;
  8. compaction: every COMPACT_EVERY_STEPS steps, pinned particles no free one bonds to are dropped.
The constants are a frozen Model (model.py), the time-varying arrays grouped in state.py.
Nothing here imports ROS; the node converts messages to and from these calls.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .bodies import BodyReport, BodyState, CutTerms, RigidBody, wheel_terms
from .broad_phase import (
    cell_sample_pattern,
    cell_samples,
    cells_of_bodies,
    corners_of_bodies,
    interleave,
    node_samples,
    node_samples_of_bodies,
    nodes_within,
    particles_of,
    swept_boxes,
)
from .bulldozing import BermMemory, update_berms
from .contact_law import contact_law_from_columns, loading_exponent
from .craters import PATCH_HALF_SIZE, BlastPatch, add_sampled
from .cutting import FLOOR_CLEARANCE_M, MIN_TRAVEL_M, POUR_SECONDS, blade_geometry, cut, mouth_crossing, pour
from .edits import EditError, EditResult, TerrainEdit, check_edit, edited_heights, footprint
from .explosion import MIN_TNT_MASS_KG, Blast, Charge
from .grid import GridGeometry, union_box
from .kernels import body_report_values
from .materials import Material
from .math3d import finite_vector3, unit_quaternion
from .model import GRAVITY
from .shapes import rotation
from .state import (
    MODE_KINEMATIC,
    NO_BLAST,
    Bodies,
    ContactSamples,
    Particles,
    StepLoads,
    TileMap,
    add_to_box,
    no_samples,
    read_box,
    set_at_nodes,
    step_loads,
)
from .surface import COMPACT_EVERY_STEPS, MAX_SUBSTEPS, SAFETY, SurfaceSim, checked_heights, shifted
from .types import BodyMode, BodyShape

log = logging.getLogger(__name__)

BERM_PERIOD_STEPS = 5  # berms are updated every this many steps
# Compaction reorders the particles the berm memory follows: it may run only on a berm update's
# step, right after it.
if COMPACT_EVERY_STEPS % BERM_PERIOD_STEPS:
    raise ImportError("COMPACT_EVERY_STEPS must be a multiple of BERM_PERIOD_STEPS")
# Particles are freed around a body with this much slack (grid spacings), and freed again only
# when the body has used half of it: the particle set, and so the neighbour list, changes
# every few steps rather than every step.
ACTIVATION_SLACK = 2.0
# A contact sample transmits at most this multiple of its column's bearing force: overloaded
# soil flows at a bounded rate instead of being shot away.
CONTACT_LOAD_CAP = 4.0
MAX_SAMPLES_PER_SIDE = 4  # contact samples per cell side where a body spans few columns
MAX_QUEUED_BLASTS = 64
STAGES = ("activation", "cutting", "broad_phase", "neighbours", "substeps", "berms", "write_back", "retirement",
          "compaction")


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
    detonations: list[Charge] = field(default_factory=list)
    changed_box: tuple | None = None  # (row0, col0, row1, col1) of heights changed, inclusive
    loaded_box: tuple | None = None  # nodes bodies pressed on this step (contact_pressure changed)
    teleported: list[str] = field(default_factory=list)  # kinematic bodies moved without a sweep


class Sampling(NamedTuple):
    """What the broad phase found to sample: each body's cells and nodes (offsets B + 1) and its
    samples per cell side (_samples_per_side)."""

    cells: np.ndarray
    cell_offsets: np.ndarray
    nodes: np.ndarray
    node_offsets: np.ndarray
    per_side: np.ndarray


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view



class TerrainSimulator:
    def __init__(self, geometry: GridGeometry, material: Material, heights: np.ndarray | None = None,
                 dt: float = 1.0 / 60.0, particle_mass: float | None = None, optimise: bool = True,
                 max_body_speed: float = 30.0, max_substep: float | None = None):
        if not (np.isfinite(dt) and 1e-5 <= dt <= 0.1):
            raise ValueError(f"dt must be in [1e-5, 0.1] s, got {dt}")
        # The longest substep (s): the stability bound where None; shorter for a convergence study.
        if max_substep is not None and not (np.isfinite(max_substep) and max_substep > 0.0):
            raise ValueError("max_substep must be positive")
        self.max_substep = max_substep
        self.geometry = geometry
        self.material = material
        self.dt = float(dt)
        self.optimise = optimise
        # A kinematic pose that implies a faster motion is a teleport: no swept contact.
        if not (np.isfinite(max_body_speed) and max_body_speed > 0.0):
            raise ValueError("max_body_speed must be positive")
        self.max_body_speed = float(max_body_speed)
        self._explicit_particle_mass = particle_mass
        self.soil = SurfaceSim(geometry, material, heights, particle_mass, optimise)
        self.model = self.soil.model
        self.bodies: list[RigidBody] = []
        self._body_index: dict[str, int] = {}
        self.timers = StageTimes()
        self._reset_terrain()  # the soil starts reset: its grids are not built twice

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial surface, no particles, bodies at their initial states."""
        self.soil.reset()
        self._reset_terrain()

    def _reset_terrain(self) -> None:
        """Every mutable thing of the terrain beside its soil is built here."""
        g = self.geometry
        self.time = 0.0
        self.pressure = TileMap(g.size_x, g.size_y, np.float32, 0.0)  # last contact pressure a body put on a node
        self.loose = TileMap(g.size_x, g.size_y, np.float32, 0.0)  # m of soil cutting bodies put down (core.cutting)
        self.loads: dict[int, float] = {}  # m^3 of soil each bucket (by body index) holds
        self._pile_heights: dict[int, float] = {}  # m, each cutting body's pile at its last cut
        self.berms = BermMemory(np.zeros(0))
        self.queued: list[Charge] = []  # accepted, going off at the next step
        self.patches: list[BlastPatch] = []
        # (crater, ejecta) volume in m^3 of the last blast patch that ended.
        self.last_crater_volumes: tuple[float, float] = (0.0, 0.0)
        self.body_arrays = self._initial_body_arrays()
        self._kin_target = np.array([b.position for b in self.bodies], dtype=np.float64).reshape(-1, 3)
        self._activation_centre: dict[int, np.ndarray] = {}  # where each body last freed its slack
        self._per_side: tuple[Bodies, np.ndarray] | None = None  # _samples_per_side's, for these body arrays
        self._substep_cache: tuple[bool, Bodies, float] | None = None  # _substep_length's, for them
        self.timers.reset()

    def _initial_body_arrays(self) -> Bodies:
        """Body state from each body's initial state, and the per-body constants."""
        b = self.bodies
        n = len(b)
        material = self.material
        return Bodies(
            pos=np.array([x.position for x in b], dtype=np.float64).reshape(n, 3),
            vel=np.array([x.velocity for x in b], dtype=np.float64).reshape(n, 3),
            quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            omega=np.zeros((n, 3)),
            path_start=np.zeros((n, 3)),
            path_velocity=np.zeros((n, 3)),
            shape=np.array([int(x.contact_shape) for x in b], dtype=np.int64),
            dims=np.array([x.dimensions for x in b], dtype=np.float64).reshape(n, 3),
            bound=np.array([x.radius if x.shape != BodyShape.CYLINDER else math.hypot(x.radius, 0.5 * x.width)
                            for x in b], dtype=np.float64),
            mass=np.array([x.mass for x in b], dtype=np.float64),
            inertia=np.array([x.principal_inertia for x in b], dtype=np.float64).reshape(n, 3),
            mode=np.array([int(x.mode) for x in b], dtype=np.int64),
            damping_ratio=np.array([x.contact_damping_ratio for x in b], dtype=np.float64),
            friction=np.array([material.friction if x.friction is None else x.friction for x in b], dtype=np.float64),
            bekker_k=np.array([material.bekker_modulus(x.footprint[0]) if material.hardens else 0.0 for x in b],
                              dtype=np.float64))

    @property
    def particles(self) -> Particles:
        """The live particle arrays (views: they change as the simulator steps)."""
        return self.soil.particles

    @property
    def body_positions(self) -> np.ndarray:
        """(bodies, 3) positions, read-only (body_state(name) for one body's full state)."""
        return _read_only(self.body_arrays.pos)

    @property
    def surface(self) -> np.ndarray:
        """Visible heights (static terrain and free particles), read-only, float32 (rows, cols)."""
        return _read_only(self.soil.surface)

    @property
    def heights(self) -> np.ndarray:
        """Static terrain heights (what free particles rest on when retired), read-only."""
        return _read_only(self.soil.heights)

    @property
    def initial_heights(self) -> np.ndarray:
        return _read_only(self.soil.initial)

    @property
    def blasts(self) -> list[Charge]:
        """Charges detonated whose crater is still forming (their patch has not ended)."""
        return [c for patch in self.patches for c in patch.charges]

    @property
    def charges_pending(self) -> int:
        """Charges accepted and not detonated yet (they go off at the next step)."""
        return len(self.queued)

    @property
    def settled(self) -> bool:
        """Nothing in motion: no charge pending, no patch running, no particle free."""
        return not (self.queued or self.patches or np.any(self.soil.particles.free))

    @property
    def memory_bytes(self) -> int:
        """Bytes the terrain holds: height grids, node index, BVH, particles and the pressure map."""
        return self.soil.memory_bytes + self.pressure.nbytes

    def replace_terrain(self, heights: np.ndarray) -> None:
        """Make heights the initial surface and reset onto it (bodies to their initial states)."""
        self.soil.initial = checked_heights(self.geometry, heights)
        self.reset()

    def move_window(self, geometry: GridGeometry, rows: int, cols: int, incoming) -> None:
        """Move the grid over a larger world by (rows, cols) nodes to `geometry` between steps
        (core.world; SurfaceSim.move_window): the ground in view keeps everything, the ground
        coming into view comes from incoming(row0, col0, row1, col1) as (heights, initial heights,
        disturbance) over that box of the new grid. Bodies keep their world poses. Refused
        (ValueError) while a blast is in progress or where a free particle would leave the view."""
        if self.patches or self.queued:
            raise ValueError("a blast is in progress: move the grid once it has settled")
        self.soil.move_window(geometry, rows, cols, incoming)
        for name in ("pressure", "loose"):
            layer = TileMap(geometry.size_x, geometry.size_y, np.float32, 0.0)
            layer.fill_from(shifted(getattr(self, name).to_dense(), rows, cols)[0])
            setattr(self, name, layer)
        self.geometry = geometry
        self.berms.start(self.soil.particles.z_rest)
        self._activation_centre = {}

    def add_body(self, body: RigidBody) -> int:
        if body.name in self._body_index:
            raise ValueError(f"body {body.name!r} already exists")
        if not self.bodies:
            self.soil.bvh.mark_all_dirty()  # heights changed unmarked while no body needed the tree
        old = self.body_arrays
        self.bodies.append(body)
        self._body_index[body.name] = len(self.bodies) - 1
        self.body_arrays = self._initial_body_arrays()
        n = len(old.pos)
        for name in ("pos", "vel", "quat", "omega"):  # the state goes on; the constants are new
            getattr(self.body_arrays, name)[:n] = getattr(old, name)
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
        if self.bodies[i].mode != BodyMode.KINEMATIC:
            raise ValueError(f"body {name!r} is {self.bodies[i].mode}; its pose is integrated, not set")
        p = finite_vector3(position, "position")
        w = finite_vector3(angular_velocity, "angular velocity") if angular_velocity is not None else None
        quat = unit_quaternion(orientation) if orientation is not None else None
        self._kin_target[i] = p
        if quat is not None:
            self.body_arrays.quat[i] = quat
        if w is not None:
            self.body_arrays.omega[i] = w

    def place_body(self, name: str, position, velocity=(0.0, 0.0, 0.0), angular_velocity=None) -> None:
        """Teleport a body (either mode) and set its velocity (and angular velocity, rad/s)."""
        i = self.body_index(name)
        p = finite_vector3(position, "position")
        v = finite_vector3(velocity, "velocity")
        if angular_velocity is not None:
            self.body_arrays.omega[i] = finite_vector3(angular_velocity, "angular velocity")
        self.body_arrays.pos[i] = p
        self.body_arrays.vel[i] = v
        self._kin_target[i] = p

    # ------------------------------------------------------------- explosions
    def blast_for(self, tnt_mass_kg: float) -> Blast:
        return Blast(float(tnt_mass_kg), self.material.for_blast())

    def predict_crater(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Quasi-static (width, depth) the model predicts for a charge at this position."""
        p = np.asarray(position, dtype=np.float64)
        ground = float(self.soil.heights_at(p[:1], p[1:2])[0][0])
        if not np.isfinite(ground):
            return 0.0, 0.0
        return self.blast_for(tnt_mass_kg).predicted_crater(p[2] - ground)

    def explode(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """Queue a charge to detonate at the start of the next step; returns predicted (W, D)."""
        p = np.array(finite_vector3(position, "charge position"))
        m = float(tnt_mass_kg)
        if not (np.isfinite(m) and m >= MIN_TNT_MASS_KG):
            raise ValueError(f"tnt_mass_kg must be finite and at least {MIN_TNT_MASS_KG:g} kg")
        if len(self.queued) >= MAX_QUEUED_BLASTS:
            raise ValueError("too many charges queued for one step")
        self.queued.append(Charge(p.copy(), self.blast_for(m)))
        return self.predict_crater(p, m)

    def _detonate(self, charge: Charge, impulses: np.ndarray) -> Charge:
        """The charge goes off now: its crater predicted against the ground here, its field on a
        blast patch, exposed bodies kicked by the air blast."""
        charge.predicted_width, charge.predicted_depth = self.predict_crater(charge.position, charge.tnt_mass_kg)
        charge.ends_at = self.time + charge.blast.duration_s
        self._start_patch(charge)
        bodies = self.body_arrays
        for i, body in enumerate(self.bodies):
            offset = bodies.pos[i] - charge.position
            distance = float(np.linalg.norm(offset))
            if body.blast_exposure <= 0.0 or distance < 1e-6:
                continue
            j = charge.blast.body_impulse(max(distance, body.radius), body.radius) * body.blast_exposure
            impulse = j * offset / distance
            impulses[i] += impulse
            if body.mode == BodyMode.DYNAMIC:
                bodies.vel[i] += impulse / body.mass
        return charge

    # -------------------------------------------------------------- stepping
    def step(self) -> StepReport:
        clock = self.timers.stage
        with clock("activation"):
            impulses, detonations, patch_box = self._activate()
        with clock("broad_phase"):
            teleported = self._plan_paths()
        with clock("cutting"):
            cuts, cut_box = self._cut()
        with clock("broad_phase"):
            sampling, held = self._broad_phase()
        with clock("neighbours"):
            if self.soil.bond_new_particles():
                self.timers.neighbour_builds += 1
        with clock("broad_phase"):
            samples = self._contact_samples_of(sampling)
        with clock("substeps"):
            n_sub, totals, loaded_box = self._substeps(samples, held)
        self.time += self.dt
        self.timers.steps += 1
        mark = bool(self.bodies)  # only bodies query the BVH
        with clock("berms"):
            self._update_berms()
        with clock("write_back"):
            changed = self._write_back(mark)
        with clock("retirement"):
            retired = self.soil.retire(totals.touched, False, mark)
        with clock("compaction"):
            self._compact()
        changed = union_box(union_box(union_box(changed, retired), patch_box), cut_box)
        return self._report(n_sub, totals, impulses, detonations, changed, loaded_box, teleported, cuts)

    def _activate(self):
        """Queued charges go off (taken off the queue first: a charge that fails to detonate
        must not fail every step); every patch steps and hands its change over."""
        impulses = np.zeros((len(self.bodies), 3))
        queued, self.queued = self.queued, []
        detonations = [self._detonate(charge, impulses) for charge in queued]
        return impulses, detonations, self._advance_patches()

    def _cut(self) -> tuple[list[tuple[np.ndarray, CutTerms] | None], tuple | None]:
        """Cutting bodies cut the soil on their path and pile it ahead of them, buckets hold it
        and pour it over their lip once tipped (core.cutting), into another bucket's mouth where
        it falls into one: each body's (force, terms) (None for bodies that do not cut, and for
        blades on steps they cut nothing) and the box of the change. A blast patch owns the
        ground it blasts: nothing is cut or poured while one settles."""
        b = self.body_arrays
        results: list[tuple[np.ndarray, CutTerms] | None] = [None] * len(self.bodies)
        box = None
        if self.patches or self.queued:
            return results, box
        cuts = {}
        for i, body in enumerate(self.bodies):
            if not body.cutting:
                continue
            travel = self._kin_target[i, :2] - b.pos[i, :2]
            length = float(np.hypot(travel[0], travel[1]))
            force, terms = np.zeros(3), CutTerms(0.0, 0.0, 0.0, 0.0)
            if length >= MIN_TRAVEL_M:
                turn = rotation(b.quat[i])
                blade = blade_geometry(turn, np.asarray(body.dimensions), float(self._kin_target[i, 2]), travel)
                # A bucket takes soil in through its mouth only: moved back, its back wall is a blade.
                room = body.capacity_m3 - self.loads.get(i, 0.0) if float(travel @ turn[:2, 0]) > 0.0 else 0.0
                result = cut(self.soil.surface, self._loose_box, self.geometry, self.material, self._kin_target[i, :2],
                             blade, length, room, self._pile_heights.get(i, 0.0))
                self._pile_heights[i] = result.pile_height
                if result.box is not None:
                    box = union_box(box, self._put_down(result.box, result.change, result.loose_change))
                    force, terms = result.force, result.terms
                    if body.shape == BodyShape.BUCKET:
                        self.loads[i] = self.loads.get(i, 0.0) + terms.load_m3
            cuts[i] = (force, terms)
        for i, body in enumerate(self.bodies):
            if body.shape == BodyShape.BUCKET:
                box = union_box(box, self._pour(i, body))
        density = self.material.bulk_density
        for i, (force, terms) in cuts.items():
            if self.bodies[i].shape == BodyShape.BUCKET:
                load = self.loads.get(i, 0.0)
                force = force + np.array([0.0, 0.0, -density * GRAVITY * load])  # the load's weight
                results[i] = (force, terms._replace(load_m3=load, load_kg=density * load))
            elif terms.cut_m3 > 0.0 or terms.depth > 0.0:
                results[i] = (force, terms)
        return results, box

    def _put_down(self, box, change: np.ndarray, loose_change: np.ndarray):
        """A cut or a pour's change of the surface and of the loose layer over a node box."""
        self._shift_terrain(box, change, new_ground=True)
        self.loose.ensure_box(*box)
        add_to_box(self.loose.index, box[0], box[1], loose_change)
        return box

    def _pour(self, i: int, body: RigidBody):
        """A bucket tipped with its mouth more than the angle of repose below the horizontal pours
        its load over its lip, emptying in POUR_SECONDS: into the first bucket whose mouth the
        soil falls into from the lip (as much as it has room for), the rest onto the ground. The
        box of the ground changed, or None."""
        load = self.loads.get(i, 0.0)
        if load <= 0.0:
            return None
        b = self.body_arrays
        turn = rotation(b.quat[i])
        mouth = turn[:, 0]
        if math.degrees(math.asin(min(max(-float(mouth[2]), -1.0), 1.0))) <= self.material.angle_of_repose_deg:
            return None
        half = np.asarray(body.dimensions)
        lip = b.pos[i] + turn @ np.array([half[0], 0.0, -half[2]])
        across = turn[:2, 1]
        span = float(np.hypot(across[0], across[1]))
        if span < 1e-6:
            return None
        volume = min(load, body.capacity_m3 * self.dt / POUR_SECONDS)
        self.loads[i] = load - volume
        receiver = self._bucket_below(lip, i)
        if receiver is not None:
            caught = min(volume, self.bodies[receiver].capacity_m3 - self.loads.get(receiver, 0.0))
            self.loads[receiver] = self.loads.get(receiver, 0.0) + caught
            volume -= caught
        if volume <= 0.0:
            return None
        poured = pour(self.soil.surface, self._loose_box, self.geometry, self.material, lip[:2], across / span,
                      half[1] * span, volume)
        if poured is None:  # off the grid: it stays in the bucket
            self.loads[i] += volume
            return None
        return self._put_down(*poured)

    def _bucket_below(self, point: np.ndarray, pouring: int) -> int | None:
        """The bucket (other than `pouring`) whose mouth soil falling straight down from point
        enters first, or None."""
        b = self.body_arrays
        best, highest = None, -math.inf
        for j, body in enumerate(self.bodies):
            if j == pouring or body.shape != BodyShape.BUCKET:
                continue
            z = mouth_crossing(b.pos[j], rotation(b.quat[j]), np.asarray(body.dimensions), point)
            if z is not None and z > highest:
                best, highest = j, z
        return best

    def _loose_box(self, row0: int, col0: int, row1: int, col1: int) -> np.ndarray:
        out = np.zeros((row1 - row0 + 1, col1 - col0 + 1))
        read_box(self.loose.index, row0, col0, out)
        return out

    def _update_berms(self) -> None:
        """Every BERM_PERIOD_STEPS steps with bodies: what they pressed out goes beside them."""
        if self.bodies and self.timers.steps % BERM_PERIOD_STEPS == 0:
            update_berms(self.berms, self.soil.particles, self.soil.neighbours.bonds, self.body_arrays.pos,
                         self.body_arrays.vel, self.material.compaction_fraction, self.material.angle_of_repose_deg,
                         self.geometry.resolution)

    def _write_back(self, mark: bool):
        """Bodies that went non-finite back to their start; the free particles into the surface."""
        self._guard_finite_bodies()
        return self.soil.write_back(mark)

    def _compact(self) -> None:
        """Every COMPACT_EVERY_STEPS steps (a berm step): drop unused pinned particles, and start
        the berm memory afresh on the new order."""
        if self.timers.steps % COMPACT_EVERY_STEPS == 0:
            self.soil.compact()
            self.berms.start(self.soil.particles.z_rest)

    def _plan_paths(self) -> list[str]:
        """Each body's path over the step: kinematic ones from where they are to their target
        (those that would move faster than max_body_speed jump there first: a stack that
        repositions a body is not driving it through the ground at that speed)."""
        teleported = []
        b = self.body_arrays
        for i, body in enumerate(self.bodies):
            if b.mode[i] != MODE_KINEMATIC:
                continue
            if np.linalg.norm(self._kin_target[i] - b.pos[i]) > self.max_body_speed * self.dt:
                b.pos[i] = self._kin_target[i]
                b.vel[i] = 0.0
                self._activation_centre.pop(i, None)
                teleported.append(body.name)
        b.path_start[:] = b.pos
        kinematic = (b.mode == MODE_KINEMATIC)[:, None]
        b.path_velocity[:] = np.where(kinematic, (self._kin_target - b.pos) / self.dt, 0.0)
        return teleported

    def _substeps(self, samples: ContactSamples, held: np.ndarray):
        """The particles and bodies through the step's substeps; then which columns bodies
        pressed (the berms' memory, the pressure map). Returns the substep count, the step's
        loads and the box of pressed nodes."""
        soil = self.soil
        h_max = self._substep_length(len(samples.body) > 0)
        n_sub = min(max(1, int(math.ceil(self.dt / h_max))), MAX_SUBSTEPS)
        particles = soil.particles
        totals = step_loads(len(self.bodies), len(particles.pos))
        soil.run_substeps(n_sub, self.dt / n_sub, NO_BLAST, samples, self.body_arrays, totals)
        self.berms.note_pressed(totals.touched, particles.home, soil.heights)
        loaded_box = self._note_pressure(particles, totals.push)
        totals.touched[held] = True  # and those a body holds free (not retired under it)
        self.timers.substep_count += n_sub
        return n_sub, totals, loaded_box

    def _substep_length(self, contacts: bool) -> float:
        """The longest stable substep (s): the particles' (with contacts, under the bodies'
        penalties) and each body's on its contact, at most max_substep."""
        cached = self._substep_cache
        if cached is None or cached[0] != contacts or cached[1] is not self.body_arrays:
            zeta = max(body.contact_damping_ratio for body in self.bodies) if contacts else None
            limit = self.soil.substep_limit([], zeta)
            model = self.model
            for body in self.bodies:
                # Contact stiffness of a quarter of the largest area the body presses with.
                k_body = model.contact_modulus * body.footprint[1] * 0.25
                limit = min(limit, SAFETY * 2.0 / math.sqrt(k_body / body.mass))
            # Kept with the body arrays it was computed from (bodies' constants do not change).
            cached = self._substep_cache = (contacts, self.body_arrays, limit)
        return cached[2] if self.max_substep is None else min(cached[2], self.max_substep)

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

    # ---------------------------------------------------------- blast patches
    def _start_patch(self, charge: Charge) -> None:
        """A patch for this charge, merged with an overlapping patch that is still blasting, so
        that their fields superpose. A charge too far outside the terrain to touch it has none."""
        reach = PATCH_HALF_SIZE * charge.blast.yield_radius_m
        g = self.geometry
        if not (g.origin_x - reach < charge.position[0] < g.origin_x + g.extent_x + reach
                and g.origin_y - reach < charge.position[1] < g.origin_y + g.extent_y + reach):
            return
        charges, carried = [charge], 0.0
        for patch in list(self.patches):
            if not patch.deposited and patch.overlaps(charge.position, reach):
                # The merged patch starts from the terrain as it is; the change the old one has
                # handed over stays, its crater volume is carried for the ejecta.
                charges = patch.charges + charges
                carried += patch.crater_volume()
                self.patches.remove(patch)
        self.patches.append(BlastPatch(g, self.soil.surface, self.material, charges, self.time, self.dt,
                                       self._explicit_particle_mass, self.optimise, carried))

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
        return changed

    def _add_patch_change(self, patch: BlastPatch, delta: np.ndarray, box) -> None:
        """Add a patch's height change over a terrain node box (_shift_terrain)."""
        row0, col0, row1, col1 = box
        pg = patch.geometry
        rows, cols = slice(row0, row1 + 1), slice(col0, col1 + 1)
        change = np.zeros((row1 - row0 + 1, col1 - col0 + 1))
        add_sampled(delta, pg.origin_x, pg.origin_y, pg.resolution, self.soil.node_x[cols], self.soil.node_y[rows],
                    change, np.zeros_like(change))
        self._shift_terrain(box, change)

    def _shift_terrain(self, box, change: np.ndarray, new_ground: bool = False) -> None:
        """Add a height change (rows, cols, m) over a node box (SurfaceSim.shift), so bodies and
        ruts ride along, and the berms' memory with it. With new_ground (an edit: dug down to
        soil no body has loaded, or fresh deposit) the changed columns also forget hardening and
        shear."""
        inside, dz = self.soil.shift(box, change)
        p = self.soil.particles
        self.berms.follow(inside, dz, len(p.z_rest))  # a dig is not a column's plastic drop
        if new_ground and len(inside):
            renewed = inside[dz != 0.0]
            p.bekker_k[renewed] = 0.0
            p.shear[renewed] = 0.0

    # ----------------------------------------------------------------- edits
    def modify(self, edit: TerrainEdit) -> EditResult:
        """Apply a terrain edit (core.edits) between steps; raises EditError when it is refused
        (nothing changed then). Bodies stand where they are and meet the new ground next step."""
        check_edit(edit, self.geometry)
        if self.patches or self.queued:
            raise EditError("busy", "a blast is in progress: edit once it has settled")
        fp = footprint(edit, self.geometry)
        row0, col0, row1, col1 = fp.box
        current = self.soil.surface[row0:row1 + 1, col0:col1 + 1]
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

    def add_height_change(self, box, change: np.ndarray):
        """Add a height change (rows, cols, m) over a node box, as an edit does (the ground there
        is new: bodies and ruts ride along). Returns the box."""
        self._shift_terrain(box, np.asarray(change, dtype=np.float64), new_ground=True)
        return box

    # ------------------------------------------------------------ reporting
    def _guard_finite_bodies(self) -> None:
        """Bodies that went non-finite (never expected) go back to their start."""
        b = self.body_arrays
        for i in np.nonzero(~(np.isfinite(b.pos).all(axis=1) & np.isfinite(b.vel).all(axis=1)))[0]:
            log.warning("body %s went non-finite; placed back at its start", self.bodies[i].name)
            b.pos[i] = self.bodies[i].position
            b.vel[i] = 0.0
            b.omega[i] = 0.0

    def _report(self, n_sub, totals, impulses, detonations, changed, loaded_box, teleported, cuts) -> StepReport:
        free = self.soil.particles.free
        return StepReport(self.time, n_sub, int(np.count_nonzero(free)), len(free), self.timers.neighbour_builds,
                          self._body_reports(totals, impulses, cuts), detonations, changed, loaded_box, teleported)

    def _body_reports(self, totals: StepLoads, impulses, cuts: list[tuple[np.ndarray, CutTerms] | None]
                      ) -> list[BodyReport]:
        """Each body's report; a cutting body's force includes its draught. The numbers for every
        body in one compiled call (kernels.body_report_values: a report per step and body, where
        numpy's per-call cost would be most of it)."""
        b = self.body_arrays
        g = self.geometry
        forces, torques, points, areas, sinkages, in_contact, normals, penetrations, k_unloading = \
            body_report_values(b.shape, b.dims, b.quat, b.pos, self.soil.heights, g.origin_x, g.origin_y,
                               g.resolution, totals, self.dt)
        pos, vel, quat, omega = b.pos.copy(), b.vel.copy(), b.quat.copy(), b.omega.copy()
        impulses = impulses.copy()
        bekker_n = self.material.bekker_n
        reports = []
        for i, body in enumerate(self.bodies):
            cut_result = cuts[i]
            force = forces[i] + cut_result[0] if cut_result is not None else forces[i]
            cylinder = body.shape is BodyShape.CYLINDER
            wheel = wheel_terms(quat[i], vel[i], omega[i], force, torques[i], body.radius) if cylinder else None
            law = contact_law_from_columns(totals.law[i], pos[i], vel[i], points[i], normals[i], float(penetrations[i]),
                                           float(k_unloading[i]), loading_exponent(int(b.shape[i]), bekker_n))
            reports.append(BodyReport(body.name, pos[i], vel[i], quat[i], omega[i], force, torques[i], points[i],
                                      float(sinkages[i]), bool(in_contact[i]), contact_area=float(areas[i]),
                                      blast_impulse=impulses[i], normal_load=float(max(force[2], 0.0)), wheel=wheel,
                                      law=law, cut=cut_result[1] if cut_result is not None else None))
        return reports

    # ------------------------------------------------------------ broad phase
    def _broad_phase(self) -> tuple[Sampling | None, np.ndarray]:
        """Free the particles under each body's swept box (its shape's box as oriented now, grown
        by its travel and half a cell); what to sample (_contact_samples_of, once the pinned ring
        is kept), and the particles under the bodies (they stay free while a body is there:
        retiring them would only re-free them).

        Every body at once (broad_phase.*_of_bodies): the boxes' cells, then one free of the nodes
        in the order a body-by-body loop frees them (its slack box where it moved beyond the
        slack, then its own box: freeing a free node does nothing)."""
        g = self.geometry
        soil = self.soil
        b = self.body_arrays
        n = len(self.bodies)
        if n == 0:
            return None, np.zeros(0, dtype=np.int64)
        unset = np.full(3, np.nan)
        centres = np.array([self._activation_centre.get(i, unset) for i in range(n)])
        lo, hi, reach, wide_lo, wide_hi, wide_reach, needs_wide = swept_boxes(
            b.shape, b.dims, b.quat, b.mode == MODE_KINEMATIC, b.pos, b.vel, self._kin_target, b.bound, centres,
            self.dt, 0.5 * g.resolution, ACTIVATION_SLACK * g.resolution, self._floor_gaps())
        per_side = self._samples_per_side()
        by_node = per_side == 1
        cells, cell_offsets = self._cells(lo, hi, b.pos, reach)
        corners, corner_offsets = corners_of_bodies(cells, cell_offsets, g.size_x)
        corners, corner_offsets, sampled, sampled_offsets = self._nodes_within(corners, corner_offsets, b.pos, reach,
                                                                               by_node)
        wide = np.nonzero(needs_wide)[0]
        if len(wide):
            for i in wide:
                self._activation_centre[int(i)] = b.pos[i].copy()
            wide_cells, wide_cell_offsets = self._cells(wide_lo[wide], wide_hi[wide], b.pos[wide], wide_reach[wide])
            wide_corners, wide_offsets = corners_of_bodies(wide_cells, wide_cell_offsets, g.size_x)
            wide_corners, wide_offsets = self._nodes_within(wide_corners, wide_offsets, b.pos[wide], wide_reach[wide],
                                                            by_node[wide])[:2]
            wide_rank = np.full(n, -1, dtype=np.int64)
            wide_rank[wide] = np.arange(len(wide))
            soil.free_nodes(interleave(wide_corners, wide_offsets, wide_rank, corners, corner_offsets))
        else:
            soil.free_nodes(corners)
        if len(sampled) == 0:
            return None, np.zeros(0, dtype=np.int64)
        # free_nodes may grow the node index and the particle store: read both afresh.
        held = particles_of(soil.nodes.index, corners)
        return Sampling(cells, cell_offsets, sampled, sampled_offsets, per_side), held

    def _contact_samples_of(self, sampling: Sampling | None) -> ContactSamples:
        """The contact samples of the broad phase's nodes and cells (read after the neighbours
        stage: the pinned ring it keeps holds most of the nodes a cell from touching)."""
        if sampling is None:
            return no_samples()
        soil = self.soil
        index = soil.nodes.index
        cells, cell_offsets, sampled, sampled_offsets, per_side = sampling
        if (per_side == 1).all():
            area = self.model.area
            return ContactSamples(*node_samples_of_bodies(index, sampled, sampled_offsets, soil.node_x, soil.node_y,
                                                          self.model.contact_modulus * area, CONTACT_LOAD_CAP,
                                                          area))
        samples = [self._contact_samples(cells[cell_offsets[i]:cell_offsets[i + 1]],
                                         sampled[sampled_offsets[i]:sampled_offsets[i + 1]], i, int(per_side[i]))
                   for i in range(len(per_side)) if sampled_offsets[i + 1] > sampled_offsets[i]]
        if len(samples) == 1:
            return samples[0]
        return ContactSamples(*(np.concatenate(parts) for parts in zip(*samples)))

    def _nodes_within(self, corners: np.ndarray, offsets: np.ndarray, centre: np.ndarray, reach: np.ndarray,
                      by_node: np.ndarray):
        """Of the cells' corners, for bodies sampled at their nodes, those within reach of the
        centre (to free) and those within a half cell more (to sample: the contact law's loading
        line counts the ground within a cell of touching, pinned or not), broad_phase.nodes_within:
        (corners, offsets, sampled, sampled offsets)."""
        soil = self.soil
        return nodes_within(corners, offsets, soil.surface, soil.node_x, soil.node_y, np.ascontiguousarray(centre),
                            reach, 0.5 * self.geometry.resolution, by_node)

    def _cells(self, lo: np.ndarray, hi: np.ndarray, centre: np.ndarray, reach: np.ndarray):
        """The cells of each row's box within reach of its centre (BVH.query_cells for every body
        in one call): (cells, offsets)."""
        bvh = self.soil.bvh
        bvh.refit()
        g = self.geometry
        cells, offsets, visited = cells_of_bodies(bvh.tree, bvh.surface, np.ascontiguousarray(lo),
                                                  np.ascontiguousarray(hi), np.ascontiguousarray(centre),
                                                  np.ascontiguousarray(reach, dtype=np.float64),
                                                  g.origin_x + 0.5 * g.resolution, g.origin_y + 0.5 * g.resolution,
                                                  g.resolution)
        bvh.nodes_visited += visited
        return cells, offsets

    def _floor_gaps(self) -> np.ndarray:
        """How far below each body's lowest point it has cut the ground (core.cutting), m: 0 for
        bodies that do not cut."""
        return np.array([FLOOR_CLEARANCE_M if body.cutting else 0.0 for body in self.bodies])

    def _samples_per_side(self) -> np.ndarray:
        """Contact samples per cell side of each body: one (its nodes), or where a body spans few
        columns (coarse grids) more, for a sphere at a spacing of at most a third of its radius,
        for flat-bottomed shapes at most their half-width (a plate's columns are its nodes, so
        that the area it presses on is its own, not the cells it touches). A cutting body is
        sampled at its nodes: the cut works on nodes, and a sample inside a cell reads the uncut
        corners ahead of its face (the pile) and would press them. Kept with the body arrays it
        was computed from (the shapes and sizes do not change between steps)."""
        b = self.body_arrays
        if self._per_side is not None and self._per_side[0] is b:
            return self._per_side[1]
        res = self.geometry.resolution
        sphere = b.shape == BodyShape.SPHERE
        # (a sphere's second dimension is 0: its branch of the division is taken over 1)
        fineness = np.where(sphere, 3.0 * res / b.dims[:, 0],
                            res / np.minimum(b.dims[:, 0], np.where(sphere, 1.0, b.dims[:, 1])))
        per_side = np.minimum(MAX_SAMPLES_PER_SIDE, np.maximum(1, np.ceil(fineness))).astype(np.int64)
        per_side[[body.cutting for body in self.bodies]] = 1
        self._per_side = (b, per_side)
        return per_side

    def _contact_samples(self, cells: np.ndarray, corners: np.ndarray, body: int, per_side: int) -> ContactSamples:
        """Contact samples for one body: its nodes (per_side 1), or points inside its cells."""
        model = self.model
        res = self.geometry.resolution
        area = model.area / (per_side * per_side)
        k = model.contact_modulus * area
        share = CONTACT_LOAD_CAP / (per_side * per_side)
        soil = self.soil
        index = soil.nodes.index
        if per_side == 1:
            return ContactSamples(*node_samples(index, corners, soil.node_x, soil.node_y, k, share, area, body))
        offset, weight = cell_sample_pattern(per_side)
        return ContactSamples(*cell_samples(index, cells, soil.node_x, soil.node_y, res, offset, weight,
                                            k, share, area, body))

    # --------------------------------------------------------------- queries
    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        return self.soil.heights_at(x, y)
