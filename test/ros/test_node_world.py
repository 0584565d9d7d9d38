"""terrain_node over a world larger than its grid (grid.world_size_*, core.world): the grid is a
window that follows the bodies, every move sends the new window's full maps, latched, and a
GridMap consumer places them right (grid_map's indexing, checked against ~/get_heights, which
answers anywhere in the world)."""
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from grid_map_msgs.msg import GridMap
from nav_msgs.msg import OccupancyGrid
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from terrain_deform_msgs.msg import TerrainEdit
from terrain_deform_msgs.srv import Explode, GetHeights, LoadMap, ModifyTerrain, SaveMap

from terrain_deform.testing import LATCHED, TerrainHarness

RADIUS, WIDTH = 0.1, 0.08
SPEED = 2.0  # m/s


def _params(**extra):
    """A 6.4 m window (128 nodes at 5 cm) over a 204.8 m world, 1.6 m tiles; one wheel pressed 2 cm
    in, driven along +x on its pose topic."""
    values = {"grid.size_x": 128, "grid.size_y": 128, "grid.resolution": 0.05, "grid.world_size_x": 4096,
              "grid.world_size_y": 4096, "grid.world_tile_nodes": 32, "heightmap_rate_hz": 20.0,
              "bodies.names": ["wheel"], "bodies.wheel.mode": "kinematic", "bodies.wheel.shape": "cylinder",
              "bodies.wheel.radius": RADIUS, "bodies.wheel.width": WIDTH, "bodies.wheel.mass": 5.0,
              "bodies.wheel.initial_position": [100.0, 100.0, RADIUS]} | extra
    return [Parameter(k, value=v) for k, v in values.items()]


def _cell_positions(msg):
    """(x, y) of each GridMap cell (i along -x, j along -y, data[j * nx + i]: grid_map's indexing,
    from the map's centre, independently of the node's conversion) and the elevation layer."""
    info = msg.info
    nx, ny = round(info.length_x / info.resolution), round(info.length_y / info.resolution)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    x = info.pose.position.x + 0.5 * info.length_x - (i + 0.5) * info.resolution
    y = info.pose.position.y + 0.5 * info.length_y - (j + 0.5) * info.resolution
    data = np.frombuffer(memoryview(msg.data[0].data), dtype=np.float32).reshape(ny, nx)
    return x, y, data


def test_the_window_follows_a_wheel_and_each_move_latches_a_grid_map_that_get_heights_confirms():
    with TerrainHarness(parameter_overrides=_params()) as h:
        world = h.node.world
        assert world is not None and world.moves == 0
        start = h.node.sim.geometry
        maps = h.collect(GridMap, "terrain/grid_map", LATCHED)
        costs = h.collect(OccupancyGrid, "terrain/traversability", LATCHED)
        pose = h.publisher(PoseStamped, "bodies/wheel/pose")
        t0 = h.node.sim.time
        sent = [-1.0]

        def drive():  # the next pose once the node has stepped
            if h.node.sim.time == sent[0]:
                return
            sent[0] = h.node.sim.time
            msg = PoseStamped()
            msg.header.frame_id = "map"
            x = 100.0 + SPEED * (h.node.sim.time - t0)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, 100.0, RADIUS - 0.02
            msg.pose.orientation.w = 1.0
            pose.publish(msg)

        deadline = time.monotonic() + 60.0
        while world.moves < 3 and time.monotonic() < deadline:
            h.spin_for(0.1, every=drive)
        assert world.moves >= 3
        window = h.node.sim.geometry
        assert window.origin_x > start.origin_x + 1.0
        # The last full GridMap is of the window as it is now, centred on it.
        assert h.spin_until(lambda: maps and abs(maps[-1].info.pose.position.x
                                                 - (window.origin_x + 0.5 * window.extent_x)) < 1e-6)
        x, y, elevation = _cell_positions(maps[-1])
        assert maps[-1].info.pose.position.y == pytest.approx(window.origin_y + 0.5 * window.extent_y)
        # get_heights says what the map says at every third cell's centre away from the wheel
        # (where the soil still moves as it rolls on): the rut behind it and the level ground.
        wheel_x = float(h.node.sim.body_arrays.pos[0, 0])
        pick = (np.hypot(x - wheel_x, y - 100.0) > 1.0) & (x < wheel_x + 0.5)
        pick[1::3, :] = pick[2::3, :] = False
        pick[:, 1::3] = pick[:, 2::3] = False
        assert np.count_nonzero(pick & (elevation < -0.01)) > 3  # cells in the rut among them
        answer = h.call(GetHeights, "terrain_deform/get_heights",
                        GetHeights.Request(x=x[pick].tolist(), y=y[pick].tolist()))
        assert all(answer.valid)
        np.testing.assert_allclose(np.asarray(answer.z), elevation[pick], atol=1e-4)
        # The rut behind the window is still there, read from the world's tiles.
        behind = h.call(GetHeights, "terrain_deform/get_heights", GetHeights.Request(x=[100.5, 100.5], y=[100.0, 90.0]))
        assert 100.5 < window.origin_x
        assert behind.z[0] < -0.01 and behind.z[1] == 0.0
        # The costmap follows the window too; /diagnostics says where it is.
        assert h.spin_until(lambda: costs and costs[-1].info.origin.position.x == pytest.approx(window.origin_x))
        assert int(h.diagnostics_value("world_window_moves")) >= 3
        assert int(h.diagnostics_value("world_tiles_kept")) > 0


def test_a_world_saves_as_tiles_resets_to_its_base_and_loads_back(tmp_path):
    pytest.importorskip("zarr")
    params = _params(**{"persistence.directory": str(tmp_path), "bodies.wheel.initial_position": [100.0, 100.0, 1.0]})
    with TerrainHarness(parameter_overrides=params) as h:
        world = h.node.world
        g = h.node.sim.geometry
        # A dig inside the window, then the window sent far away: the dig is kept as a tile.
        dig = TerrainEdit(operation=TerrainEdit.DIG, shape=TerrainEdit.CIRCLE, amount=0.1, radius_x=0.3)
        dig.header.frame_id = "map"
        dig.centre.x, dig.centre.y = g.origin_x + 1.0, g.origin_y + 1.0
        assert h.call(ModifyTerrain, "terrain_deform/modify", ModifyTerrain.Request(edit=dig)).accepted
        assert world.move_to((160.0, 160.0))
        heights = GetHeights.Request(x=[g.origin_x + 1.0], y=[g.origin_y + 1.0])

        def dug():
            return h.call(GetHeights, "terrain_deform/get_heights", heights).z[0]
        assert dug() == pytest.approx(-0.1, abs=1e-6)
        saved = h.call(SaveMap, "terrain_deform/save", SaveMap.Request(name="site"))
        assert saved.success and saved.path.endswith("world.json")
        assert h.call(Trigger, "terrain_deform/reset", Trigger.Request()).success
        assert dug() == 0.0 and world.store.tiles == {}
        assert h.call(LoadMap, "terrain_deform/load", LoadMap.Request(name="site")).success
        assert dug() == pytest.approx(-0.1, abs=1e-6)
        # A plain terrain's map is no world: refused with the reason, the world kept.
        bad = h.call(LoadMap, "terrain_deform/load", LoadMap.Request(name="nothing_here"))
        assert not bad.success and bad.message.startswith("bad_map")
        assert dug() == pytest.approx(-0.1, abs=1e-6)


def test_a_world_window_must_be_square_and_its_base_flat_or_an_elevation_model():
    with pytest.raises(ValueError, match="square"):
        TerrainHarness(parameter_overrides=_params(**{"grid.size_y": 64}))
    with pytest.raises(ValueError, match="elevation model"):
        TerrainHarness(parameter_overrides=_params(**{"grid.initial_surface": "hills"}))


def test_a_charge_far_from_the_window_leaves_its_crater_in_the_world():
    with TerrainHarness(parameter_overrides=_params()) as h:
        world = h.node.world
        request = Explode.Request(tnt_mass_kg=0.2)
        request.header.frame_id = "map"
        request.position.x, request.position.y = 150.0, 60.0  # 50 m from the window
        answer = h.call(Explode, "terrain_deform/explode", request)
        assert answer.accepted and answer.predicted_crater_width_m > 0.3
        assert world.sites
        assert h.spin_until(lambda: not world.sites, timeout_s=30.0)
        crater = h.call(GetHeights, "terrain_deform/get_heights", GetHeights.Request(x=[150.0], y=[60.0]))
        assert crater.valid[0] and crater.z[0] < -0.05
        outside = Explode.Request(tnt_mass_kg=0.2)
        outside.header.frame_id = "map"
        outside.position.x = 1.0e4
        assert h.call(Explode, "terrain_deform/explode", outside).reason == "outside_terrain"


def test_the_window_follows_a_robots_tf_frame():
    from terrain_deform.testing import TfTreePublisher
    with TerrainHarness(parameter_overrides=_params(**{"outputs.window_frame": "rover/base_link"})) as h:
        world = h.node.world
        tree = TfTreePublisher(h)
        t0 = time.monotonic()

        def drive():  # the robot at 3 m/s along +y, the body (unposed) left behind
            tree.set("map", "rover/base_link", (100.0, 100.0 + 3.0 * (time.monotonic() - t0), 0.0))
            tree.tick()

        deadline = time.monotonic() + 30.0
        while world.moves < 2 and time.monotonic() < deadline:
            h.spin_for(0.1, every=drive)
        assert world.moves >= 2
        g = h.node.sim.geometry
        robot_y = tree.links["rover/base_link"][1][1]
        assert g.origin_y < robot_y < g.origin_y + g.extent_y and g.origin_x < 100.0 < g.origin_x + g.extent_x
        assert g.origin_y > 100.0 - 0.5 * g.extent_y  # the body at y = 100 is no longer what it follows
