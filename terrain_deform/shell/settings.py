"""Every parameter of terrain_node, declared once (ROS-free).

Each group is a frozen dataclass whose fields are the parameters under one prefix; a field's
metadata says what it means, its range and whether it may change at run time. From these:
params.py declares the ROS parameters (descriptors with ranges and read-only flags) and reads
them back into these same classes; `python -m terrain_deform.shell.settings` writes
config/terrain.yaml and the table of docs/PARAMETERS.md; test_settings.py fails when either has
drifted from what is declared here.
"""
from __future__ import annotations

import dataclasses
import pathlib
import re
import sys
from dataclasses import dataclass, field

from ..core.grid import MAX_CELLS_PER_SIDE


@dataclass(frozen=True)
class Spec:
    description: str
    lo: float | None = None  # inclusive range of a number
    hi: float | None = None
    dynamic: bool = False  # may change while the node runs


def setting(default, description: str, lo=None, hi=None, dynamic: bool = False):
    spec = Spec(description, lo, hi, dynamic)
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


@dataclass(frozen=True)
class NodeSettings:
    frame_id: str = setting("map", "Terrain frame (ENU, metres): frame of every message in and out")
    material: str = setting("sand", "Material preset: mud, sand, wheat_field, asphalt, paper; "
                            "material_constants.<name> overrides one constant of it")
    optimise: bool = setting(True, "Bond lists rebuilt only when particles change, lazy BVH refits "
                             "(false: both every step)")
    particle_mass: float = setting(0.0, "Mass per particle, kg; 0: areal density x cell area", 0.0, 1e9)
    step_rate_hz: float = setting(60.0, "Simulation steps per second; each advances 1/step_rate_hz of sim time",
                                  1.0, 1000.0)
    heightmap_rate_hz: float = setting(5.0, "Most heightmap publications per second (only when changed): "
                                       "the changed sub-rectangle, or the full map when due", 0.0, 100.0,
                                       dynamic=True)
    heightmap_full_period_s: float = setting(1.0, "Least time between full heightmaps after the first (0: "
                                             "every publication); a new subscriber gets one at once",
                                             0.0, 3600.0, dynamic=True)
    mesh_rate_hz: float = setting(2.0, "Most mesh publications per second (changed tiles only)", 0.0, 100.0,
                                  dynamic=True)
    diagnostics_rate_hz: float = setting(1.0, "Diagnostics publications per second", 0.1, 100.0, dynamic=True)
    tf_lookup_delay_s: float = setting(0.05, "Bodies on tf take their pose from this long before the step time, so "
                                       "that transforms still in flight have arrived and poses are interpolated "
                                       "between samples rather than held at the newest, s", 0.0, 1.0, dynamic=True)
    lockstep: bool = setting(False, "A step waits until every kinematic body on a pose topic has a pose stamped "
                             "at the step's time (with use_sim_time: a client that owns /clock and "
                             "integrates the bodies gets the same run every time)")


@dataclass(frozen=True)
class GridSettings:
    size_x: int = setting(256, "Grid columns (nodes along +x)", 2, MAX_CELLS_PER_SIDE)
    size_y: int = setting(256, "Grid rows (nodes along +y)", 2, MAX_CELLS_PER_SIDE)
    resolution: float = setting(0.05, "Grid spacing, m", 1e-3, 1e3)
    origin_x: float = setting(0.0, "x of the corner of cell (0, 0), m", -1e12, 1e12)
    origin_y: float = setting(0.0, "y of the corner of cell (0, 0), m", -1e12, 1e12)
    initial_surface: str = setting("flat", "'flat', 'hills', a saved map directory (or its map.yaml), a .npy "
                                   "/ 16-bit greyscale .png height file, or an elevation model (.tif GeoTIFF, "
                                   "in a projected CRS in metres; read through rasterio, resampled bilinearly)")
    crs_offset_x: float = setting(0.0, "An elevation model's CRS easting at the terrain frame's x = 0, m",
                                  -1e12, 1e12)
    crs_offset_y: float = setting(0.0, "An elevation model's CRS northing at the terrain frame's y = 0, m",
                                  -1e12, 1e12)
    height_scale: float = setting(1.0, "Metres per unit of an initial-surface file", 1e-9, 1e6)
    hills_amplitude: float = setting(1.0, "Amplitude of the 'hills' surface, m", 0.0, 1e4)
    world_size_x: int = setting(0, "Nodes along +x of a world the grid is a window over (core.world: the window, "
                                "size_x nodes square, follows the bodies; origin_x is the world's corner); 0: the "
                                "grid is the whole terrain", 0, 1 << 20)
    world_size_y: int = setting(0, "Nodes along +y of such a world; 0: the grid is the whole terrain", 0, 1 << 20)
    world_tile_nodes: int = setting(64, "Nodes per side of the tiles a world keeps the ground it changed in (a "
                                    "multiple of 32 that divides size_x)", 32, 4096)


@dataclass(frozen=True)
class OutputSettings:
    window_frame: str = setting("", "On a world (grid.world_size_*): the tf frame (e.g. the robot's base_link) its "
                                "window follows, and with it every map, costmap and mesh (the window is the grid, "
                                "size_x x resolution square); '': the window follows the bodies")


@dataclass(frozen=True)
class MeshSettings:
    tile_cells: int = setting(32, "Decimated cells per mesh tile side", 2, 256)
    max_cells: int = setting(256, "The mesh is decimated to at most this many cells per side", 8, 4096)


@dataclass(frozen=True)
class Limits:
    max_tnt_mass_kg: float = setting(1.0e7, "Largest accepted charge, kg TNT", 1e-6, 1e12, dynamic=True)
    max_explosions_per_s: float = setting(2.0, "Accepted explosions per second (token bucket)", 0.01, 1000.0,
                                          dynamic=True)
    max_edits_per_s: float = setting(20.0, "Accepted terrain edits per second (~/modify and terrain_edits, token "
                                     "bucket)", 0.01, 1000.0, dynamic=True)
    max_height_queries: int = setting(1_000_000, "Most points in one get_heights request", 1, 100_000_000,
                                      dynamic=True)
    max_pose_jump_m: float = setting(50.0, "A kinematic pose further than this from the last is refused, m",
                                     1e-3, 1e9, dynamic=True)
    max_body_speed_mps: float = setting(30.0, "A kinematic pose implying a faster motion teleports the body "
                                        "(no swept contact, counted as teleported.<name>), m/s", 1e-3, 1e6,
                                        dynamic=True)
    max_charge_depth_m: float = setting(5.0, "Deepest accepted charge below the local ground, m", 0.0, 1e6,
                                        dynamic=True)
    max_future_stamp_s: float = setting(1.0, "A stamped pose or charge further ahead of the node clock than this "
                                        "is refused (as is a pose stamped before the last one; 0 stamps mean "
                                        "now), s", 0.0, 1e9, dynamic=True)
    max_tf_age_s: float = setting(0.25, "A body's tf chain with no sample this close to the step time is stale "
                                  "(rejected.stale_tf; the body holds its last pose), s", 0.0, 1e6, dynamic=True)
    # Fixed rules, not parameters.
    max_charge_height_m: float = 1000.0  # above the local ground
    charge_margin_m: float = 10.0  # how far outside the grid a charge may sit


@dataclass(frozen=True)
class TraversabilitySettings:
    """The terrain/traversability cost layer (an OccupancyGrid, 0 free ... 100 lethal)."""

    max_slope_deg: float = setting(30.0, "Slope of the footprint's best-fit plane beyond which a cell is lethal, "
                                   "deg", 0.1, 89.9, dynamic=True)
    max_step_m: float = setting(0.1, "Height jump within the footprint, beyond its plane, beyond which a cell is "
                                "lethal, m", 1e-3, 100.0, dynamic=True)
    footprint_radius_m: float = setting(0.3, "Half-width of the square window slope, step and roughness are "
                                        "measured over, m", 1e-3, 100.0, dynamic=True)
    period_s: float = setting(1.0, "Least time between traversability publications (only when the terrain "
                              "changed); 0: off", 0.0, 3600.0, dynamic=True)


@dataclass(frozen=True)
class PersistenceSettings:
    directory: str = setting("~/.ros/terrain_deform", "Maps are saved to and loaded from inside this directory "
                             "only (~/save, ~/load, autosave)")
    autosave_name: str = setting("autosave", "Map directory the autosave writes, inside persistence.directory")
    autosave_period_s: float = setting(0.0, "Seconds between background saves of the terrain; 0: off",
                                       0.0, 1e6, dynamic=True)


@dataclass(frozen=True)
class BodySettings:
    """Under bodies.<name>. for each name in bodies.names."""

    shape: str = setting("sphere", "'sphere' (radius), 'cylinder' (radius, width; axis along the body's y, as "
                         "ROS wheels), 'box' (size) or 'bucket' (size; an open box, its mouth along the body's x: "
                         "kinematic, it digs, holds and pours soil)")
    radius: float = setting(0.3, "Radius of a sphere or cylinder, m", 1e-3, 1e4)
    width: float = setting(0.2, "Width of a cylinder along its axis, m", 1e-3, 1e4)
    size: list = setting([0.3, 0.2, 0.1], "Edges of a box along the body's x, y, z, m")
    mass: float = setting(45.0, "Mass, kg", 1e-6, 1e12)
    mode: str = setting("dynamic", "'kinematic' (pose from bodies/<name>/pose or tf) or 'dynamic' (integrated)")
    frame: str = setting("", "tf frame of the body. Kinematic: the frame it follows (e.g. rover/wheel_fl), looked "
                         "up in the terrain frame through /tf and /tf_static each step ('': pose topics only). "
                         "Dynamic: the frame its odometry names and the node broadcasts on /tf ('': the body's name)")
    initial_position: list = setting([0.0, 0.0, 1.0], "Initial position [x, y, z], m, terrain frame")
    initial_velocity: list = setting([0.0, 0.0, 0.0], "Initial velocity [vx, vy, vz], m/s")
    restitution: float = setting(0.3, "Restitution of the contact (sets its damping)", 0.01, 1.0)
    blast_exposure: float = setting(1.0, "Share of the blast impulse the body receives", 0.0, 1.0)
    cutting: bool = setting(False, "A kinematic box that cuts (a blade): the soil above its lowest edge's path "
                            "goes ahead of it as a pile, and it meets the earthmoving equation's draught (buckets "
                            "always cut)")


GROUPS: dict[str, type] = {"": NodeSettings, "grid.": GridSettings, "outputs.": OutputSettings,
                           "mesh.": MeshSettings, "limits.": Limits,
                           "traversability.": TraversabilitySettings, "persistence.": PersistenceSettings}
BODY_NAMES = "bodies.names"
BODY_NAMES_DESCRIPTION = "Names of the rigid bodies, each configured under bodies.<name>"


def declared_fields(cls) -> list[dataclasses.Field]:
    """The fields of a group that are parameters (the others are fixed rules)."""
    return [f for f in dataclasses.fields(cls) if "spec" in f.metadata]


def default_of(f: dataclasses.Field):
    factory = f.default_factory
    return factory() if callable(factory) else f.default


def parameters():
    """(full name, default, Spec) of every parameter but bodies.names and the per-body ones."""
    for prefix, cls in GROUPS.items():
        for f in declared_fields(cls):
            yield prefix + f.name, default_of(f), f.metadata["spec"]


# ------------------------------------------------------------------ generated documents
EXAMPLE_BODY = "wheel"
EXAMPLE_BODY_VALUES = {"initial_position": [2.0, 6.4, 0.3], "initial_velocity": [1.0, 0.0, 0.0]}
YAML_HEADER = """\
# terrain_node parameters, every one with its default; written by `python -m terrain_deform.shell.settings`
# from terrain_deform/shell/settings.py (edit there). Units are SI; positions are in the terrain frame (ENU).
# Run: ros2 run terrain_deform terrain_node --ros-args --params-file config/terrain.yaml
# Parameters marked (run time) may be set while the node runs; the others are read at start.
# The key /** matches the node under any name and namespace (-r __ns:=/sim, -r __node:=...):
# rclpy matches a key against the node's fully qualified name, so `terrain_deform:` would only
# reach a node at /terrain_deform.
"""
# The parameters file's node key: rcl's wildcard for every node.
PARAMS_KEY = "/**"


def _yaml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"' if value == "" or re.search(r"[:#~\[\]{},]", value) else value
    if isinstance(value, list):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    return repr(value)


def _yaml_comment(spec: Spec) -> str:
    text = spec.description
    if spec.lo is not None:
        text += f" [{spec.lo:g}, {spec.hi:g}]"
    return text + (" (run time)" if spec.dynamic else "")


def yaml_text() -> str:
    """config/terrain.yaml: every parameter at its default, one example body."""
    lines = [YAML_HEADER.rstrip("\n"), f"{PARAMS_KEY}:", "  ros__parameters:"]
    nested: dict[str, list[str]] = {}
    for name, default, spec in parameters():
        group, _, key = name.rpartition(".")
        indent = "      " if group else "    "
        nested.setdefault(group, []).append(f"{indent}{key}: {_yaml_value(default)}  # {_yaml_comment(spec)}")
    for group, entries in nested.items():
        if group:
            lines.append(f"    {group}:")
        lines.extend(entries)
    lines += ["    bodies:", f"      names: [{EXAMPLE_BODY}]  # {BODY_NAMES_DESCRIPTION}", f"      {EXAMPLE_BODY}:"]
    for f in declared_fields(BodySettings):
        value = EXAMPLE_BODY_VALUES.get(f.name, default_of(f))
        lines.append(f"        {f.name}: {_yaml_value(value)}  # {_yaml_comment(f.metadata['spec'])}")
    return "\n".join(lines) + "\n"


def table_rows() -> str:
    """The parameter table of docs/PARAMETERS.md (between its markers)."""
    rows = ["| parameter | default | range | meaning |", "|---|---|---|---|"]
    for name, default, spec in [*parameters(),
                                *((f"bodies.<name>.{f.name}", default_of(f), f.metadata["spec"])
                                  for f in declared_fields(BodySettings))]:
        shown = _yaml_value(default)
        span = f"{spec.lo:g} … {spec.hi:g}" if spec.lo is not None else ""
        meaning = spec.description + (" (run time)" if spec.dynamic else "")
        rows.append(f"| `{name}` | `{shown}` | {span} | {meaning} |")
    rows.append(f"| `{BODY_NAMES}` | `[]` |  | {BODY_NAMES_DESCRIPTION} |")
    return "\n".join(rows)


TABLE_BEGIN = "<!-- parameters: begin (python -m terrain_deform.shell.settings) -->"
TABLE_END = "<!-- parameters: end -->"
PARAMETERS_DOC = "docs/PARAMETERS.md"


def with_table(text: str) -> str:
    """text with the generated table between its markers."""
    start = text.index(TABLE_BEGIN) + len(TABLE_BEGIN)
    end = text.index(TABLE_END)
    return text[:start] + "\n" + table_rows() + "\n" + text[end:]


def main(argv=None) -> int:
    """Write config/terrain.yaml and the parameter table of the repository at argv[0] (default: here)."""
    args = sys.argv[1:] if argv is None else argv
    root = pathlib.Path(args[0]) if args else pathlib.Path.cwd()
    (root / "config" / "terrain.yaml").write_text(yaml_text())
    table = root / PARAMETERS_DOC
    table.write_text(with_table(table.read_text()))
    print(f"wrote {root / 'config' / 'terrain.yaml'} and the parameter table of {table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
