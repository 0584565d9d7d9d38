"""Compile (or load from numba's cache) every kernel before the first real step."""
from __future__ import annotations

from .bodies import RigidBody
from .grid import GridGeometry
from .materials import material_preset
from .simulator import TerrainSimulator
from .traversability import TraversabilityMap


def warm_up() -> None:
    """A tiny scene that takes every code path: contact (cell samples under the small body, node
    samples under the large one), Euler, a blast patch through RK4, ejecta and slope relaxation,
    the traversability costs of what that left and a read of the contact pressures."""
    sim = TerrainSimulator(GridGeometry(16, 16, 0.1), material_preset("sand"))
    sim.add_body(RigidBody("warmup", 0.2, 10.0, position=(0.8, 0.8, 0.2), velocity=(0.5, 0.0, 0.0)))
    sim.add_body(RigidBody("warmup_large", 0.35, 10.0, position=(0.4, 1.2, 0.35)))
    sim.step()
    sim.explode((0.5, 0.5, 0.0), 0.01)
    for _ in range(200):
        sim.step()
        if not sim.blasts:
            break
    TraversabilityMap(sim.geometry).update(sim.surface)
    sim.contact_pressure((0, 0, 3, 3))  # the GridMap's sinkage_load layer
