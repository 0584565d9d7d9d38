"""Terrain edits through terrain_node in-process (real rclpy): ~/modify and the terrain_edits
topic reach every output, are saved with the map, and bad edits are refused, counted and harmless."""
import math
import time

import numpy as np
import pytest
from grid_map_msgs.msg import GridMap
from nav_msgs.msg import OccupancyGrid
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import HeightMap, TerrainEdit
from terrain_deform_msgs.srv import LoadMap, ModifyTerrain, SaveMap
from visualization_msgs.msg import MarkerArray

from terrain_deform.ros.params import read_limits
from terrain_deform.testing import LATCHED, TerrainHarness, grid_map_layers, heightmap_array, occupancy_grid_array

SPACING = 0.1
PARAMS = [Parameter("grid.size_x", value=80), Parameter("grid.size_y", value=60),
          Parameter("grid.resolution", value=SPACING), Parameter("heightmap_rate_hz", value=20.0),
          Parameter("mesh_rate_hz", value=20.0), Parameter("traversability.period_s", value=0.1)]


@pytest.fixture
def harness(tmp_path):
    with TerrainHarness(parameter_overrides=PARAMS + [Parameter("persistence.directory", value=str(tmp_path))]) as h:
        yield h


def edit(operation, shape, amount, frame="map", **fields):
    msg = TerrainEdit(operation=operation, shape=shape, amount=float(amount))
    msg.header.frame_id = frame
    for name, value in fields.items():
        if name == "centre":
            msg.centre.x, msg.centre.y = value
        else:
            setattr(msg, name, value)
    return msg


def modify(harness, msg):
    return harness.call(ModifyTerrain, "terrain_deform/modify", ModifyTerrain.Request(edit=msg))


def node_of(x, y):
    return int(y / SPACING), int(x / SPACING)  # (row, col) of the node whose cell holds (x, y)


def test_a_dig_reaches_every_output_within_a_publication_period(harness):
    grid_maps = harness.collect(GridMap, "terrain/grid_map", LATCHED)
    costs = harness.collect(OccupancyGrid, "terrain/traversability", LATCHED)
    meshes = harness.collect(MarkerArray, "terrain/mesh")
    harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED)
    harness.spin_for(0.3)
    meshes.clear()  # every tile went to the new subscriber; from here only changed ones
    response = modify(harness, edit(TerrainEdit.DIG, TerrainEdit.CIRCLE, 0.3, centre=(4.0, 3.0), radius_x=1.0))
    assert response.accepted and response.reason == ""
    assert response.removed_m3 == pytest.approx(math.pi * 0.3, rel=0.05) and response.added_m3 == 0.0
    row, col = node_of(4.0, 3.0)
    dug = harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED, timeout_s=5.0,
                                   predicate=lambda m: heightmap_array(m)[row, col] < -0.29)
    assert dug is not None and heightmap_array(dug)[node_of(6.0, 3.0)] == pytest.approx(0.0, abs=1e-6)
    assert harness.spin_until(lambda: grid_maps and grid_map_layers(grid_maps[-1])["elevation"][row, col] < -0.29,
                              5.0)
    assert grid_map_layers(grid_maps[-1])["deformation"][row, col] == pytest.approx(-0.3, abs=1e-6)
    # The pit's 0.3 m walls are steep at 0.1 m spacing: the cost layer marks its rim.
    rim_row, rim_col = node_of(4.0, 2.0)
    assert harness.spin_until(lambda: costs and occupancy_grid_array(costs[-1])[rim_row, rim_col] > 0, 5.0)
    assert harness.spin_until(lambda: len(meshes) > 0, 5.0)
    assert min(p.z for marker in meshes[0].markers for p in marker.points) < -0.29


def test_fire_and_forget_edits_and_the_saved_map_keep_them(harness):
    pub = harness.publisher(TerrainEdit, "terrain_edits")
    pile = np.full((5, 10), 0.2, dtype=np.float32)
    pub.publish(edit(TerrainEdit.DEPOSIT, TerrainEdit.RASTER, 0.0, centre=(1.05, 1.05), raster_rows=5,
                     raster_cols=10, raster_resolution=SPACING, raster=pile.ravel().tolist()))
    pub.publish(edit(TerrainEdit.FLATTEN, TerrainEdit.POLYGON, -0.1, polygon_x=[5.0, 7.0, 6.0],
                     polygon_y=[4.0, 4.0, 5.5]))
    assert harness.spin_until(lambda: harness.node.requests.edits_accepted == 2, 5.0)
    heights = harness.node.sim.surface.copy()
    assert heights[node_of(1.05, 1.05)] == pytest.approx(0.2) and heights[node_of(2.05, 1.05)] == 0.0
    assert heights[node_of(6.0, 4.5)] == pytest.approx(-0.1)
    saved = harness.call(SaveMap, "terrain_deform/save", SaveMap.Request(name="edited"))
    assert saved.success
    modify(harness, edit(TerrainEdit.SET, TerrainEdit.CIRCLE, 0.0, centre=(4.0, 3.0), radius_x=10.0))
    assert np.abs(harness.node.sim.surface).max() == 0.0
    assert harness.call(LoadMap, "terrain_deform/load", LoadMap.Request(name="edited")).success
    np.testing.assert_array_equal(harness.node.sim.surface, heights)


@pytest.mark.parametrize("bad, reason", [
    (edit(TerrainEdit.DIG, TerrainEdit.CIRCLE, 0.1, centre=(4.0, 3.0), radius_x=math.nan), "edit_bad_value"),
    (edit(TerrainEdit.DIG, TerrainEdit.CIRCLE, 0.1, centre=(400.0, 3.0), radius_x=1.0), "edit_off_grid"),
    (edit(TerrainEdit.DIG, TerrainEdit.CIRCLE, 0.1, frame="odom", centre=(4.0, 3.0), radius_x=1.0), "wrong_frame"),
    (edit(TerrainEdit.DIG, 7, 0.1, centre=(4.0, 3.0), radius_x=1.0), "edit_bad_value"),
    (edit(TerrainEdit.SET, TerrainEdit.RASTER, 0.0, raster_rows=3, raster_cols=3, raster_resolution=0.1,
          raster=[0.0] * 8), "edit_bad_value"),
    (edit(TerrainEdit.SET, TerrainEdit.RASTER, 0.0, raster_rows=100_000, raster_cols=100_000,
          raster_resolution=0.1, raster=[0.0]), "edit_too_large"),
    (edit(TerrainEdit.DIG, TerrainEdit.POLYGON, 0.1, polygon_x=[1.0, 2.0, 3.0], polygon_y=[1.0, 2.0]),
     "edit_bad_value"),
])
def test_bad_edits_are_refused_counted_and_change_nothing(harness, bad, reason):
    before = harness.node.sim.surface.copy()
    response = modify(harness, bad)
    assert not response.accepted and response.reason.startswith(reason)
    assert harness.node.guard.rejected[reason] == 1
    np.testing.assert_array_equal(harness.node.sim.surface, before)
    ok = modify(harness, edit(TerrainEdit.DEPOSIT, TerrainEdit.CIRCLE, 0.1, centre=(4.0, 3.0), radius_x=0.5))
    assert ok.accepted  # the node goes on


def test_a_flood_of_edits_is_rate_limited(harness):
    """200 edits a second for a second: the bucket lets limits.max_edits_per_s through (its burst
    of one second's worth and what refills), the rest are counted as edit_rate."""
    pub = harness.publisher(TerrainEdit, "terrain_edits")
    start = time.monotonic()
    while time.monotonic() - start < 1.0:
        pub.publish(edit(TerrainEdit.DEPOSIT, TerrainEdit.CIRCLE, 0.001, centre=(4.0, 3.0), radius_x=0.5))
        harness.spin_for(0.005)
    harness.spin_for(0.2)
    received = harness.node.received["terrain_edit"]
    limit = read_limits(harness.node).max_edits_per_s
    assert received > 3 * limit
    assert harness.node.requests.edits_accepted <= 2 * limit + 2
    assert harness.node.requests.edits_accepted + harness.node.guard.rejected["edit_rate"] == received


def test_a_blade_configured_to_cut_cuts_through_the_node_and_its_wrench_carries_the_draught(tmp_path):
    """bodies.<name>.cutting: a box driven on its pose topic cuts a trench, pushes a pile ahead and
    feels at least the earthmoving equation's bare draught (core.earthmoving) on its wrench."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from terrain_deform_msgs.msg import BodyContact
    from terrain_deform_msgs.srv import GetHeights

    from terrain_deform.core import material_preset
    from terrain_deform.core.earthmoving import blade_force

    depth, speed, x0, y = 0.1, 0.2, 0.4, 0.6
    centre_z = -depth + 0.2
    params = [Parameter("grid.size_x", value=80), Parameter("grid.size_y", value=60),
              Parameter("grid.resolution", value=0.02), Parameter("persistence.directory", value=str(tmp_path)),
              Parameter("bodies.names", value=["blade"])]
    body = {"mode": "kinematic", "shape": "box", "size": [0.05, 0.5, 0.4], "mass": 50.0, "cutting": True,
            "initial_position": [x0, y, centre_z]}
    params += [Parameter(f"bodies.blade.{key}", value=value) for key, value in body.items()]
    with TerrainHarness(parameter_overrides=params) as h:
        wrenches = h.collect(WrenchStamped, "bodies/blade/wrench")
        contacts = h.collect(BodyContact, "bodies/blade/contact")
        pub = h.publisher(PoseStamped, "bodies/blade/pose")
        pose = PoseStamped()
        pose.header.frame_id = "map"
        pose.pose.orientation.w = 1.0
        pose.pose.position.y, pose.pose.position.z = y, centre_z
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < 1.5:
            pose.pose.position.x = x0 + speed * elapsed
            pose.header.stamp = h.node.get_clock().now().to_msg()
            pub.publish(pose)
            h.spin_for(0.01)
        sand = material_preset("sand")
        bare = blade_force(0.5, depth, sand.bulk_density, sand.cohesion_pa, sand.friction_angle_deg).horizontal
        assert h.spin_until(lambda: wrenches and -wrenches[-1].wrench.force.x > bare, 5.0)
        cutting = [c for c in contacts if math.isfinite(c.draught_n)]
        assert cutting and cutting[-1].draught_n > bare and cutting[-1].surcharge_pa > 0.0
        assert cutting[-1].cut_depth_m == pytest.approx(depth, rel=0.1) and cutting[-1].load_volume_m3 == 0.0
        x = float(h.node.sim.body_positions[0][0])
        request = GetHeights.Request()
        request.x, request.y = [x - 0.15, x + 0.08], [y, y]
        ground = h.call(GetHeights, "terrain_deform/get_heights", request).z
        assert ground[0] == pytest.approx(-depth, abs=0.005)  # the trench behind
        assert ground[1] > 0.02  # the pile ahead
