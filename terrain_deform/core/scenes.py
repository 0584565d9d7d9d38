"""The paper's demonstration scene (§4): a rolling 45 kg sphere and a falling 5000 t bomb.

Scale (docs/MODEL.md, "The paper's scene"): 2808 triangles are a 37 x 40 node grid; at 8 m
spacing the terrain is 288 m x 312 m, room for the 122 m crater of eq. 10 and the sphere's path
beside it. The paper's sphere radius "75 m" cannot belong to a 45 kg body on such a terrain; we
read it as 7.5 m, about one grid cell. Particles weigh the paper's 1.0 kg with e0 = 300 J at the
grid's own spacing, m = 2, n = 4; the support and bearing constants, which the paper does not
have, are scaled to those light particles.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bodies import RigidBody
from .grid import GridGeometry
from .materials import material_preset
from .model import GRAVITY
from .simulator import TerrainSimulator

PAPER_GRID = GridGeometry(size_x=37, size_y=40, resolution=8.0)
PAPER_TNT_KG = 5.0e6
PAPER_DT = 1.0 / 60.0

PAPER_MATERIAL = material_preset("paper")

SPHERE_START = (30.0, 110.0, 7.5)
SPHERE_VELOCITY = (14.0, 0.0, 0.0)
BOMB_START = (120.0, 160.0, 60.0)
BOMB_RADIUS = 1.0


@dataclass
class FallingBomb:
    """A charge falling under gravity (RK4, as the paper integrates its bomb) that detonates
    when its lowest point reaches the terrain."""

    position: np.ndarray
    velocity: np.ndarray
    radius: float
    tnt_mass_kg: float
    exploded: bool = False

    def advance(self, dt: float) -> None:
        def deriv(state):
            return np.concatenate([state[3:], [0.0, 0.0, -GRAVITY]])

        s = np.concatenate([self.position, self.velocity])
        k1 = deriv(s)
        k2 = deriv(s + 0.5 * dt * k1)
        k3 = deriv(s + 0.5 * dt * k2)
        k4 = deriv(s + dt * k3)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.position, self.velocity = s[:3], s[3:]

    def touches(self, sim: TerrainSimulator) -> bool:
        ground = sim.heights_at(self.position[:1], self.position[1:2])[0][0]
        return bool(np.isfinite(ground) and self.position[2] - self.radius <= ground)


def paper_simulator(optimise: bool = True) -> TerrainSimulator:
    sim = TerrainSimulator(PAPER_GRID, PAPER_MATERIAL, dt=PAPER_DT, particle_mass=1.0,
                           optimise=optimise)
    sim.add_body(RigidBody("sphere", radius=7.5, mass=45.0, mode="dynamic",
                            position=SPHERE_START, velocity=SPHERE_VELOCITY, blast_exposure=0.0))
    return sim


@dataclass
class SceneRun:
    sim: TerrainSimulator
    times: list = field(default_factory=list)
    sphere: list = field(default_factory=list)  # positions
    bomb: list = field(default_factory=list)
    detonated_at: float | None = None
    predicted_width: float = 0.0

    def heading_deg(self, start: int, stop: int) -> float:
        p = np.asarray(self.sphere)
        d = p[stop] - p[start]
        return float(np.degrees(np.arctan2(d[1], d[0])))


def run_paper_scene(seconds: float = 8.0, with_bomb: bool = True, optimise: bool = True,
                    on_step=None) -> SceneRun:
    sim = paper_simulator(optimise)
    bomb = FallingBomb(np.array(BOMB_START), np.zeros(3), BOMB_RADIUS, PAPER_TNT_KG)
    run = SceneRun(sim=sim)
    for _ in range(int(round(seconds / sim.dt))):
        if with_bomb and not bomb.exploded:
            bomb.advance(sim.dt)
            if bomb.touches(sim):
                run.predicted_width, _ = sim.explode(bomb.position, bomb.tnt_mass_kg)
                bomb.exploded = True
                run.detonated_at = sim.time
        report = sim.step()
        run.times.append(sim.time)
        run.sphere.append(report.bodies[0].position.copy())
        run.bomb.append(bomb.position.copy())
        if on_step is not None:
            on_step(sim, report, bomb)
    return run


# Many wheels: rig cylinders r 0.3 m, b 0.2 m, 50 kg, rolling at 1 m/s on sand, 2.5 m apart in
# a square pattern (far enough apart to share no particle).
WHEEL_RADIUS, WHEEL_WIDTH, WHEEL_MASS, WHEEL_SPEED, WHEEL_SPACING_M = 0.3, 0.2, 50.0, 1.0, 2.5


def wheel_square(wheels: int, cells: int = 2048, resolution: float = 0.02, material: str = "sand",
                 optimise: bool = True) -> TerrainSimulator:
    """`wheels` rig wheels on a cells x cells grid, started at their Bekker sinkage."""
    from .materials import rigid_wheel_sinkage_closed_form
    sim = TerrainSimulator(GridGeometry(cells, cells, resolution), material_preset(material), optimise=optimise)
    sinkage = rigid_wheel_sinkage_closed_form(material, WHEEL_MASS * GRAVITY, 2 * WHEEL_RADIUS, WHEEL_WIDTH)
    side = int(np.ceil(np.sqrt(wheels)))
    for k in range(wheels):
        position = (1.0 + WHEEL_SPACING_M * (k % side), 1.0 + WHEEL_SPACING_M * (k // side), WHEEL_RADIUS - sinkage)
        sim.add_body(RigidBody(f"wheel{k}", WHEEL_RADIUS, WHEEL_MASS, mode="rig", shape="cylinder", width=WHEEL_WIDTH,
                               position=position))
        sim.place_body(f"wheel{k}", position, (WHEEL_SPEED, 0.0, 0.0),
                       angular_velocity=(0.0, WHEEL_SPEED / WHEEL_RADIUS, 0.0))
    return sim
