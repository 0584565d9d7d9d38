"""MuJoCo as the robot's engine on the deformable terrain, in one process.

A MujocoTerrainBridge couples chosen geoms of an MjModel (wheels and feet: cylinders, spheres and
boxes) with a TerrainSimulator. Each geom is a kinematic body of the terrain that follows the geom;
at every terrain step (its dt of MuJoCo time) the terrain takes the geoms' poses and spins and
answers with each one's contact law (core.contact_law), and at every MuJoCo step between the
bridge applies the law's wrench at the geom's state to its body (xfrc_applied). MuJoCo's own
contact of those geoms is switched off; the terrain's heights go into an hfield, so that MuJoCo's
other geoms collide with the deformed ground and a viewer shows the ruts.

    bridge = MujocoTerrainBridge(model, data, terrain, ["wheel_fl", "wheel_fr"], hfield="terrain")
    for _ in range(steps):
        bridge.step()  # one MuJoCo step; a terrain step whenever its dt has passed

mujoco is an optional dependency (pip install terrain_deform[mujoco]; make setup installs it).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence, cast

import mujoco
import numpy as np

from ..core.bodies import RigidBody
from ..core.contact_law import ContactCoupling
from ..core.grid import GridGeometry

_SHAPES = {int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
           int(mujoco.mjtGeom.mjGEOM_BOX): "box"}
# A MuJoCo cylinder's axis is its local z; the terrain's is its body y: body = geom * Rx(90 deg).
_GEOM_TO_BODY = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])


class Terrain(Protocol):
    """What the bridge steps: a TerrainSimulator, or terrain_node through ros_terrain.TerrainOverRos."""

    dt: float

    def add_body(self, body: RigidBody) -> Any: ...

    def set_body_pose(self, name: str, position, orientation=None, angular_velocity=None) -> None: ...

    def step(self) -> Any: ...


class TerrainWithHeights(Terrain, Protocol):
    """A terrain whose heights the client holds: what an hfield and the project's MJCF need."""

    @property
    def geometry(self) -> GridGeometry: ...

    @property
    def surface(self) -> np.ndarray: ...  # node heights, (size_y, size_x), m

    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass
class BridgeTimers:
    """Wall time spent in MuJoCo's steps, the terrain's steps and the bridge's own work, s."""

    mujoco_s: float = 0.0
    terrain_s: float = 0.0
    bridge_s: float = 0.0
    mujoco_steps: int = 0
    terrain_steps: int = 0
    terrain_step_s: list = field(default_factory=list)


class MujocoTerrainBridge:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, terrain: Terrain,
                 geoms: Sequence[str], hfield: str | None = None):
        self.model, self.data, self.terrain = model, data, terrain
        self.geoms = [model.geom(name).id for name in geoms]
        self.names = list(geoms)
        self.bodies = [int(model.geom_bodyid[g]) for g in self.geoms]
        self.timers = BridgeTimers()
        steps_per_terrain_step = max(1, int(math.ceil(terrain.dt / model.opt.timestep)))
        self.couplings = [ContactCoupling(memory=steps_per_terrain_step + 1) for _ in self.geoms]
        self.reports: list = []
        self.last_step: Any = None  # the terrain's last StepReport
        mujoco.mj_forward(model, data)
        for name, g, b in zip(self.names, self.geoms, self.bodies):
            kind = int(model.geom_type[g])
            if kind not in _SHAPES:
                raise ValueError(f"geom {name!r}: only cylinders, spheres and boxes can touch the terrain")
            size = model.geom_size[g]
            shape = _SHAPES[kind]
            terrain.add_body(RigidBody(
                name, radius=float(size[0]), mass=float(model.body_mass[b]), mode="kinematic", shape=shape,
                width=float(2.0 * size[1]) if shape == "cylinder" else 0.2,
                size=tuple(float(2.0 * s) for s in size) if shape == "box" else (0.3, 0.2, 0.1),
                position=tuple(float(c) for c in data.geom_xpos[g])))
            # MuJoCo's own contact of these geoms would be a second, rigid ground.
            model.geom_contype[g] = 0
            model.geom_conaffinity[g] = 0
        self._hfield = None
        if hfield is not None:
            if getattr(terrain, "surface", None) is None:
                raise ValueError("an hfield needs the terrain's heights (a TerrainSimulator, or TerrainOverRos "
                                 "with follow_heights)")
            self._hfield = _HeightField(model, data, hfield, cast(TerrainWithHeights, terrain))
        self._next_terrain_time = data.time
        self._velocity = np.zeros(6)
        self._coupled_bodies = sorted(set(self.bodies))

    # -------------------------------------------------------------- stepping
    def step(self) -> None:
        """One MuJoCo step under the terrain's contact laws; first a terrain step when one is due."""
        if self.data.time >= self._next_terrain_time - 1e-9:
            self.step_terrain()
        started = time.perf_counter()
        self.apply_contact()
        middle = time.perf_counter()
        mujoco.mj_step(self.model, self.data)
        self.timers.bridge_s += middle - started
        self.timers.mujoco_s += time.perf_counter() - middle
        self.timers.mujoco_steps += 1

    def step_terrain(self):
        """The terrain takes the geoms' poses and spins, steps, and hands back each contact law."""
        started = time.perf_counter()
        for name, g, coupling in zip(self.names, self.geoms, self.couplings):
            position, velocity, omega, orientation = self.geom_state(g)
            self.terrain.set_body_pose(name, position, orientation=orientation, angular_velocity=omega)
            coupling.observe(position)  # the state the coming law is about
        report = self.terrain.step()
        for coupling, body in zip(self.couplings, report.bodies):
            if body.law is not None:
                coupling.update(body.law)
        middle = time.perf_counter()
        if self._hfield is not None:
            self._hfield.write(report.changed_box)
        self.last_step, self.reports = report, report.bodies
        self._next_terrain_time += self.terrain.dt
        spent = middle - started
        self.timers.terrain_s += spent
        self.timers.terrain_step_s.append(spent)
        self.timers.bridge_s += time.perf_counter() - middle
        self.timers.terrain_steps += 1
        return report

    def apply_contact(self) -> None:
        """xfrc_applied of each coupled body: its geoms' law wrenches, moved to the body's CoM."""
        data = self.data
        xfrc = data.xfrc_applied
        xfrc[self._coupled_bodies] = 0.0
        for coupling, g, b in zip(self.couplings, self.geoms, self.bodies):
            mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_GEOM, g, self._velocity, 0)
            position = data.geom_xpos[g].copy()
            coupling.observe(position)
            force, torque = coupling.wrench(position, self._velocity[3:])
            if force.any():
                xfrc[b, :3] += force
                xfrc[b, 3:] += torque + np.cross(position - data.xipos[b], force)

    def geom_state(self, g: int):
        """(position, linear velocity, angular velocity, terrain-body orientation) of a geom."""
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_GEOM, g, self._velocity, 0)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.geom_xmat[g])
        if int(self.model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
            turned = np.empty(4)
            mujoco.mju_mulQuat(turned, quat, _GEOM_TO_BODY)
            quat = turned
        return (self.data.geom_xpos[g].copy(), self._velocity[3:].copy(), self._velocity[:3].copy(), quat)

    def heights_under(self, x, y) -> np.ndarray:
        """The hfield's heights at world (x, y), m (for tests and tools)."""
        if self._hfield is None:
            raise ValueError("the bridge writes no hfield")
        return self._hfield.heights_at(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))


def hfield_xml(terrain: TerrainWithHeights, name: str = "terrain", margin_m: float = 2.0) -> tuple[str, str]:
    """(asset, geom) MJCF for an hfield that carries the terrain: one vertex per grid node
    (nrow = size_y, ncol = size_x), its geom at the foot of an elevation range that holds the
    start heights with margin_m below and above (craters, berms)."""
    g = terrain.geometry
    xs, ys = g.node_xy()
    surface = terrain.surface
    z_low = float(surface.min()) - margin_m
    span = float(surface.max()) + margin_m - z_low
    asset = (f'<hfield name="{name}" nrow="{g.size_y}" ncol="{g.size_x}" '
             f'size="{0.5 * (xs[-1] - xs[0]):.9g} {0.5 * (ys[-1] - ys[0]):.9g} {span:.9g} 0.1"/>')
    geom = (f'<geom name="{name}" type="hfield" hfield="{name}" '
            f'pos="{0.5 * (xs[0] + xs[-1]):.9g} {0.5 * (ys[0] + ys[-1]):.9g} {z_low:.9g}"/>')
    return asset, geom


class _HeightField:
    """The terrain's node heights written into an hfield made by hfield_xml: vertex (r, c) is node
    (r, c), its elevation geom z + hfield_size[2] * data."""

    def __init__(self, model, data, name: str, terrain: TerrainWithHeights):
        self.terrain = terrain
        hid = model.hfield(name).id
        g = terrain.geometry
        nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
        geoms = [i for i in range(model.ngeom) if int(model.geom_type[i]) == int(mujoco.mjtGeom.mjGEOM_HFIELD)
                 and int(model.geom_dataid[i]) == hid]
        xs, ys = g.node_xy()
        if (nrow, ncol) != (g.size_y, g.size_x) or not geoms or not np.allclose(
                model.geom_pos[geoms[0], :2], (0.5 * (xs[0] + xs[-1]), 0.5 * (ys[0] + ys[-1]))):
            raise ValueError(f"hfield {name!r} does not match the terrain's grid (make it with hfield_xml)")
        self.z_low = float(model.geom_pos[geoms[0], 2])
        self.span = float(model.hfield_size[hid, 2])
        self.x0, self.y0, self.resolution = float(xs[0]), float(ys[0]), g.resolution
        adr = int(model.hfield_adr[hid])
        self.view = model.hfield_data[adr:adr + nrow * ncol].reshape(nrow, ncol)
        self.write(None, whole=True)
        mujoco.mj_forward(model, data)

    def write(self, box, whole: bool = False) -> None:
        surface = self.terrain.surface
        if whole:
            self.view[:] = np.clip((surface - self.z_low) / self.span, 0.0, 1.0)
            return
        if box is None:
            return
        r0, c0, r1, c1 = box
        part = surface[r0:r1 + 1, c0:c1 + 1]
        self.view[r0:r1 + 1, c0:c1 + 1] = np.clip((part - self.z_low) / self.span, 0.0, 1.0)

    def heights_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear between the hfield's vertices, m."""
        fx = (x - self.x0) / self.resolution
        fy = (y - self.y0) / self.resolution
        c = np.clip(np.floor(fx).astype(int), 0, self.view.shape[1] - 2)
        r = np.clip(np.floor(fy).astype(int), 0, self.view.shape[0] - 2)
        tx, ty = fx - c, fy - r
        v = self.view
        low = v[r, c] * (1 - tx) + v[r, c + 1] * tx
        high = v[r + 1, c] * (1 - tx) + v[r + 1, c + 1] * tx
        return self.z_low + self.span * (low * (1 - ty) + high * ty)
