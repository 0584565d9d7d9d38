"""terrain_node in-process: ~/save, ~/load, autosave, path confinement and stamp checks."""
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import Explosion
from terrain_deform_msgs.srv import GetHeights, LoadMap, SaveMap

from terrain_deform.core.persistence import load_map
from terrain_deform.testing import TerrainHarness

SMALL = [Parameter("grid.size_x", value=64), Parameter("grid.size_y", value=64),
         Parameter("grid.resolution", value=0.25), Parameter("heightmap_rate_hz", value=20.0),
         Parameter("bodies.names", value=["press"]), Parameter("bodies.press.mode", value="kinematic"),
         Parameter("bodies.press.initial_position", value=[4.0, 4.0, 3.0])]


@pytest.fixture
def harness(tmp_path):
    params = SMALL + [Parameter("persistence.directory", value=str(tmp_path))]
    with TerrainHarness(parameter_overrides=params) as h:
        yield h


def _crater(harness, x=8.0, y=8.0, kg=20.0):
    msg = Explosion()
    msg.header.frame_id = "map"
    msg.position.x, msg.position.y, msg.position.z = x, y, 0.0
    msg.tnt_mass_kg = kg
    harness.publisher(Explosion, "explosions").publish(msg)
    node = harness.node
    assert harness.spin_until(lambda: node.sim.surface.min() < -0.2, 10.0)
    assert harness.spin_until(lambda: not node.sim.patches and not node.sim.particles.free.any(), 20.0)


def _save(harness, name):
    return harness.call(SaveMap, "terrain_deform/save", SaveMap.Request(name=name))


def _load(harness, name):
    return harness.call(LoadMap, "terrain_deform/load", LoadMap.Request(name=name))


def test_save_then_load_brings_the_crater_back(harness, tmp_path):
    node = harness.node
    _crater(harness)
    cratered = node.sim.surface.copy()
    saved = _save(harness, "site/day1")
    assert saved.success, saved.message
    assert saved.path == str((tmp_path / "site" / "day1" / "map.yaml").resolve())
    meta = load_map(tmp_path / "site" / "day1")
    assert (meta.frame_id, meta.material) == ("map", "sand") and meta.sim_time_s > 0.0
    np.testing.assert_allclose(meta.heights, cratered, atol=1e-6)

    node.sim.reset()  # the flat start again
    assert node.sim.surface.min() == 0.0
    loaded = _load(harness, "site/day1")
    assert loaded.success, loaded.message
    np.testing.assert_allclose(node.sim.surface, cratered, atol=1e-6)
    query = GetHeights.Request(x=[8.0, 1.0], y=[8.0, 1.0])
    z = harness.call(GetHeights, "terrain_deform/get_heights", query).z
    assert z[0] < -0.2 and abs(z[1]) < 1e-6


@pytest.mark.parametrize("name", ["../outside", "/tmp/elsewhere", "", "a/../../b"])
def test_paths_outside_the_persistence_directory_are_refused_and_counted(harness, name):
    before = harness.node.sim.surface.copy()
    assert not _save(harness, name).success
    response = _load(harness, name)
    assert not response.success and response.message.startswith("path")
    assert harness.node.guard.rejected["path"] == 2
    np.testing.assert_array_equal(harness.node.sim.surface, before)


def test_a_missing_or_mismatched_map_is_refused_and_the_terrain_kept(harness, tmp_path):
    from terrain_deform.core.grid import GridGeometry
    from terrain_deform.core.persistence import save_map
    save_map(tmp_path / "other", np.zeros((10, 10)), GridGeometry(10, 10, 0.25), "map", "sand", 0.0)
    _crater(harness)
    before = harness.node.sim.surface.copy()
    for name, why in [("nothing_here", "cannot read"), ("other", "does not fit")]:
        response = _load(harness, name)
        assert not response.success and why in response.message
    assert harness.node.guard.rejected["bad_map"] == 2
    np.testing.assert_array_equal(harness.node.sim.surface, before)


def test_autosave_writes_in_the_background_and_follows_the_terrain(harness, tmp_path):
    node = harness.node
    node.set_parameters([Parameter("persistence.autosave_period_s", value=0.2)])
    assert harness.spin_until(lambda: node.maps.autosaves >= 1, 5.0)
    np.testing.assert_array_equal(load_map(tmp_path / "autosave").heights, 0.0)
    _crater(harness)
    count = node.maps.autosaves
    assert harness.spin_until(lambda: node.maps.autosaves >= count + 2, 5.0)
    np.testing.assert_allclose(load_map(tmp_path / "autosave").heights, node.sim.surface, atol=1e-6)
    assert node.maps.autosave_failures == 0
    node.set_parameters([Parameter("persistence.autosave_period_s", value=0.0)])
    harness.spin_for(0.1)
    count = node.maps.autosaves
    harness.spin_for(0.5)
    assert node.maps.autosaves == count


def test_poses_stamped_in_the_future_or_out_of_order_are_refused(harness):
    node = harness.node
    poses = harness.publisher(PoseStamped, "bodies/press/pose")
    index = node.sim.body_index("press")

    def pose(z, stamp_s):
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int((stamp_s % 1.0) * 1e9)
        msg.pose.orientation.w = 1.0
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 4.0, 4.0, z
        return msg

    now = time.time()
    poses.publish(pose(2.5, now))
    assert harness.spin_until(lambda: node.sim.body_positions[index, 2] == 2.5, 5.0)
    poses.publish(pose(2.0, now - 1.0))  # older than the last accepted
    poses.publish(pose(2.0, now + 60.0))  # a minute ahead
    assert harness.spin_until(lambda: node.guard.rejected["future_stamp"] == 1, 5.0)
    assert node.guard.rejected["out_of_order"] == 1
    poses.publish(pose(2.2, 0.0))  # unstamped: taken as now
    assert harness.spin_until(lambda: node.sim.body_positions[index, 2] == 2.2, 5.0)
