"""The terrain's map topics: the HeightMap and its updates, the GridMap and its updates, the
traversability costmap and the mesh tiles. Each is published on its own schedule from what
changed (a step's or an edit's node box): the heightmap and GridMap as shell.schedule.MapSchedule
decides, the costs recomputed around what changed, the mesh tiles that changed. The node owns one
and tells it what changed and when to look."""
from __future__ import annotations

import math
import time

import numpy as np
from nav_msgs.msg import OccupancyGrid
from terrain_deform_msgs.msg import HeightMap, HeightMapUpdate
from visualization_msgs.msg import MarkerArray

from ..core.grid import add_box
from ..core.simulator import TerrainSimulator
from ..core.traversability import TraversabilityMap
from ..shell.schedule import MapSchedule
from ..shell.stats import StepStats
from . import convert
from .qos import LATCHED, STREAM

MESH_TILES_PER_MESSAGE = 8  # about 2 MB at 32 x 32 cells a tile


class MapOutputs:
    def __init__(self, node, sim: TerrainSimulator, heights: np.ndarray, stats: StepStats):
        """node: the TerrainShell whose publishers, parameters and clock these are; heights the
        initial ones (they set the mesh's colour range)."""
        self._node = node
        self._config = cfg = node.config
        self._sim = sim
        self._stats = stats
        span = float(heights.max() - heights.min())
        self._z_range = (float(heights.min()) - max(1.0, 0.5 * span), float(heights.max()) + 0.1 * max(span, 1.0))
        self.tiler = convert.MeshTiler(sim.geometry, cfg.mesh.tile_cells, cfg.mesh.max_cells)
        self.heightmap_pub = node._publisher(HeightMap, "terrain/heightmap", LATCHED)
        self._elevation = convert.elevation_buffer(sim.geometry)  # reused by every full HeightMap
        self.update_pub = node._publisher(HeightMapUpdate, "terrain/heightmap_updates", STREAM)
        from grid_map_msgs.msg import GridMap  # built in the venv where the ROS install lacks it
        self.grid_map_pub = node._publisher(GridMap, "terrain/grid_map", LATCHED)
        self.grid_map_update_pub = node._publisher(GridMap, "terrain/grid_map_updates", STREAM)
        self.traversability_pub = node._publisher(OccupancyGrid, "terrain/traversability", LATCHED)
        trav = cfg.traversability
        self.traversability = TraversabilityMap(sim.geometry, trav.max_slope_deg, trav.max_step_m,
                                                trav.footprint_radius_m)
        self.mesh_pub = node._publisher(MarkerArray, "terrain/mesh", STREAM)
        self.schedule = MapSchedule()
        self._traversability_boxes: list[tuple] = []  # heights changed since the costs, apart where apart
        self._last_traversability = -math.inf
        self._dirty_tiles: set[int] = set(range(self.tiler.tile_count))
        self._heightmap_subscribers = 0
        self._grid_map_subscribers = 0
        self._last_mesh = -math.inf
        self._mesh_subscribers = 0

    @property
    def publishers(self) -> list:
        return [self.heightmap_pub, self.update_pub, self.grid_map_pub, self.grid_map_update_pub,
                self.traversability_pub, self.mesh_pub]

    def note_change(self, changed_box, loaded_box=None) -> None:
        """Heights changed over a node box (None: only contact loads changed, over loaded_box)."""
        if changed_box is not None:
            self._traversability_boxes = add_box(self._traversability_boxes, changed_box,
                                                 self.traversability.window_half_width)
            self._dirty_tiles.update(self.tiler.tiles_in_box(changed_box))
        self.schedule.note_change(changed_box, loaded_box)

    def terrain_replaced(self) -> None:
        """After a reset or a load: everything is new, and goes out at once."""
        g = self._sim.geometry
        whole = (0, 0, g.size_y - 1, g.size_x - 1)
        self.schedule.replaced(whole)
        self._traversability_boxes = [whole]
        self._dirty_tiles = set(range(self.tiler.tile_count))
        self.publish_heightmap(force=True)
        self.publish_traversability(force=True)

    def window_moved(self) -> None:
        """The grid moved over its world (core.world): the mesh tiles and the costs are of the
        new window, and every map goes out at once, latched."""
        g = self._sim.geometry
        cfg = self._config
        self.tiler = convert.MeshTiler(g, cfg.mesh.tile_cells, cfg.mesh.max_cells)
        old = self.traversability
        self.traversability = TraversabilityMap(g, old.max_slope_deg, old.max_step_m, old.footprint_radius_m,
                                                old.max_roughness_m)
        self.terrain_replaced()

    def traversability_limits_changed(self, max_slope_deg: float, max_step_m: float, footprint_radius_m: float,
                                      active: bool) -> None:
        """New limits (ValueError when they do not fit the grid; the costs stay as they were);
        the costs go out at once while the node runs."""
        self.traversability.set_limits(max_slope_deg, max_step_m, footprint_radius_m)
        self._last_traversability = -math.inf
        if active:
            self.publish_traversability(force=True)

    def after_step(self) -> None:
        self.publish_heightmap()
        self.publish_mesh()
        self.publish_traversability()

    def publish_heightmap(self, force: bool = False) -> None:
        """Heightmap and GridMap topics on the schedule of shell.schedule.MapSchedule: updates of
        the changed sub-rectangle at most heightmap_rate_hz, the latched full maps when forced, for
        a new subscriber, and heightmap_full_period_s after the last one while they lag the
        terrain (a 16M-node map is not copied whole at the update rate). GridMap messages are
        built only while someone subscribes."""
        subscribers = self.heightmap_pub.get_subscription_count()
        grid_map_subscribers = self.grid_map_pub.get_subscription_count()
        newcomer = subscribers > self._heightmap_subscribers or grid_map_subscribers > self._grid_map_subscribers
        self._heightmap_subscribers = subscribers
        self._grid_map_subscribers = grid_map_subscribers
        due = self.schedule.due(time.monotonic(), self._node._param("heightmap_rate_hz"),
                                    self._node._param("heightmap_full_period_s"), force, newcomer)
        if due is None:
            return
        stamp = self._node._stamp()
        frame = self._config.frame_id
        geometry = self._sim.geometry
        if due.full_heightmap:
            t0 = time.perf_counter()
            self.heightmap_pub.publish(convert.heightmap_msg(geometry, self._sim.surface, frame, stamp,
                                                             self._elevation))
            self._stats.add_heightmap((time.perf_counter() - t0) * 1e3)
        if due.full_grid_map and grid_map_subscribers:
            self.grid_map_pub.publish(convert.grid_map_msg(geometry, self._grid_map_layers(None), None, frame, stamp))
        if due.heightmap_update is not None:
            self.update_pub.publish(convert.heightmap_update_msg(self._sim.surface, due.heightmap_update, frame, stamp))
        if due.grid_map_update is not None and self.grid_map_update_pub.get_subscription_count():
            box = due.grid_map_update
            self.grid_map_update_pub.publish(convert.grid_map_msg(geometry, self._grid_map_layers(box), box, frame,
                                                                  stamp))

    def _grid_map_layers(self, box) -> dict[str, np.ndarray]:
        """The GridMap layers over a node box (None: the whole grid), HeightMap order."""
        g = self._sim.geometry
        r0, c0, r1, c1 = box if box is not None else (0, 0, g.size_y - 1, g.size_x - 1)
        elevation = self._sim.surface[r0:r1 + 1, c0:c1 + 1]
        return {"elevation": elevation,
                "deformation": elevation - self._sim.initial_heights[r0:r1 + 1, c0:c1 + 1],
                "sinkage_load": self._sim.contact_pressure((r0, c0, r1, c1))}

    def publish_traversability(self, force: bool = False) -> None:
        """The cost layer, latched, at most every traversability.period_s and only when the
        heights changed; the costs are recomputed only around what changed."""
        period = self._node._param("traversability.period_s")
        now = time.monotonic()
        if not force and (period <= 0.0 or not self._traversability_boxes
                          or now - self._last_traversability < period):
            return
        if not self._traversability_boxes:
            self.traversability.update(self._sim.surface)  # the first time: everything; else nothing
        for box in self._traversability_boxes:
            self.traversability.update(self._sim.surface, box)
        self._traversability_boxes = []
        self._last_traversability = now
        self.traversability_pub.publish(convert.occupancy_grid_msg(self._sim.geometry, self.traversability.cost,
                                                                   self._config.frame_id, self._node._stamp()))

    def publish_mesh(self) -> None:
        now = time.monotonic()
        rate = self._node._param("mesh_rate_hz")
        subscribers = self.mesh_pub.get_subscription_count()
        if subscribers > self._mesh_subscribers:  # someone new: they need every tile
            self._dirty_tiles = set(range(self.tiler.tile_count))
        self._mesh_subscribers = subscribers
        if rate <= 0.0 or not self._dirty_tiles or now - self._last_mesh < 1.0 / rate or subscribers == 0:
            return
        tiles = sorted(self._dirty_tiles)
        stamp = self._node._stamp()
        # In messages of at most MESH_TILES_PER_MESSAGE tiles: the middleware keeps a payload
        # buffer per sample of the writer's history, as large as the largest sample it held.
        for start in range(0, len(tiles), MESH_TILES_PER_MESSAGE):
            chunk = tiles[start:start + MESH_TILES_PER_MESSAGE]
            self.mesh_pub.publish(self.tiler.serialized_markers(chunk, self._sim.surface, self._config.frame_id,
                                                                stamp, self._z_range))
        self._dirty_tiles.clear()
        self._last_mesh = now
