"""What a stack asks of the terrain between two steps: explosions (the `explosions` topic and
~/explode), edits (`terrain_edits` and ~/modify), height queries (~/get_heights), ~/reset, and
maps saved and loaded (~/save, ~/load, the autosave). Each is checked by the node's InputGuard
first; a refusal is answered with its reason and leaves the terrain as it was. The node owns one,
made with its other entities when the terrain is built."""
from __future__ import annotations

import math

import numpy as np
from std_srvs.srv import Trigger
from terrain_deform_msgs.msg import Explosion, TerrainEdit
from terrain_deform_msgs.srv import Explode, GetHeights, LoadMap, ModifyTerrain, SaveMap

from ..core.edits import EditError, EditOperation, EditResult, EditShape
from ..core.persistence import MapError, PathError
from . import convert
from .qos import STREAM


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class TerrainRequests:
    def __init__(self, node):
        """node: the TerrainShell whose terrain (sim, world), guard, maps and outputs these act on."""
        self._node = node
        self.explosions_accepted = 0
        self.edits_accepted = 0
        self.entities = [
            node.create_subscription(Explosion, "explosions", self._on_explosion, STREAM),
            node.create_subscription(TerrainEdit, "terrain_edits", self._on_terrain_edit, STREAM),
            node.create_service(Trigger, "~/reset", self._on_reset),
            node.create_service(Explode, "~/explode", self._on_explode),
            node.create_service(ModifyTerrain, "~/modify", self._on_modify),
            node.create_service(GetHeights, "~/get_heights", self._on_get_heights),
            node.create_service(SaveMap, "~/save", self._on_save),
            node.create_service(LoadMap, "~/load", self._on_load),
        ]

    @property
    def _terrain(self):
        """What an explosion, an edit or a query acts on: the world where there is one."""
        return self._node.world or self._node.sim

    def _ground_at(self, x: float, y: float) -> float:
        """Ground height under (x, y), at the nearest edge of the grid when outside it (a charge
        off the grid is still judged against the ground it would act on; anywhere in a world)."""
        node = self._node
        if node.world is None:
            g = node.sim.geometry
            x = min(max(x, g.origin_x), g.origin_x + g.extent_x)
            y = min(max(y, g.origin_y), g.origin_y + g.extent_y)
        z, valid = self._terrain.heights_at(np.array([x]), np.array([y]))
        return float(z[0]) if valid[0] else math.nan

    # --------------------------------------------------------------- explosions
    def _accept_explosion(self, header, position, tnt_mass_kg: float) -> tuple[bool, str, float]:
        node, guard = self._node, self._node.guard
        if not node.active:
            return False, guard.reject("inactive", "explosion while the node is inactive (not stepping)"), 0.0
        pos = (position.x, position.y, position.z)
        ground = self._ground_at(pos[0], pos[1]) if all(map(math.isfinite, pos)) else math.nan
        reason = guard.check_stamp(_stamp_s(header), node._now_s(), None, "explosion") or \
            guard.check_explosion(header.frame_id, pos, tnt_mass_kg, ground)
        if reason:
            return False, reason, 0.0
        try:
            width, _ = self._terrain.explode(pos, tnt_mass_kg)
        except ValueError as error:  # a world's charge that would straddle the window's edge, or one too many
            return False, guard.reject("world_charge", str(error)), 0.0
        self.explosions_accepted += 1
        node.get_logger().info(f"explosion of {tnt_mass_kg:g} kg TNT at ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f}); "
                               f"predicted crater width {width:.2f} m")
        return True, "", float(width)

    def _on_explosion(self, msg: Explosion) -> None:
        self._node.received["explosion"] += 1
        self._accept_explosion(msg.header, msg.position, msg.tnt_mass_kg)

    def _on_explode(self, request: Explode.Request, response: Explode.Response):
        accepted, reason, width = self._accept_explosion(request.header, request.position, request.tnt_mass_kg)
        response.accepted, response.reason, response.predicted_crater_width_m = accepted, reason, width
        return response

    # -------------------------------------------------------------------- edits
    def _accept_edit(self, msg: TerrainEdit) -> tuple[str, EditResult | None]:
        """Apply an edit now, between two steps; (reason it was refused or "", its result)."""
        node, guard = self._node, self._node.guard
        if not node.active:
            return guard.reject("inactive", "terrain edit while the node is inactive (not stepping)"), None
        reason = guard.check_frame(msg.header.frame_id, "terrain edit") or \
            guard.check_stamp(_stamp_s(msg.header), node._now_s(), None, "terrain edit") or guard.check_edit_rate()
        if reason:
            return reason, None
        try:
            result = self._terrain.modify(convert.terrain_edit_from_msg(msg))
        except EditError as error:
            return guard.reject(f"edit_{error.reason}", str(error)) + f": {error}", None
        self.edits_accepted += 1
        if result.box is not None:
            node._note_terrain_change(result.box)
        node.get_logger().info(f"terrain edit {EditOperation(msg.operation).name.lower()} over a "
                               f"{EditShape(msg.shape).name.lower()}: {result.nodes} nodes, "
                               f"{result.removed_m3:.3f} m^3 removed, {result.added_m3:.3f} m^3 added",
                               throttle_duration_sec=1.0)
        return "", result

    def _on_terrain_edit(self, msg: TerrainEdit) -> None:
        self._node.received["terrain_edit"] += 1
        self._accept_edit(msg)

    def _on_modify(self, request: ModifyTerrain.Request, response: ModifyTerrain.Response):
        reason, result = self._accept_edit(request.edit)
        response.accepted, response.reason = result is not None, reason
        if result is not None:
            response.removed_m3, response.added_m3, response.nodes = result.removed_m3, result.added_m3, result.nodes
        return response

    # ------------------------------------------------------------------ queries
    def _on_get_heights(self, request: GetHeights.Request, response: GetHeights.Response):
        reason = self._node.guard.check_height_query(request.x, request.y)
        if reason:
            response.reason = reason
            return response
        x = np.asarray(request.x, dtype=np.float64)
        y = np.asarray(request.y, dtype=np.float64)
        z, valid = self._terrain.heights_at(x, y)
        response.z = convert.float64_sequence(z)
        response.valid = valid.tolist()
        return response

    # --------------------------------------------------------- the whole terrain
    def _on_reset(self, request, response):
        self._terrain.reset()
        self._node._terrain_replaced()
        response.success, response.message = True, "terrain and bodies back to their initial state"
        return response

    def autosave(self) -> None:
        """The autosave timer's callback: a failure is counted and logged, the next period retries."""
        node = self._node
        try:
            if node.world is not None:  # only what changed since the last autosave, in this thread
                node.maps.autosave_world(node.world, node.sim.time)
            else:
                node.maps.autosave(node.sim.surface, node.sim.time)
        except (MapError, OSError) as error:  # e.g. the directory cannot be created
            node.maps.autosave_failures += 1
            node.get_logger().error(f"autosave failed: {error}", throttle_duration_sec=10.0)

    def _on_save(self, request: SaveMap.Request, response: SaveMap.Response):
        node = self._node
        try:
            if node.world is not None:
                written = node.maps.save_world(request.name, node.world, node.sim.time)
            else:
                written = node.maps.save(request.name, node.sim.surface, node.sim.time)
        except PathError as error:
            response.success, response.message = False, node.guard.reject("path", str(error)) + f": {error}"
            return response
        except (MapError, OSError) as error:  # the disk, or heights that may not be saved
            response.success, response.message = False, f"write failed: {error}"
            node.get_logger().error(f"saving map {request.name[:80]!r} failed: {error}", throttle_duration_sec=2.0)
            return response
        node.get_logger().info(f"terrain saved to {written}")
        response.success, response.message, response.path = True, "", str(written)
        return response

    def _on_load(self, request: LoadMap.Request, response: LoadMap.Response):
        node = self._node
        try:
            if node.world is not None:
                saved = node.maps.load_world(request.name, node.world)
                node.world.replace_ground(saved.tiles)
                sim_time_s = saved.sim_time_s
            else:
                terrain = node.maps.load(request.name)
                node.sim.replace_terrain(terrain.heights)
                sim_time_s = terrain.sim_time_s
        except MapError as error:  # a path refused, or a map unreadable, damaged or not fitting
            reason = "path" if isinstance(error, PathError) else "bad_map"
            response.success, response.message = False, node.guard.reject(reason, str(error)) + f": {error}"
            return response
        node._terrain_replaced()
        node.get_logger().info(f"terrain loaded from map {request.name!r} (saved at sim time {sim_time_s:.2f} s)")
        response.success = True
        return response
