"""The node's parameters: declarations with descriptors, and reading them into core objects."""
from __future__ import annotations

from dataclasses import dataclass, fields

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from .core.bodies import SphereBody
from .core.grid import MAX_CELLS_PER_SIDE, GridGeometry
from .core.materials import Material, material_preset
from .input_guard import Limits

BIG = 1.0e12


def _float(description: str, lo: float = -BIG, hi: float = BIG, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)])


def _int(description: str, lo: int, hi: int, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi), step=1)])


def _text(description: str, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only)


# name: (default, descriptor). Grid geometry and the material are fixed for a node's life.
STATIC_PARAMETERS = {
    "frame_id": ("map", _text("Terrain frame (ENU, metres): frame of every message in and out", True)),
    "grid.size_x": (256, _int("Grid columns (nodes along +x)", 2, MAX_CELLS_PER_SIDE, True)),
    "grid.size_y": (256, _int("Grid rows (nodes along +y)", 2, MAX_CELLS_PER_SIDE, True)),
    "grid.resolution": (0.05, _float("Grid spacing, m", 1e-3, 1e3, True)),
    "grid.origin_x": (0.0, _float("x of the corner of cell (0, 0), m", read_only=True)),
    "grid.origin_y": (0.0, _float("y of the corner of cell (0, 0), m", read_only=True)),
    "grid.initial_surface": ("flat", _text("'flat', 'hills', or a .npy / 16-bit .png height file", True)),
    "grid.height_scale": (1.0, _float("Metres per unit of an initial-surface file", 1e-9, 1e6, True)),
    "grid.hills_amplitude": (1.0, _float("Amplitude of the 'hills' surface, m", 0.0, 1e4, True)),
    "material": ("sand", _text("Material preset: mud, sand, wheat_field, asphalt", True)),
    "optimise": (True, _text("Bond lists rebuilt only when particles change, lazy BVH refits (false: every step)", True)),
    "particle_mass": (0.0, _float("Mass per particle, kg; 0: areal density x cell area", 0.0, 1e9, True)),
    "bodies.names": (Parameter.Type.STRING_ARRAY, _text("Names of the rigid spheres, each configured under bodies.<name>", True)),
    "mesh.tile_cells": (32, _int("Decimated cells per mesh tile side", 2, 256, True)),
    "step_rate_hz": (60.0, _float("Simulation steps per second; each advances 1/step_rate_hz of sim time", 1.0, 1000.0, True)),
    "mesh.max_cells": (256, _int("The mesh is decimated to at most this many cells per side", 8, 4096, True)),
    "persistence.directory": ("~/.ros/terrain_deform", _text("Maps are saved to and loaded from inside this "
                                                           "directory only (~/save, ~/load, autosave)", True)),
    "persistence.autosave_name": ("autosave", _text("Map directory the autosave writes, inside "
                                                    "persistence.directory", True)),
}

DYNAMIC_PARAMETERS = {
    "heightmap_rate_hz": (5.0, _float("Most heightmap publications per second (only when changed)", 0.0, 100.0)),
    "mesh_rate_hz": (2.0, _float("Most mesh publications per second (changed tiles only)", 0.0, 100.0)),
    "diagnostics_rate_hz": (1.0, _float("Diagnostics publications per second", 0.1, 100.0)),
    "limits.max_tnt_mass_kg": (1.0e7, _float("Largest accepted charge, kg TNT", 1e-6, 1e12)),
    "limits.max_explosions_per_s": (2.0, _float("Accepted explosions per second (token bucket)", 0.01, 1000.0)),
    "limits.max_height_queries": (1_000_000, _int("Most points in one get_heights request", 1, 100_000_000)),
    "limits.max_pose_jump_m": (50.0, _float("A kinematic pose further than this from the last is refused, m", 1e-3, 1e9)),
    "limits.max_body_speed_mps": (30.0, _float("A kinematic pose implying a faster motion teleports the body "
                                               "(no swept contact), m/s", 1e-3, 1e6)),
    "limits.max_charge_depth_m": (5.0, _float("Deepest accepted charge below the local ground, m", 0.0, 1e6)),
    "limits.max_future_stamp_s": (1.0, _float("A stamped pose or charge further ahead of the node clock than this "
                                              "is refused, s", 0.0, 1e9)),
    "persistence.autosave_period_s": (0.0, _float("Seconds between background saves of the terrain; 0: off",
                                                  0.0, 1e6)),
}

BODY_PARAMETERS = {
    "radius": (0.3, _float("Sphere radius, m", 1e-3, 1e4, True)),
    "mass": (45.0, _float("Mass, kg", 1e-6, 1e12, True)),
    "mode": ("dynamic", _text("'kinematic' (pose from bodies/<name>/pose) or 'dynamic' (integrated)", True)),
    "initial_position": ([0.0, 0.0, 1.0], _text("Initial position [x, y, z], m, terrain frame", True)),
    "initial_velocity": ([0.0, 0.0, 0.0], _text("Initial velocity [vx, vy, vz], m/s", True)),
    "restitution": (0.3, _float("Restitution of the contact (sets its damping)", 0.01, 1.0, True)),
    "blast_exposure": (1.0, _float("Share of the blast impulse the body receives", 0.0, 1.0, True)),
}

MATERIAL_FLOAT_FIELDS = [f.name for f in fields(Material) if f.type in ("float", float)]


@dataclass
class NodeConfig:
    frame_id: str
    geometry: GridGeometry
    initial_surface: str
    height_scale: float
    hills_amplitude: float
    material: Material
    optimise: bool
    particle_mass: float | None
    bodies: list[SphereBody]
    tile_cells: int
    max_cells: int


def declare_all(node: Node) -> NodeConfig:
    """Declare every parameter (overrides and params files apply) and read the static ones."""
    for name, (default, descriptor) in {**STATIC_PARAMETERS, **DYNAMIC_PARAMETERS}.items():
        node.declare_parameter(name, default, descriptor)
    value = lambda name: node.get_parameter(name).value  # noqa: E731
    preset = material_preset(value("material"))
    overrides = {}
    for field_name in MATERIAL_FLOAT_FIELDS:
        default = float(getattr(preset, field_name))
        node.declare_parameter(f"material_constants.{field_name}", default,
                               _float(f"Material constant {field_name} (default: the preset's)", 0.0, BIG, True))
        chosen = float(value(f"material_constants.{field_name}"))
        if chosen != default:
            overrides[field_name] = chosen
    material = preset.with_overrides(**overrides) if overrides else preset
    geometry = GridGeometry(int(value("grid.size_x")), int(value("grid.size_y")),
                            float(value("grid.resolution")), float(value("grid.origin_x")),
                            float(value("grid.origin_y")))
    names = node.get_parameter_or("bodies.names", Parameter("bodies.names", value=[])).value or []
    bodies = []
    for name in names:
        for key, (default, descriptor) in BODY_PARAMETERS.items():
            node.declare_parameter(f"bodies.{name}.{key}", default, descriptor)
        b = lambda key: node.get_parameter(f"bodies.{name}.{key}").value  # noqa: E731
        bodies.append(SphereBody(name=name, radius=float(b("radius")), mass=float(b("mass")),
                                 mode=str(b("mode")), position=tuple(float(v) for v in b("initial_position")),
                                 velocity=tuple(float(v) for v in b("initial_velocity")),
                                 restitution=float(b("restitution")),
                                 blast_exposure=float(b("blast_exposure"))))
    mass = float(value("particle_mass"))
    return NodeConfig(
        frame_id=str(value("frame_id")), geometry=geometry,
        initial_surface=str(value("grid.initial_surface")), height_scale=float(value("grid.height_scale")),
        hills_amplitude=float(value("grid.hills_amplitude")), material=material,
        optimise=bool(value("optimise")), particle_mass=mass if mass > 0.0 else None, bodies=bodies,
        tile_cells=int(value("mesh.tile_cells")), max_cells=int(value("mesh.max_cells")))


def read_limits(node: Node) -> Limits:
    v = lambda name: node.get_parameter(name).value  # noqa: E731
    return Limits(max_tnt_mass_kg=float(v("limits.max_tnt_mass_kg")),
                  max_explosions_per_s=float(v("limits.max_explosions_per_s")),
                  max_height_queries=int(v("limits.max_height_queries")),
                  max_pose_jump_m=float(v("limits.max_pose_jump_m")),
                  max_body_speed_mps=float(v("limits.max_body_speed_mps")),
                  max_charge_depth_m=float(v("limits.max_charge_depth_m")),
                  max_future_stamp_s=float(v("limits.max_future_stamp_s")))
