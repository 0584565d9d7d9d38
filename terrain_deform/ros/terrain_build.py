"""The terrain a node's configuration describes: one grid, or a world the grid is a window over."""
from __future__ import annotations

import numpy as np

from ..core.elevation import is_raster
from ..core.persistence import load_initial_surface
from ..core.simulator import TerrainSimulator
from ..core.world import ElevationBase, FlatBase, TiledWorld, WorldExtent


def build_terrain(cfg, options: dict, log) -> tuple[TerrainSimulator, TiledWorld | None, np.ndarray]:
    """(simulator with cfg's bodies, world or None, initial heights) for a node's configuration
    (ros.params.NodeConfig); options go to the simulator. ValueError or OSError for a terrain
    that cannot be built (a bad surface file, a world that cannot be one)."""
    grid = cfg.grid
    world = build_world(cfg, options) if grid.world_size_x or grid.world_size_y else None
    if world is not None:
        sim = world.sim
        heights = np.asarray(sim.initial_heights)
    else:
        heights = load_initial_surface(cfg.geometry, grid.initial_surface, grid.height_scale,
                                       grid.hills_amplitude, (grid.crs_offset_x, grid.crs_offset_y),
                                       [tuple(b.position[:2]) for b in cfg.bodies], log)
        sim = TerrainSimulator(cfg.geometry, cfg.material, heights, **options)
    for body in cfg.bodies:
        sim.add_body(body)
    return sim, world, heights


def build_world(cfg, options: dict) -> TiledWorld:
    """The world grid.world_size_x x grid.world_size_y nodes, its corner at grid.origin, that the
    grid (size_x nodes square) is a window over, centred on the bodies' starts; its base 'flat' or
    an elevation model. ValueError for what cannot be one."""
    grid = cfg.grid
    if grid.size_x != grid.size_y:
        raise ValueError("a world's window is square: grid.size_x and grid.size_y must be equal")
    spec = grid.initial_surface
    base: FlatBase | ElevationBase
    if spec == "flat":
        base = FlatBase(0.0)
    elif is_raster(spec):
        base = ElevationBase(spec, (grid.crs_offset_x, grid.crs_offset_y), grid.height_scale,
                             [tuple(b.position[:2]) for b in cfg.bodies])
    else:
        raise ValueError(f"a world's grid.initial_surface is 'flat' or an elevation model, not {spec!r}")
    extent = WorldExtent(grid.world_size_x, grid.world_size_y, grid.resolution, grid.origin_x, grid.origin_y)
    starts = np.array([b.position[:2] for b in cfg.bodies]).reshape(-1, 2)
    centre = 0.5 * (starts.min(axis=0) + starts.max(axis=0)) if len(starts) else None
    return TiledWorld(extent, cfg.material, base, window_nodes=grid.size_x, tile_nodes=grid.world_tile_nodes,
                      centre=centre, **options)
