"""A client that integrates a wheel's height itself from the terrain's contact report (two-way
coupling, as a robot simulator does), shared by the core tests, the node tests and
tools/coupling_report.py. The terrain holds the wheel as a kinematic body at the client's pose."""
from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.contact_law import ContactCoupling

GRAVITY = 9.81
RADIUS = 0.3
WIDTH = 0.2


@dataclass
class ClientRun:
    sinkage: np.ndarray  # m, below the undisturbed surface, at every client step
    force_z: np.ndarray  # N, the vertical contact force the terrain reported at every step
    drawbar_pull: float = float("nan")  # N, mean over the last third (driven runs)

    @property
    def settled(self) -> float:
        return float(np.mean(self.sinkage[-30:]))

    @property
    def overshoot(self) -> float:
        """Deepest sinkage beyond the settled one, m (>= 0)."""
        return max(float(self.sinkage.max()) - self.settled, 0.0)


def client_wheel(mass, delay, seconds=10.0, spacing=0.02, material="sand", law=True, slip=None, speed=0.5,
                 start_sinkage=0.0) -> ClientRun:
    """The wheel starts touching the surface at rest; each step the client moves it to its own
    pose and integrates the height from the report `delay` steps old: implicitly under that
    step's contact law (law=True, ContactLaw.implicit_velocity) or explicitly from its wrench
    (law=False: the bridge written the obvious way). With a slip, the client also drives it at
    `speed` and spins it at speed / (r (1 - slip)), as a rig does."""
    length = (speed * seconds + 1.2) if slip is not None else 1.6
    sim = TerrainSimulator(GridGeometry(int(round(length / spacing)), int(round(1.6 / spacing)), spacing),
                           material_preset(material))
    y = 0.8
    x = np.array([0.6 if slip is not None else 0.8, y, RADIUS - start_sinkage])
    v = np.zeros(3)
    spin = None
    if slip is not None:
        v[0] = speed
        spin = np.array([0.0, speed / (RADIUS * (1.0 - slip)), 0.0])
    sim.add_body(RigidBody("wheel", RADIUS, mass, mode="kinematic", shape="cylinder", width=WIDTH,
                           position=tuple(x)))
    reports = collections.deque(maxlen=delay + 1)
    coupling = ContactCoupling()
    sinkage, force_z, pull = [], [], []
    steps = int(round(seconds / sim.dt))
    angle = 0.0
    for k in range(steps):
        orientation = None
        if spin is not None:
            angle += spin[1] * sim.dt
            orientation = (np.cos(0.5 * angle), 0.0, np.sin(0.5 * angle), 0.0)
        sim.set_body_pose("wheel", tuple(x), orientation=orientation, angular_velocity=spin)
        report = sim.step().bodies[0]
        reports.append(report)
        used = reports[0]  # the oldest held: `delay` steps old once the queue is full
        if law:
            if used.law is not coupling.law:
                coupling.update(used.law)
            v = coupling.step(mass, x, v, sim.dt, external=(0.0, 0.0, -mass * GRAVITY), free=(False, False, True))
        else:
            v[2] += sim.dt * (used.force[2] / mass - GRAVITY)
        x = x + sim.dt * v
        sinkage.append(RADIUS - x[2])
        force_z.append(report.force[2])
        if k >= 2 * steps // 3:
            pull.append(report.force[0])
        if abs(x[2]) > 100.0:
            break
    return ClientRun(np.array(sinkage), np.array(force_z), float(np.mean(pull)) if pull else float("nan"))
