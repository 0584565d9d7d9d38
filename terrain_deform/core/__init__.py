"""The ROS-free physics core: height grid, surface particles, explosions and rigid spheres."""
from .bodies import BodyReport, RigidBody
from .explosion import Blast, crater_width, total_pressure
from .grid import GridGeometry, load_surface
from .materials import PRESETS, Material, material_preset
from .simulator import StepReport, TerrainSimulator

__all__ = [
    "Blast", "BodyReport", "GridGeometry", "Material", "PRESETS", "RigidBody", "StepReport",
    "TerrainSimulator", "crater_width", "load_surface", "material_preset", "total_pressure",
]
