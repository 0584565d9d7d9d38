"""Terramechanics rigs shared by the tests and tools/terramechanics_report.py: a bevameter plate,
a wheel at rest, a driven wheel at a set slip, passes of a wheel over the same ground."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.materials import rigid_wheel_sinkage_closed_form

PLATE_THICKNESS = 0.04


def bekker_pressure(material: str, width: float, sinkage):
    m = material_preset(material)
    return m.bekker_modulus(width) * np.power(np.maximum(sinkage, 0.0), m.bekker_n)


def _plate_sim(material, width, spacing):
    cells = int(round((width + 0.6) / spacing))
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material))
    centre = 0.5 * cells * spacing
    sim.add_body(RigidBody("plate", 0.1, 100.0, mode="kinematic", shape="box",
                           size=(width, width, PLATE_THICKNESS), position=(centre, centre, 0.5 * PLATE_THICKNESS)))
    return sim, centre


def plate_test(material, width, spacing, path, speed=0.02, hold_s=0.3):
    """Press a square plate along a path of sinkages (m, below the undisturbed surface) at
    `speed`, holding it at each one for hold_s so that the soil's damping has let go (a
    bevameter's quasi-static curve). Returns (sinkage, pressure) at every step and the pressure
    held at each point of the path."""
    sim, centre = _plate_sim(material, width, spacing)
    z_now = 0.0
    sinkages, pressures, held = [], [], []

    def step():
        sim.set_body_pose("plate", (centre, centre, 0.5 * PLATE_THICKNESS - z_now))
        sinkages.append(z_now)
        pressures.append(sim.step().bodies[0].force[2] / (width * width))

    for target in path:
        while abs(target - z_now) > 1e-12:
            z_now += float(np.clip(target - z_now, -speed * sim.dt, speed * sim.dt))
            step()
        for _ in range(int(hold_s / sim.dt)):
            step()
        held.append(float(np.mean(pressures[-5:])))
    return np.array(sinkages), np.array(pressures), np.array(held)


def wheel(name="wheel", radius=0.3, width=0.2, load=500.0, mode="rig", position=(0.0, 0.0, 0.3)):
    return RigidBody(name, radius, load / 9.81, mode=mode, shape="cylinder", width=width, position=position)


def wheel_at_rest(material="sand", spacing=0.02, radius=0.3, width=0.2, load=500.0, seconds=2.0, max_substep=None):
    """A wheel lowered onto the soil with only its height free; its settled sinkage (m)."""
    cells = int(round(1.6 / spacing))
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material), max_substep=max_substep)
    c = 0.5 * cells * spacing
    sim.add_body(wheel(radius=radius, width=width, load=load, position=(c, c, radius)))
    for _ in range(int(seconds / sim.dt)):
        report = sim.step().bodies[0]
    return report.sinkage, sim


@dataclass
class DrivenWheel:
    slip: float
    drawbar_pull: float  # N, mean soil force on the wheel along its travel
    torque: float  # N m, mean soil torque about the axle (against the drive when positive slip)
    sinkage: float
    load: float  # N, mean vertical soil force


def driven_wheel(slip, material="sand", spacing=0.02, radius=0.3, width=0.2, load=500.0, speed=0.5,
                 seconds=3.0) -> DrivenWheel:
    """A rig drives the wheel forward at `speed` and spins it at speed / (r (1 - slip)), its
    height free; the soil's force on it averaged over the last third of the run."""
    length = speed * seconds + 1.2
    sim = TerrainSimulator(GridGeometry(int(round(length / spacing)), int(round(1.0 / spacing)), spacing),
                           material_preset(material))
    sinkage = rigid_wheel_sinkage_closed_form(material, load, 2 * radius, width)
    start = (0.6, 0.5, radius - sinkage)
    sim.add_body(wheel(radius=radius, width=width, load=load, position=start))
    omega = speed / (radius * (1.0 - slip))
    sim.place_body("wheel", start, (speed, 0.0, 0.0), angular_velocity=(0.0, omega, 0.0))
    steps = int(seconds / sim.dt)
    records = []
    for k in range(steps):
        report = sim.step().bodies[0]
        if k >= 2 * steps // 3:
            records.append((report.force[0], report.torque[1], report.sinkage, report.force[2]))
    fx, ty, z, fz = np.mean(records, axis=0)
    return DrivenWheel(slip, float(fx), float(ty), float(z), float(fz))


@dataclass
class WheelClosedForm:
    sinkage: float  # m, z0
    contact_length: float  # m, r acos(1 - z0 / r)
    thrust: float  # N
    resistance: float  # N, compaction resistance
    drawbar_pull: float  # N, thrust - resistance


def rigid_wheel_closed_form(slip, material="sand", radius=0.3, width=0.2, load=500.0) -> WheelClosedForm:
    """Wong's rigid wheel: thrust (A c + W tan phi)(1 - K'/(s l)(1 - exp(-s l / K'))) over the
    contact length l = r acos(1 - z0 / r), less the compaction resistance
    b (k_c / b + k_phi) z0^(n+1) / (n+1). Wong's shear displacement j = s x follows a point of
    the rim; a soil column, which carries the shear here (as the nodes of Chrono's SCM do), is
    passed by the rim at the slip velocity for the time the contact takes to pass it and sees
    j = s x / (1 - s): K' = K (1 - s) (docs/MODEL.md, "Shear and slip")."""
    m = material_preset(material)
    z0 = rigid_wheel_sinkage_closed_form(material, load, 2 * radius, width)
    length = radius * math.acos(1.0 - z0 / radius)
    k = m.shear_modulus_k_m * (1.0 - slip)
    shear = 1.0 - k / (slip * length) * (1.0 - math.exp(-slip * length / k)) if slip > 0 else 0.0
    thrust = (width * length * m.cohesion_pa + load * math.tan(math.radians(m.friction_angle_deg))) * shear
    n = m.bekker_n
    resistance = width * m.bekker_modulus(width) * z0 ** (n + 1.0) / (n + 1.0)
    return WheelClosedForm(z0, length, thrust, resistance, thrust - resistance)
