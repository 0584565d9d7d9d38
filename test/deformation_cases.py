"""A body pressed into the terrain, moved along a path and lifted off, as a user drives one: the
scenario behind the large-deformation sweep (test_large_deformation.py)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset

MOVE_S = 0.6  # seconds of motion at depth
SETTLE_S = 2.0  # after the body has left
PRESS_SPEED = 1.0  # m/s
IMPACT_S = 0.1


@dataclass
class DragResult:
    change: np.ndarray  # settled heights minus initial, (rows, cols)
    distance_to_path: np.ndarray  # m, horizontal distance of each node to the body's path
    lowest_point: float  # lowest point the body reached, m (initial surface at 0)
    free_after: int
    kinetic_energy: np.ndarray  # J per step after the body left
    sim: TerrainSimulator


def _path(speed, turning, n_steps, dt):
    """Centre xy per step: a straight line along +x, or a quarter turn of radius 1 m."""
    s = speed * dt * np.arange(1, n_steps + 1)
    if not turning:
        return np.stack([s, np.zeros_like(s)], axis=1)
    turn_radius = 1.0
    angle = s / turn_radius
    return np.stack([turn_radius * np.sin(angle), turn_radius * (1.0 - np.cos(angle))], axis=1)


def drag(material, spacing, depth_cells, speed, turning=False, radius=0.3, dynamic=False):
    depth = depth_cells * spacing
    dt = 1.0 / 60.0
    n_steps = int(round(MOVE_S / dt))
    path = _path(speed, turning, n_steps, dt)
    margin = 2.5 * radius + 4 * spacing
    lo = path.min(axis=0) - margin
    hi = path.max(axis=0) + margin
    cols = int(math.ceil((hi[0] - lo[0]) / spacing)) + 1
    rows = int(math.ceil((hi[1] - lo[1]) / spacing)) + 1
    geometry = GridGeometry(cols, rows, spacing, origin_x=lo[0] - 0.5 * spacing, origin_y=lo[1] - 0.5 * spacing)
    sim = TerrainSimulator(geometry, material_preset(material), dt=dt)
    mass = 45.0 * (radius / 0.3) ** 3
    z = radius - depth
    if dynamic:
        # Touching down at the speed that would take it to the depth in IMPACT_S, moving along x.
        sim.add_body(RigidBody("body", radius, mass, mode="dynamic", position=(0.0, 0.0, radius),
                                velocity=(speed, 0.0, -depth / IMPACT_S)))
        if turning:  # spinning about the vertical while it ploughs
            sim.body_arrays.omega[0] = (0.0, 0.0, speed / 1.0)
    else:
        start = radius + spacing
        sim.add_body(RigidBody("body", radius, mass, mode="kinematic", position=(0.0, 0.0, start)))
        # Pressed in as a stack lowers a wheel, at PRESS_SPEED.
        n_press = max(1, int(math.ceil((start - z) / (PRESS_SPEED * dt))))
        for k in range(1, n_press + 1):
            sim.set_body_pose("body", (0.0, 0.0, start + (z - start) * k / n_press))
            sim.step()
    centres = [sim.body_positions[0].copy()]
    for k in range(n_steps):
        if not dynamic:
            sim.set_body_pose("body", (path[k, 0], path[k, 1], z))
        sim.step()
        centres.append(sim.body_positions[0].copy())
    centres = np.array(centres)
    # The body leaves: lifted clear (kinematic) or taken out of the scene (dynamic).
    if dynamic:
        sim.place_body("body", (centres[-1, 0], centres[-1, 1], 50.0))
    else:
        sim.set_body_pose("body", (centres[-1, 0], centres[-1, 1], radius + 3 * depth + 0.5))
        sim.step()
    energy = []
    for _ in range(int(round(SETTLE_S / dt))):
        sim.step()
        free = sim.particles.free
        energy.append(0.5 * float(np.sum(sim.particles.mass[free] * np.sum(sim.particles.vel[free] ** 2, axis=1))))
    xs, ys = geometry.node_xy()
    gx, gy = np.meshgrid(xs, ys)
    nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)
    distance = np.full(len(nodes), np.inf)
    for a, b in zip(centres[:-1, :2], centres[1:, :2]):
        ab = b - a
        t = np.clip(((nodes - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        distance = np.minimum(distance, np.linalg.norm(nodes - a - t[:, None] * ab, axis=1))
    return DragResult(sim.surface - sim.initial_heights, distance.reshape(gx.shape),
                      float(centres[:, 2].min() - radius), int(sim.particles.free.sum()), np.array(energy), sim)
