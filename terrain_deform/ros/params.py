"""The node's parameters: ROS declarations made from settings.py, and reading them back."""
from __future__ import annotations

from dataclasses import dataclass, fields

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.bodies import RigidBody
from ..core.grid import GridGeometry
from ..core.materials import Material, material_preset
from ..shell.settings import (
    BODY_NAMES,
    BODY_NAMES_DESCRIPTION,
    GROUPS,
    BodySettings,
    GridSettings,
    Limits,
    MeshSettings,
    NodeSettings,
    OutputSettings,
    PersistenceSettings,
    Spec,
    TraversabilitySettings,
    declared_fields,
    default_of,
    parameters,
)
from ..shell.tf_tree import strip_slash

BIG = 1.0e12
MATERIAL_FLOAT_FIELDS = [f.name for f in fields(Material) if f.type in ("float", float)]


def descriptor(spec: Spec, default) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.lo is not None and isinstance(default, bool):
        raise TypeError("a boolean parameter has no range")
    if spec.lo is None or spec.hi is None:
        return d
    if isinstance(default, int):
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    else:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    return d


def dynamic_parameters() -> dict[str, tuple]:
    """name: (default, descriptor) of the parameters that may change at run time."""
    return {name: (default, descriptor(spec, default)) for name, default, spec in parameters() if spec.dynamic}


@dataclass
class NodeConfig:
    node: NodeSettings
    grid: GridSettings
    outputs: OutputSettings
    mesh: MeshSettings
    persistence: PersistenceSettings
    traversability: TraversabilitySettings
    geometry: GridGeometry
    material: Material
    bodies: list[RigidBody]
    body_frames: dict[str, str]  # kinematic body name: the tf frame it follows, for those that have one
    # dynamic body name: its frame (bodies.<name>.frame, else its name), the child frame of its
    # odometry and of the transform the node broadcasts on /tf for it
    dynamic_frames: dict[str, str]

    @property
    def frame_id(self) -> str:
        return self.node.frame_id

    @property
    def particle_mass(self) -> float | None:
        return self.node.particle_mass if self.node.particle_mass > 0.0 else None


def read_group(node: Node, cls, prefix: str):
    """An instance of a settings group with the node's current values."""
    values = {}
    for f in declared_fields(cls):
        value = node.get_parameter(prefix + f.name).value
        default = default_of(f)
        values[f.name] = type(default)(value) if not isinstance(default, list) else [float(v) for v in value]
    return cls(**values)


def declare_all(node: Node) -> NodeConfig:
    """Declare every parameter (overrides and params files apply) and read the static ones."""
    for name, default, spec in parameters():
        node.declare_parameter(name, default, descriptor(spec, default))
    node.declare_parameter(BODY_NAMES, Parameter.Type.STRING_ARRAY,
                           ParameterDescriptor(description=BODY_NAMES_DESCRIPTION, read_only=True))
    settings = {prefix: read_group(node, cls, prefix) for prefix, cls in GROUPS.items()}
    preset = material_preset(settings[""].material)
    overrides = {}
    for field_name in MATERIAL_FLOAT_FIELDS:
        default = float(getattr(preset, field_name))
        spec = Spec(f"Material constant {field_name} (default: the preset's)", 0.0, BIG)
        node.declare_parameter(f"material_constants.{field_name}", default, descriptor(spec, default))
        chosen = float(node.get_parameter(f"material_constants.{field_name}").value)
        if chosen != default:
            overrides[field_name] = chosen
    material = preset.with_overrides(**overrides) if overrides else preset
    grid = settings["grid."]
    geometry = GridGeometry(grid.size_x, grid.size_y, grid.resolution, grid.origin_x, grid.origin_y)
    names = node.get_parameter_or(BODY_NAMES, Parameter(BODY_NAMES, value=[])).value or []
    bodies, frames, dynamic_frames = [], {}, {}
    for name in names:
        prefix = f"bodies.{name}."
        for f in declared_fields(BodySettings):
            default = default_of(f)
            node.declare_parameter(prefix + f.name, default, descriptor(f.metadata["spec"], default))
        b = read_group(node, BodySettings, prefix)
        if b.mode not in ("kinematic", "dynamic"):
            raise ValueError(f"{prefix}mode must be 'kinematic' or 'dynamic', got {b.mode!r}")
        frame = strip_slash(b.frame)  # as tf2 stores frame ids
        if b.mode == "dynamic":
            dynamic_frames[name] = frame or name
        elif frame:
            frames[name] = frame
        bodies.append(RigidBody(name=name, radius=b.radius, mass=b.mass, mode=b.mode, shape=b.shape,
                                width=b.width, size=tuple(b.size), position=tuple(b.initial_position),
                                velocity=tuple(b.initial_velocity), restitution=b.restitution,
                                blast_exposure=b.blast_exposure, cutting=b.cutting))
    return NodeConfig(node=settings[""], grid=grid, outputs=settings["outputs."], mesh=settings["mesh."],
                      persistence=settings["persistence."],
                      traversability=settings["traversability."], geometry=geometry, material=material,
                      bodies=bodies, body_frames=frames, dynamic_frames=dynamic_frames)


def read_limits(node: Node) -> Limits:
    return read_group(node, Limits, "limits.")


def read_traversability(node: Node) -> TraversabilitySettings:
    return read_group(node, TraversabilitySettings, "traversability.")


__all__ = ["Limits", "NodeConfig", "declare_all", "descriptor", "dynamic_parameters", "read_limits",
           "read_traversability"]
