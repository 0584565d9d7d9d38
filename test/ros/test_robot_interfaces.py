"""terrain_node in a robot's stack, in-process through real rclpy: bodies from a tf tree, per-wheel
terramechanics out, the GridMap and the traversability costmap."""
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from grid_map_msgs.msg import GridMap
from nav_msgs.msg import OccupancyGrid
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate

from terrain_deform.shell.tf_tree import Transform
from terrain_deform.testing import (
    LATCHED,
    TerrainHarness,
    TfTreePublisher,
    grid_map_corner,
    grid_map_layers,
    heightmap_array,
    occupancy_grid_array,
)

RADIUS, WIDTH = 0.1, 0.08


def yaw(angle):
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def about_y(angle):
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def grid(size_x, size_y, resolution, **extra):
    params = [Parameter("grid.size_x", value=size_x), Parameter("grid.size_y", value=size_y),
              Parameter("grid.resolution", value=resolution), Parameter("heightmap_rate_hz", value=20.0)]
    return params + [Parameter(k, value=v) for k, v in extra.items()]


def wheel(name, position, frame=""):
    params = [Parameter(f"bodies.{name}.mode", value="kinematic"),
              Parameter(f"bodies.{name}.shape", value="cylinder"),
              Parameter(f"bodies.{name}.radius", value=RADIUS), Parameter(f"bodies.{name}.width", value=WIDTH),
              Parameter(f"bodies.{name}.mass", value=5.0),
              Parameter(f"bodies.{name}.initial_position", value=list(position))]
    if frame:
        params.append(Parameter(f"bodies.{name}.frame", value=frame))
    return params


def at_robot_rate(publish, rate_hz=100.0):
    """publish() at most rate_hz times a second, however often the spin loop calls it (as a
    robot's tf; at every spin the node's one executor would fall behind the queue)."""
    next_time = [time.monotonic()]

    def gated():
        if time.monotonic() >= next_time[0]:
            next_time[0] += 1.0 / rate_hz
            publish()
    return gated


def contacts_of(h, name):
    return h.collect(BodyContact, f"bodies/{name}/contact")


def as_transform(position, rotation):
    return Transform(np.asarray(position, dtype=np.float64), np.asarray(rotation, dtype=np.float64))


def test_a_wheel_on_a_four_frame_tf_chain_feels_what_the_same_pose_topic_gives():
    """map -> odom -> base_link -> wheel, each link turned and shifted, resolves to the pose a
    second, identical wheel gets on bodies/<name>/pose 20 cells away: the same wrench."""
    depth = 0.015
    orientation = yaw(0.5)
    via_tf_xy, via_pose_xy = (0.5, 0.3), (0.5, 0.7)
    params = grid(50, 50, 0.02) + [Parameter("bodies.names", value=["via_tf", "via_pose"])] + \
        wheel("via_tf", (*via_tf_xy, RADIUS), frame="rover/wheel_fl") + wheel("via_pose", (*via_pose_xy, RADIUS))
    with TerrainHarness(parameter_overrides=params) as h:
        assert "transform tree" in h.node.tf_input.path or "tf2_ros" in h.node.tf_input.path
        tree = TfTreePublisher(h)
        map_odom = as_transform((1.0, -0.5, 0.05), yaw(0.4))
        tree.set("map", "odom", map_odom.translation, map_odom.rotation, static=True)
        odom_base = as_transform((-0.2, 0.9, 0.3), yaw(-1.3))
        pose_pub = h.publisher(PoseStamped, "bodies/via_pose/pose")
        tf_contacts, pose_contacts = contacts_of(h, "via_tf"), contacts_of(h, "via_pose")
        start = h.node.get_clock().now().nanoseconds * 1e-9

        @at_robot_rate
        def publish():
            t = h.node.get_clock().now().nanoseconds * 1e-9 - start
            z = RADIUS - depth * min(t / 1.5, 1.0)
            # The wheel link is whatever makes map -> wheel the wanted pose.
            wanted = as_transform((*via_tf_xy, z), orientation)
            base_wheel = map_odom.compose(odom_base).inverse().compose(wanted)
            tree.set("odom", "rover/base_link", odom_base.translation, odom_base.rotation)
            tree.set("rover/base_link", "rover/wheel_fl", base_wheel.translation, base_wheel.rotation)
            tree.publish()
            msg = PoseStamped()
            msg.header.frame_id = "map"
            msg.header.stamp = h.node.get_clock().now().to_msg()
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (*via_pose_xy, z)
            msg.pose.orientation.w, msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z = \
                orientation
            pose_pub.publish(msg)

        h.spin_for(2.8, every=publish)
        assert h.node.guard.rejected["stale_tf"] == 0 and h.node.received["tf_pose"] > 100
        state_tf, state_pose = h.node.sim.body_state("via_tf"), h.node.sim.body_state("via_pose")
        np.testing.assert_allclose(state_tf.position[:2], via_tf_xy, atol=1e-9)
        np.testing.assert_allclose(state_tf.position[2], state_pose.position[2], atol=1e-9)
        np.testing.assert_allclose(np.abs(state_tf.orientation), np.abs(orientation), atol=1e-9)
        late_tf = np.array([(c.wrench.force.x, c.wrench.force.y, c.wrench.force.z) for c in tf_contacts[-20:]])
        late_pose = np.array([(c.wrench.force.x, c.wrench.force.y, c.wrench.force.z) for c in pose_contacts[-20:]])
        load = late_pose[:, 2].mean()
        assert load > 10.0
        # Within 8 % of the load: the soil yields plastically, so its force remembers the press's
        # path, and the pose topic's latest-wins sampling (100 Hz poses, 60 Hz steps) presses in
        # slightly uneven steps where tf interpolates; the rest is the same.
        np.testing.assert_allclose(late_tf.mean(axis=0), late_pose.mean(axis=0), atol=0.08 * load)


def test_stale_and_missing_transforms_are_counted_and_the_body_holds_its_pose():
    params = grid(40, 40, 0.05) + [Parameter("bodies.names", value=["ghost", "late"])] + \
        wheel("ghost", (0.5, 0.5, 0.5), frame="rover/ghost") + wheel("late", (1.5, 1.5, 0.5), frame="/rover/late")
    with TerrainHarness(parameter_overrides=params) as h:
        tree = TfTreePublisher(h)
        tree.set("map", "rover/late", (1.2, 1.4, 0.4))
        old = h.node.get_clock().now().nanoseconds - 2_000_000_000  # two seconds ago
        tree.publish(stamp=_time(old))
        h.spin_for(1.0)
        rejected = h.node.guard.rejected
        assert rejected["tf_gap"] > 10  # ghost's frame never came: once a step
        assert rejected["stale_tf"] > 10  # late's only sample is 2 s old (limit 0.25 s)
        assert h.node.sim.time > 0.5  # stepping on
        np.testing.assert_allclose(h.node.sim.body_state("ghost").position, (0.5, 0.5, 0.5))
        np.testing.assert_allclose(h.node.sim.body_state("late").position, (1.5, 1.5, 0.5))
        assert int(h.diagnostics_value("rejected.stale_tf")) > 0
        assert int(h.diagnostics_value("rejected.tf_gap")) > 0
        # Fresh samples move it (the leading '/' of the frame parameter is tf1's, dropped).
        h.spin_for(0.5, every=tree.tick)
        np.testing.assert_allclose(h.node.sim.body_state("late").position, (1.2, 1.4, 0.4), atol=1e-9)


def _time(nanoseconds):
    from builtin_interfaces.msg import Time
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def test_grid_map_layers_match_the_heightmap_cell_by_cell():
    params = grid(36, 28, 0.05, **{"grid.origin_x": -0.4, "grid.origin_y": 0.3, "grid.initial_surface": "hills",
                                   "grid.hills_amplitude": 0.05, "heightmap_full_period_s": 0.0}) + \
        [Parameter("bodies.names", value=["press"])] + wheel("press", (0.4, 0.95, 0.3))
    with TerrainHarness(parameter_overrides=params) as h:
        updates = h.collect(GridMap, "terrain/grid_map_updates")
        height_updates = h.collect(HeightMapUpdate, "terrain/heightmap_updates")
        pose = h.publisher(PoseStamped, "bodies/press/pose")
        ground = float(h.node.sim.surface[13, 16])

        def press():
            msg = PoseStamped()
            msg.header.frame_id = "map"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.4, 0.95, ground + RADIUS - 0.03
            msg.pose.orientation.w = 1.0
            pose.publish(msg)

        full_maps = h.collect(GridMap, "terrain/grid_map", LATCHED)
        heightmaps = h.collect(HeightMap, "terrain/heightmap", LATCHED)
        h.spin_for(1.5, every=press)
        # The last full pair published together (same step, same stamp).
        stamps = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in heightmaps}
        full = next(m for m in reversed(full_maps) if (m.header.stamp.sec, m.header.stamp.nanosec) in stamps)
        heights = stamps[(full.header.stamp.sec, full.header.stamp.nanosec)]
        assert full is not full_maps[0]  # one after the press began
        layers = grid_map_layers(full)
        assert full.layers == ["elevation", "deformation", "sinkage_load"]
        np.testing.assert_array_equal(layers["elevation"], heightmap_array(heights))
        assert grid_map_corner(full) == pytest.approx((heights.info.origin.position.x, heights.info.origin.position.y))
        # grid_map's own indexing, independently: cell (i, j) lies at centre + (L / 2 - (i + 0.5) res),
        # data[j * size_x + i] (Eigen column-major, i along -x, j along -y).
        info = full.info
        nx, ny = round(info.length_x / info.resolution), round(info.length_y / info.resolution)
        assert (nx, ny) == (36, 28)
        data = np.frombuffer(memoryview(full.data[0].data), dtype=np.float32)
        surface = heightmap_array(heights)
        for i, j in [(0, 0), (35, 0), (0, 27), (7, 19), (30, 4)]:
            x = info.pose.position.x + 0.5 * info.length_x - (i + 0.5) * info.resolution
            y = info.pose.position.y + 0.5 * info.length_y - (j + 0.5) * info.resolution
            col = round((x - heights.info.origin.position.x) / heights.info.resolution - 0.5)
            row = round((y - heights.info.origin.position.y) / heights.info.resolution - 0.5)
            assert data[j * nx + i] == surface[row, col], (i, j)
        initial = np.asarray(h.node.sim.initial_heights)
        np.testing.assert_allclose(layers["deformation"], layers["elevation"] - initial, atol=1e-6)
        # The wheel pressed 3 cm: a rut in the deformation, its pressure under it.
        assert layers["deformation"].min() < -0.01
        load = layers["sinkage_load"]
        assert load.max() > 1e3 and np.count_nonzero(load) < 0.1 * load.size
        assert np.all(load[:, :4] == 0.0)
        # Updates are sub-maps with their own centre, holding (at least) the heightmap update of
        # the same step: the GridMap's box also covers where only the contact load changed.
        assert updates, "no grid map update"
        res = heights.info.resolution
        checked = 0
        for update in updates:
            twin = [u for u in height_updates if u.header.stamp == update.header.stamp]
            if not twin:
                continue
            corner = grid_map_corner(update)
            col0 = round((corner[0] - heights.info.origin.position.x) / res)
            row0 = round((corner[1] - heights.info.origin.position.y) / res)
            sub = grid_map_layers(update)["elevation"]
            t = twin[0]
            patch = np.frombuffer(memoryview(t.elevation), dtype=np.float32).reshape(t.height, t.width)
            r, c = t.y - row0, t.x - col0
            assert r >= 0 and c >= 0 and r + t.height <= sub.shape[0] and c + t.width <= sub.shape[1]
            np.testing.assert_array_equal(sub[r:r + t.height, c:c + t.width], patch)
            checked += 1
        assert checked > 0, "no grid map update had a heightmap update of the same step"


def test_traversability_marks_a_fresh_crater_within_one_period():
    params = grid(160, 160, 0.02, **{"traversability.period_s": 0.5})
    with TerrainHarness(parameter_overrides=params) as h:
        first = h.wait_for_message(OccupancyGrid, "terrain/traversability", LATCHED)
        costs = occupancy_grid_array(first)
        assert costs.shape == (160, 160) and np.all(costs == 0)  # flat sand
        assert first.info.resolution == pytest.approx(0.02)
        received = h.collect(OccupancyGrid, "terrain/traversability", LATCHED)
        pub = h.publisher(Explosion, "explosions")
        msg = Explosion(tnt_mass_kg=5.0)
        msg.header.frame_id = "map"
        msg.position.x, msg.position.y, msg.position.z = 1.6, 1.6, 0.0
        pub.publish(msg)
        h.spin_until(lambda: h.node.sim.settled and h.node.requests.explosions_accepted == 1, 20.0)
        settled_at = h.node.get_clock().now()
        assert h.spin_until(lambda: any(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                                        > settled_at.nanoseconds * 1e-9 for m in received), 2.0)
        costs = occupancy_grid_array(received[-1])
        assert np.all(costs >= 0) and np.all(costs <= 100)
        yy, xx = np.mgrid[0:160, 0:160]
        r = np.hypot((xx + 0.5) * 0.02 - 1.6, (yy + 0.5) * 0.02 - 1.6)
        depth = h.node.sim.surface - h.node.sim.initial_heights
        crater = r < 0.5
        assert depth[crater].min() < -0.15
        assert np.any(costs[crater] == 100)  # lethal walls
        assert np.all(costs[r > 1.4] == 0)  # beyond the ejecta and the footprint, untouched


def driven_wheel_run(spin_ratio: float, via_twist: bool = False):
    """A wheel on tf moving along +x at 0.5 m/s, 1.5 cm deep, its rim at spin_ratio x that."""
    speed, depth = 0.5, 0.015
    params = grid(100, 30, 0.02) + [Parameter("bodies.names", value=["wheel"])] + \
        wheel("wheel", (0.3, 0.3, RADIUS - depth), frame="rover/wheel")
    with TerrainHarness(parameter_overrides=params) as h:
        tree = TfTreePublisher(h)
        tree.set("map", "odom", static=True)
        contacts = contacts_of(h, "wheel")
        twist = h.publisher(TwistStamped, "bodies/wheel/twist") if via_twist else None
        omega = spin_ratio * speed / RADIUS
        start = h.node.get_clock().now().nanoseconds * 1e-9

        @at_robot_rate
        def publish():
            now = h.node.get_clock().now()
            t = now.nanoseconds * 1e-9 - start
            tree.set("odom", "rover/base_link", (0.3 + speed * t, 0.3, RADIUS - depth + 0.1))
            spin = (1.0, 0.0, 0.0, 0.0) if via_twist else about_y(omega * t)
            tree.set("rover/base_link", "rover/wheel", (0.0, 0.0, -0.1), spin)
            tree.publish(now.to_msg())
            if twist is not None:
                msg = TwistStamped()
                msg.header.frame_id = "wheel"  # the body's own axes
                msg.header.stamp = now.to_msg()
                msg.twist.angular.y = omega
                twist.publish(msg)

        h.spin_for(1.4, every=publish)
        late = [c for c in contacts[-40:] if c.in_contact]
        assert len(late) > 20
        return (float(np.median([c.slip_ratio for c in late])), float(np.median([c.drawbar_pull_n for c in late])),
                float(np.median([c.normal_load_n for c in late])), late[-1])


@pytest.mark.parametrize("spin_ratio, slip", [(1 / 0.7, 0.3), (0.7, -0.3)])
def test_slip_of_a_wheel_driven_faster_than_it_rolls_and_of_one_braked(spin_ratio, slip):
    measured, pull, load, last = driven_wheel_run(spin_ratio)
    assert measured == pytest.approx(slip, abs=0.05)
    assert load > 5.0
    assert last.forward_speed_mps == pytest.approx(0.5, abs=0.1)
    assert last.wheel_spin_rad_s == pytest.approx(spin_ratio * 0.5 / RADIUS, rel=0.15)
    assert last.slip_angle_rad == pytest.approx(0.0, abs=0.05)
    assert last.contact_area_m2 > 0.0 and last.sinkage_m > 0.005
    if slip < 0:
        assert pull < 0.0  # braked: the soil holds it back


def test_spin_given_on_the_twist_topic_sets_the_slip():
    measured, _, _, last = driven_wheel_run(1 / 0.7, via_twist=True)
    assert measured == pytest.approx(0.3, abs=0.05)
    assert math.isfinite(last.rolling_resistance_torque_nm)


def test_malformed_and_flooding_tf_is_rejected_and_the_body_holds_its_pose():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from terrain_deform.ros.tf_input import TF_QOS
    params = grid(40, 40, 0.05) + [Parameter("bodies.names", value=["wheel"])] + \
        wheel("wheel", (1.0, 1.0, 0.5), frame="rover/wheel")
    with TerrainHarness(parameter_overrides=params) as h:
        pub = h.probe.create_publisher(TFMessage, "/tf", TF_QOS)
        h.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
        rng = np.random.default_rng(7)
        bad = [((math.nan, 0, 0), (1, 0, 0, 0), "map", "rover/wheel"),
               ((0, 0, 0), (0, 0, 0, 0), "map", "rover/wheel"),
               ((0, 0, 0), (2, 0, 0, 0), "map", "rover/wheel"),
               ((0, 0, math.inf), (1, 0, 0, 0), "map", "rover/wheel"),
               ((0, 0, 0), (1, 0, 0, 0), "", "rover/wheel"),
               ((0, 0, 0), (1, 0, 0, 0), "rover/wheel", "rover/wheel"),
               ((1e308, 0, 0), (1, 0, 0, 0), "m" * 10_000, "rover/wheel")]
        sent = 0
        for _ in range(300):  # a flood, 20 transforms a message
            msg = TFMessage()
            for _sample in range(20):
                t, q, parent, child = bad[int(rng.integers(len(bad)))]
                sample = TransformStamped()
                sample.header.frame_id, sample.child_frame_id = parent, child
                sample.header.stamp = h.node.get_clock().now().to_msg()
                sample.transform.translation.x, sample.transform.translation.y, sample.transform.translation.z = t
                r = sample.transform.rotation
                r.w, r.x, r.y, r.z = (float(v) for v in q)
                msg.transforms.append(sample)
                sent += 1
            pub.publish(msg)
            h.executor.spin_once(timeout_sec=0.0)
        h.spin_for(1.0)
        rejected = h.node.guard.rejected
        assert rejected["bad_tf"] > 0.5 * sent  # (the middleware may drop some of a flood)
        # 1e308 m is a finite, normalised transform, so the tree takes it; the pose check refuses it.
        assert rejected["pose_jump"] > 0 or rejected["tf_gap"] > 0
        np.testing.assert_allclose(h.node.sim.body_state("wheel").position, (1.0, 1.0, 0.5))
        assert h.node.step_errors == 0 and h.node.sim.time > 0.5


def test_traversability_limits_change_at_run_time_and_republish():
    from rcl_interfaces.srv import SetParameters
    params = grid(60, 60, 0.02, **{"grid.initial_surface": "hills", "grid.hills_amplitude": 0.3})
    with TerrainHarness(parameter_overrides=params) as h:
        received = h.collect(OccupancyGrid, "terrain/traversability", LATCHED)
        assert h.spin_until(lambda: len(received) >= 1, 5.0)
        before = occupancy_grid_array(received[-1])
        request = SetParameters.Request(parameters=[Parameter("traversability.max_slope_deg", value=2.0)
                                                    .to_parameter_msg()])
        result = h.call(SetParameters, "/terrain_deform/set_parameters", request)
        assert result.results[0].successful
        assert h.spin_until(lambda: len(received) >= 2, 5.0)
        after = occupancy_grid_array(received[-1])
        assert np.count_nonzero(after == 100) > np.count_nonzero(before == 100)
        refused = SetParameters.Request(parameters=[Parameter("traversability.max_slope_deg", value=95.0)
                                                    .to_parameter_msg()])
        assert not h.call(SetParameters, "/terrain_deform/set_parameters", refused).results[0].successful
