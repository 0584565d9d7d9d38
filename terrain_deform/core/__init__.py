"""The ROS-free physics core: height grid, surface particles, explosions and rigid bodies.

The public names load on first use, so that importing a light module (core.grid, core.bodies)
compiles and loads no kernel.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

_PUBLIC = {
    "BodyReport": "bodies", "RigidBody": "bodies",
    "Blast": "explosion", "crater_width": "explosion", "total_pressure": "explosion",
    "GridGeometry": "grid", "load_surface": "grid",
    "PRESETS": "materials", "Material": "materials", "material_preset": "materials",
    "StepReport": "simulator", "TerrainSimulator": "simulator",
}
__all__ = [
    "Blast", "BodyReport", "GridGeometry", "Material", "PRESETS", "RigidBody", "StepReport",
    "TerrainSimulator", "crater_width", "load_surface", "material_preset", "total_pressure",
]

if TYPE_CHECKING:
    from .bodies import BodyReport, RigidBody
    from .explosion import Blast, crater_width, total_pressure
    from .grid import GridGeometry, load_surface
    from .materials import PRESETS, Material, material_preset
    from .simulator import StepReport, TerrainSimulator


def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
