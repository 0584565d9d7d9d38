"""terrain_node in-process, through real rclpy: topics, services, parameters and bad input."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from terrain_deform_msgs.msg import Explosion, HeightMap, HeightMapUpdate
from terrain_deform_msgs.srv import Explode, GetHeights
from visualization_msgs.msg import Marker, MarkerArray

from terrain_deform.core.explosion import crater_width
from terrain_deform.core.measure import apparent_crater
from terrain_deform.ros.convert import heightmap_array
from terrain_deform.testing import LATCHED, TerrainHarness
from terrain_deform.testing.process import NodeProcess, console_script

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMALL = [Parameter("grid.size_x", value=64), Parameter("grid.size_y", value=64),
         Parameter("grid.resolution", value=0.25), Parameter("heightmap_rate_hz", value=20.0),
         Parameter("mesh_rate_hz", value=20.0)]
BODIES = [
    Parameter("bodies.names", value=["press", "ball"]),
    Parameter("bodies.press.mode", value="kinematic"),
    Parameter("bodies.press.radius", value=0.5),
    Parameter("bodies.press.mass", value=100.0),
    Parameter("bodies.press.initial_position", value=[4.0, 4.0, 0.5]),
    Parameter("bodies.ball.mode", value="dynamic"),
    Parameter("bodies.ball.radius", value=0.6),  # a few soil columns under it at 0.25 m
    Parameter("bodies.ball.initial_position", value=[4.0, 12.0, 0.6]),
    Parameter("bodies.ball.initial_velocity", value=[1.5, 0.0, 0.0]),
]


@pytest.fixture
def harness():
    with TerrainHarness(parameter_overrides=SMALL + BODIES) as h:
        yield h


def explosion(x, y, z, kg, frame="map"):
    msg = Explosion()
    msg.header.frame_id = frame
    msg.position.x, msg.position.y, msg.position.z = float(x), float(y), float(z)
    msg.tnt_mass_kg = float(kg)
    return msg


def crater_of(msg: HeightMap, tolerance: float):
    """(apparent diameter, x, y of the deepest point) of the crater in a flat-start heightmap."""
    size = apparent_crater(heightmap_array(msg).astype(np.float64), msg.info.resolution, tolerance)
    res = msg.info.resolution
    return (size.width, msg.info.origin.position.x + (size.col + 0.5) * res,
            msg.info.origin.position.y + (size.row + 0.5) * res)


def test_node_declares_parameters_and_latches_a_flat_heightmap(harness):
    node = harness.node
    assert node.get_name() == "terrain_deform"
    for name in ("frame_id", "grid.size_x", "grid.resolution", "material", "step_rate_hz",
                 "limits.max_tnt_mass_kg", "limits.max_explosions_per_s", "bodies.press.radius"):
        assert node.has_parameter(name), name
    harness.spin_for(0.3)  # the heightmap was published before anyone listened
    msg = harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED)
    assert (msg.info.width, msg.info.height) == (64, 64)
    assert msg.info.resolution == pytest.approx(0.25)
    assert msg.header.frame_id == "map" and msg.info.origin.orientation.w == 1.0
    assert len(msg.elevation) == 64 * 64
    # Flat but where the dynamic ball (dropped at y = 12 m) may already have settled in: a new
    # subscriber is sent the current map, and this one may have joined after the first steps.
    heights = heightmap_array(msg)
    ys = msg.info.origin.position.y + (np.arange(64) + 0.5) * msg.info.resolution
    assert np.all(np.abs(heights[np.abs(ys - 12.0) > 1.5]) < 1e-3)
    assert np.all(heights >= -0.05)


def test_explosion_topic_carves_the_predicted_crater_under_the_charge(harness):
    predicted, _ = harness.node.sim.predict_crater((8.0, 8.0, 0.0), 1000.0)
    pub = harness.publisher(Explosion, "explosions")
    pub.publish(explosion(8.0, 8.0, 0.0, 1000.0))
    w_eq10 = crater_width(1.0)
    msg = harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED, timeout_s=30.0,
                                   predicate=lambda m: crater_of(m, 0.01 * w_eq10)[0] > 0.85 * w_eq10)
    width, x, y = crater_of(msg, 0.01 * w_eq10)
    assert width == pytest.approx(predicted, rel=0.15)
    assert math.hypot(x - 8.0, y - 8.0) < 0.75


def test_explode_service_accepts_and_predicts(harness):
    req = Explode.Request(tnt_mass_kg=1000.0)
    req.header.frame_id = "map"
    req.position.x, req.position.y = 8.0, 8.0
    res = harness.call(Explode, "terrain_deform/explode", req)
    assert res.accepted and res.reason == ""
    assert res.predicted_crater_width_m == pytest.approx(crater_width(1.0), rel=0.01)
    msg = harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED, timeout_s=30.0,
                                   predicate=lambda m: min(m.elevation) < -1.0)
    width, x, y = crater_of(msg, 0.07)
    assert math.hypot(x - 8.0, y - 8.0) < 0.75 and width > 4.0


def test_kinematic_sphere_pressed_in_feels_an_upward_force(harness):
    wrenches = harness.collect(WrenchStamped, "bodies/press/wrench")
    pub = harness.publisher(PoseStamped, "bodies/press/pose")
    pose = PoseStamped()
    pose.header.frame_id = "map"
    pose.pose.orientation.w = 1.0
    pose.pose.position.x, pose.pose.position.y = 4.0, 4.0
    for z in np.linspace(0.5, 0.46, 20):
        pose.pose.position.z = float(z)
        pub.publish(pose)
        harness.spin_for(0.02)
    assert harness.spin_until(lambda: wrenches and wrenches[-1].wrench.force.z > 500.0, 10.0)
    last = wrenches[-1]
    assert last.header.frame_id == "map"
    assert abs(last.wrench.force.x) < 0.1 * last.wrench.force.z


def test_transforms_drive_a_named_kinematic_body(harness):
    pub = harness.publisher(TransformStamped, "bodies/transforms")
    msg = TransformStamped(child_frame_id="press")
    msg.header.frame_id = "map"
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = 5.0, 4.0, 0.6
    msg.transform.rotation.w = 1.0
    pub.publish(msg)
    index = harness.node.sim.body_index("press")
    assert harness.spin_until(lambda: abs(harness.node.sim.body_positions[index][0] - 5.0) < 1e-9, 5.0)


def test_dynamic_sphere_odometry_rolls_and_settles(harness):
    odom = harness.collect(Odometry, "bodies/ball/odom")
    assert harness.spin_until(lambda: len(odom) > 90, 20.0)
    first, last = odom[0], odom[-1]
    assert last.child_frame_id == "ball" and last.header.frame_id == "map"
    assert last.pose.pose.position.x > first.pose.pose.position.x + 0.5
    assert abs(last.pose.pose.position.z - 0.6) < 0.05  # resting on the surface, not falling
    q = last.pose.pose.orientation
    assert math.isclose(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2, 1.0, rel_tol=1e-6)


def _check_marker_is_valid_for_rviz(m: Marker):
    assert m.type == Marker.TRIANGLE_LIST and m.action == Marker.ADD
    assert len(m.points) % 3 == 0 and len(m.points) > 0
    assert len(m.colors) == len(m.points)
    q = m.pose.orientation
    assert math.isclose(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2, 1.0, rel_tol=1e-9)
    assert (m.scale.x, m.scale.y, m.scale.z) == (1.0, 1.0, 1.0)
    assert m.header.frame_id == "map" and m.color.a > 0
    assert all(0.0 <= c.r <= 1.0 and 0.0 <= c.a <= 1.0 for c in m.colors[:50])
    assert all(math.isfinite(p.z) for p in m.points)


def test_late_subscribers_get_the_latest_heightmap_and_a_valid_mesh(harness):
    harness.node.sim.explode((8.0, 8.0, 0.0), 300.0)
    harness.spin_for(1.0)
    latest = harness.wait_for_message(HeightMap, "terrain/heightmap", LATCHED,
                                      predicate=lambda m: min(m.elevation) < -0.3)
    assert min(latest.elevation) == pytest.approx(float(harness.node.sim.surface.min()), abs=0.3)
    meshes = harness.collect(MarkerArray, "terrain/mesh")
    every_tile = set(range(harness.node.outputs.tiler.tile_count))
    # A new subscriber gets every tile (in messages of at most MESH_TILES_PER_MESSAGE tiles).
    assert harness.spin_until(lambda: {m.id for msg in meshes for m in msg.markers} == every_tile, 10.0)
    for m in (m for msg in meshes for m in msg.markers):
        _check_marker_is_valid_for_rviz(m)


def test_full_heightmaps_wait_for_their_period_while_updates_carry_the_change():
    """A big map is not copied whole at the heightmap rate: between full maps the changed
    rectangles go out; applied to the full map they give the terrain, and a new subscriber gets
    a full map at once."""
    from terrain_deform.ros.convert import apply_update
    slow = [Parameter("heightmap_full_period_s", value=1000.0)]
    with TerrainHarness(parameter_overrides=SMALL + slow) as h:
        fulls = h.collect(HeightMap, "terrain/heightmap", LATCHED)
        updates = h.collect(HeightMapUpdate, "terrain/heightmap_updates")
        assert h.spin_until(lambda: fulls, 5.0)
        h.spin_for(0.5)  # the latched map, and the one the node sends a new subscriber
        first_full = len(fulls)
        grid = heightmap_array(fulls[-1]).copy()
        h.node.sim.explode((8.0, 8.0, 0.0), 300.0)
        assert h.spin_until(lambda: len(updates) > 3, 10.0)
        assert h.spin_until(lambda: h.node.sim.settled, 20.0)
        h.spin_for(0.5)
        assert len(fulls) == first_full  # none while the period runs
        for update in updates:
            apply_update(grid, update)
        np.testing.assert_array_equal(grid, h.node.sim.surface)
        late = h.wait_for_message(HeightMap, "terrain/heightmap", LATCHED,
                                  predicate=lambda m: min(m.elevation) < -0.3)
        np.testing.assert_array_equal(heightmap_array(late), h.node.sim.surface)


def _diagnostic(harness, key):
    values = {}

    def grab(msg):
        for status in msg.status:
            for kv in status.values:
                values[kv.key] = kv.value

    harness.probe.create_subscription(DiagnosticArray, "/diagnostics", grab, 10)
    harness.spin_until(lambda: key in values, 5.0)
    return values.get(key)


def test_bad_input_is_rejected_counted_and_the_node_keeps_answering(harness):
    node = harness.node
    before = node.sim.surface.copy()
    pub = harness.publisher(Explosion, "explosions")
    bad = {
        "not_finite": explosion(math.nan, 8.0, 0.0, 1.0),
        "wrong_frame": explosion(8.0, 8.0, 0.0, 1.0, frame="odom"),
        "nonpositive_mass": explosion(8.0, 8.0, 0.0, -3.0),
        "mass_above_limit": explosion(8.0, 8.0, 0.0, 1e12),
        "outside_terrain": explosion(5000.0, 8.0, 0.0, 1.0),
        "too_deep": explosion(8.0, 8.0, -100.0, 1.0),
    }
    for msg in bad.values():
        pub.publish(msg)
    poses = harness.publisher(PoseStamped, "bodies/press/pose")
    jump = PoseStamped()
    jump.header.frame_id = "map"
    jump.pose.orientation.w = 1.0
    jump.pose.position.x = 3000.0
    poses.publish(jump)
    nan_pose = PoseStamped()
    nan_pose.header.frame_id = "map"
    nan_pose.pose.position.x = math.inf
    poses.publish(nan_pose)
    ball_pose = harness.publisher(PoseStamped, "bodies/ball/pose")
    ball_pose.publish(jump)
    transforms = harness.publisher(TransformStamped, "bodies/transforms")
    stranger = TransformStamped(child_frame_id="nobody")
    stranger.header.frame_id = "map"
    stranger.transform.rotation.w = 1.0
    transforms.publish(stranger)
    harness.spin_until(lambda: sum(node.guard.rejected.values()) >= len(bad) + 4, 5.0)
    for reason in list(bad) + ["pose_jump", "dynamic_body", "unknown_body"]:
        assert node.guard.rejected[reason] >= 1, reason
    # A flood: 1000 charges in about a second. The token bucket lets its burst and its rate
    # through; the rest are rejected (or dropped by the bounded subscription queue).
    accepted_before = node.requests.explosions_accepted
    t0 = time.monotonic()
    for _ in range(1000):
        pub.publish(explosion(2.0, 2.0, 0.0, 0.01))
        harness.executor.spin_once(timeout_sec=0.0)
    harness.spin_for(0.2)
    elapsed = time.monotonic() - t0
    rate = node.guard.limits.max_explosions_per_s
    assert node.requests.explosions_accepted - accepted_before <= rate + rate * elapsed + 1
    assert node.guard.rejected["explosion_rate"] > 100
    # Oversized and malformed height queries are refused, normal ones still answered.
    huge = GetHeights.Request(x=[0.0] * 10, y=[0.0] * 9)
    assert harness.call(GetHeights, "terrain_deform/get_heights", huge).reason == "length_mismatch"
    assert node.set_parameters([Parameter("limits.max_height_queries", value=1000)])[0].successful
    many = GetHeights.Request(x=[1.0] * 1001, y=[1.0] * 1001)
    assert harness.call(GetHeights, "terrain_deform/get_heights", many).reason == "too_many_points"
    ok = harness.call(GetHeights, "terrain_deform/get_heights",
                      GetHeights.Request(x=[8.0, 500.0, math.nan], y=[8.0, 8.0, 1.0]))
    assert ok.reason == "" and list(ok.valid) == [True, False, False]
    assert math.isfinite(ok.z[0])
    # Nothing simulated was lost, the heights are finite, and the counts are published.
    assert np.all(np.isfinite(node.sim.surface))
    assert np.abs(node.sim.surface - before).max() < 0.5
    assert int(_diagnostic(harness, "rejected.wrong_frame")) >= 1
    assert int(_diagnostic(harness, "rejected_total")) >= 100


def test_reset_service_restores_the_flat_terrain(harness):
    harness.node.sim.explode((8.0, 8.0, 0.0), 300.0)
    harness.spin_for(0.5)
    assert harness.node.sim.surface.min() < -0.3
    res = harness.call(Trigger, "terrain_deform/reset", Trigger.Request())
    assert res.success
    # The crater (around 8, 8 m) is gone; the bodies (at 4, 4 and 4, 12 m) may have touched the
    # ground again since.
    crater = harness.node.sim.surface[26:38, 26:38]
    assert np.abs(crater).max() == 0.0


def test_out_of_range_parameters_are_refused(harness):
    result = harness.node.set_parameters([Parameter("limits.max_explosions_per_s", value=-5.0)])
    assert not result[0].successful
    result = harness.node.set_parameters([Parameter("grid.size_x", value=128)])
    assert not result[0].successful  # read-only
    result = harness.node.set_parameters([Parameter("limits.max_tnt_mass_kg", value=5.0)])
    assert result[0].successful and harness.node.guard.limits.max_tnt_mass_kg == 5.0
    result = harness.node.set_parameters([Parameter("diagnostics_rate_hz", value=20.0)])
    assert result[0].successful
    diagnostics = harness.collect(DiagnosticArray, "/diagnostics")
    harness.spin_for(1.0)
    assert len(diagnostics) >= 8  # 20 Hz now; at the default 1 Hz at most 2 would come
    with pytest.raises(rclpy.exceptions.ParameterException):
        TerrainHarness(parameter_overrides=[Parameter("grid.resolution", value=-1.0)])
    with pytest.raises(ValueError):
        TerrainHarness(parameter_overrides=SMALL + [Parameter("material", value="cheese")])


def test_console_script_runs_with_params_file_and_stops_on_sigint(tmp_path):
    if not console_script().exists():
        pytest.skip("terrain_node is not installed in this environment (run make setup)")
    with NodeProcess(["--params-file", os.path.join(REPO, "config", "terrain.yaml")], output="pipe",
                     cwd=tmp_path) as node:
        lines = node.read_until("terrain 256 x 256")
        assert any("terrain 256 x 256" in line for line in lines), "".join(lines)
        time.sleep(0.5)
        t0 = time.monotonic()
        code, out = node.stop(timeout_s=10)
        elapsed = time.monotonic() - t0
    assert elapsed < 2.0
    assert code == 0
    assert "Traceback" not in out


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_console_script_stops_cleanly_on_a_signal_at_once_after_its_start(stop_signal):
    """The stop right after the start, where rclpy's own handlers (a thread that shuts the
    context down beside the node's cleanup) crashed or let a KeyboardInterrupt out about once in
    ten: exit 0 every time (six stops of each signal catch such a race three times in four)."""
    if not console_script().exists():
        pytest.skip("terrain_node is not installed in this environment (run make setup)")
    for attempt in range(6):
        with NodeProcess(["-p", "grid.size_x:=32", "-p", "grid.size_y:=32"], output="pipe") as node:
            lines = node.read_until("terrain 32 x 32")
            assert any("terrain 32 x 32" in line for line in lines), "".join(lines)
            time.sleep(0.02 * attempt)  # at once, and a little into the spin
            code, out = node.stop(timeout_s=10, sig=stop_signal)
        assert code == 0, out
        assert "Traceback" not in out


def test_console_script_refuses_out_of_range_parameters_with_a_clear_message():
    exe = os.path.join(os.path.dirname(sys.executable), "terrain_node")
    if not os.path.exists(exe):
        pytest.skip("terrain_node is not installed in this environment (run make setup)")
    result = subprocess.run([exe, "--ros-args", "-p", "grid.resolution:=-1.0"], capture_output=True,
                            text=True, timeout=240)
    assert result.returncode == 2
    assert "refusing to start" in result.stderr and "grid.resolution" in result.stderr
    assert "Traceback" not in result.stderr + result.stdout


def test_a_pose_that_implies_more_than_the_speed_limit_teleports_and_is_counted(harness):
    node = harness.node
    poses = harness.publisher(PoseStamped, "bodies/press/pose")
    jump = PoseStamped()
    jump.header.frame_id = "map"
    jump.pose.orientation.w = 1.0
    jump.pose.position.x, jump.pose.position.y, jump.pose.position.z = 12.0, 12.0, 0.45  # 11 m away
    poses.publish(jump)
    index = node.sim.body_index("press")
    assert harness.spin_until(lambda: node.teleported["press"] >= 1, 5.0)
    assert tuple(node.sim.body_positions[index]) == (12.0, 12.0, 0.45)
    assert _diagnostic(harness, "teleported.press") == "1"
    assert node.guard.rejected["pose_jump"] == 0  # within limits.max_pose_jump_m: not refused
