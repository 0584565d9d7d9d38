"""What upstream consumers of the node read, held against their own rules (grid_map, nav2's
lifecycle manager and costmap, tf2, rclpy's parameter files, diagnostic_updater, rosdep)."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import uuid
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import rclpy
import yaml
from bond.msg import Status
from diagnostic_msgs.msg import DiagnosticArray
from grid_map_msgs.msg import GridMap
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from nav_msgs.msg import OccupancyGrid, Odometry
from process_clients import client_node
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import HeightMap
from terrain_deform_msgs.srv import Explode
from tf2_msgs.msg import TFMessage

from terrain_deform.core.types import BodyMode, BodyShape
from terrain_deform.ros.bond import BOND_PUB_QOS, BOND_SUB_QOS
from terrain_deform.ros.convert import heightmap_array
from terrain_deform.ros.lifecycle_node import TerrainLifecycleNode
from terrain_deform.ros.node import TerrainNode
from terrain_deform.testing import LATCHED, TerrainHarness, grid_map_layers
from terrain_deform.testing.process import NodeProcess, spin_until

REPO = pathlib.Path(__file__).resolve().parents[2]
SMALL = [Parameter("grid.size_x", value=48), Parameter("grid.size_y", value=48),
         Parameter("grid.resolution", value=0.25), Parameter("heightmap_rate_hz", value=20.0),
         Parameter("heightmap_full_period_s", value=1.0)]


def test_the_readmes_params_file_reaches_a_namespaced_node():
    """rclpy matches a parameters file's key against the node's fully qualified name: the README's
    `--params-file config/terrain.yaml -r __ns:=/sim` must still configure the node."""
    for namespace in ("/sim", "/robots/r1"):
        context = Context()
        rclpy.init(context=context, args=["--ros-args", "--params-file", str(REPO / "config" / "terrain.yaml"),
                                          "-r", f"__ns:={namespace}"])
        try:
            node = TerrainNode(context=context)
            try:
                assert node.get_namespace() == namespace
                assert [b.name for b in node.sim.bodies] == ["wheel"]  # the file's one example body
                assert node.get_parameter("grid.size_x").value == 256
            finally:
                node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)


def readme_robot_params() -> str:
    """The parameters block of the README's *Using it with a robot*."""
    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("## Using it with a robot"):]
    return section[section.index("```yaml\n") + len("```yaml\n"):section.index("```\n", section.index("```yaml"))]


def test_the_readmes_robot_params_give_four_wheels_on_tf(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text(readme_robot_params())
    context = Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", str(path), "-r", "__ns:=/rover"])
    try:
        node = TerrainNode(context=context)
        try:
            bodies = {b.name: b for b in node.sim.bodies}
            assert sorted(bodies) == ["wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr"]
            assert all(b.shape == BodyShape.CYLINDER and b.mode == BodyMode.KINEMATIC for b in bodies.values())
            assert node.body_frames == {name: f"rover/{name}" for name in bodies}
            assert node.tf_input is not None
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_latched_full_maps_hold_the_final_terrain_after_a_charge():
    """A grid_map consumer reads terrain/grid_map alone; a late HeightMap consumer the latched
    full map: neither may lag the terrain once a crater has settled."""
    with TerrainHarness(parameter_overrides=SMALL) as h:
        maps = h.collect(HeightMap, "terrain/heightmap", LATCHED)
        grid_maps = h.collect(GridMap, "terrain/grid_map", LATCHED)
        assert h.spin_until(lambda: maps and grid_maps, 10.0)
        request = Explode.Request()
        request.header.frame_id = "map"
        request.position.x = request.position.y = 6.0
        request.tnt_mass_kg = 1.0
        assert h.call(Explode, "terrain_deform/explode", request).accepted
        sim = h.node.sim
        assert h.spin_until(lambda: sim.time > 1.0 and not sim.blasts, 30.0)
        # Settled: no height change for a while, then one full period more.
        last = sim.surface.copy()
        quiet_since = sim.time
        while sim.time - quiet_since < 1.0:
            h.spin_for(0.1)
            if not np.array_equal(sim.surface, last):
                last, quiet_since = sim.surface.copy(), sim.time
        h.spin_for(1.5)
        terrain = sim.surface
        assert float(np.abs(terrain).max()) > 0.05, "the charge made a crater"
        np.testing.assert_allclose(heightmap_array(maps[-1]), terrain, atol=1e-6)
        elevation = grid_map_layers(grid_maps[-1])["elevation"]
        np.testing.assert_allclose(elevation, terrain, atol=1e-6)  # decoded into the heightmap order


# nav2_costmap_2d's StaticLayer::interpretValue (navigation2 jazzy, plugins/static_layer.cpp) and
# cost_values.hpp, transcribed: the value arrives as an unsigned char (-1 is 255).
NO_INFORMATION, LETHAL_OBSTACLE, FREE_SPACE = 255, 254, 0


def nav2_interpret_value(value: int, trinary_costmap: bool, lethal_cost_threshold: int, track_unknown_space: bool,
                         unknown_cost_value: int = 255) -> int:
    value &= 0xFF
    if track_unknown_space and value == unknown_cost_value:
        return NO_INFORMATION
    if not track_unknown_space and value == unknown_cost_value:
        return FREE_SPACE
    if value >= lethal_cost_threshold:
        return LETHAL_OBSTACLE
    if trinary_costmap:
        return FREE_SPACE
    return int(value / lethal_cost_threshold * LETHAL_OBSTACLE)


def documented_costmap_parameters() -> dict:
    """The static layer settings config/nav2_costmap.yaml documents for terrain/traversability."""
    text = yaml.safe_load((REPO / "config" / "nav2_costmap.yaml").read_text())
    params = text["global_costmap"]["global_costmap"]["ros__parameters"]
    layer = params["terrain_layer"]
    assert layer["plugin"] == "nav2_costmap_2d::StaticLayer"
    assert layer["map_topic"] == "/terrain/traversability" and layer["map_subscribe_transient_local"] is True
    return {"trinary_costmap": params["trinary_costmap"], "lethal_cost_threshold": params["lethal_cost_threshold"],
            "track_unknown_space": params["track_unknown_space"]}


def test_nav2s_defaults_flatten_the_gradient_and_the_documented_settings_keep_it():
    costs = np.arange(0, 101)
    defaults = [nav2_interpret_value(int(v), True, 100, False) for v in costs]
    assert set(defaults[1:100]) == {FREE_SPACE}, "nav2's trinary default makes 1-99 free"
    settings = documented_costmap_parameters()
    kept = np.array([nav2_interpret_value(int(v), **settings) for v in costs])
    assert kept[0] == FREE_SPACE and kept[100] == LETHAL_OBSTACLE
    assert np.all(np.diff(kept) >= 0) and len(set(kept[1:100])) == 99  # every step of the gradient survives
    assert np.all(kept[1:100] < LETHAL_OBSTACLE)


def test_a_published_costmap_reaches_nav2_with_its_gradient():
    hills = [Parameter("grid.initial_surface", value="hills"), Parameter("grid.hills_amplitude", value=0.4)]
    with TerrainHarness(parameter_overrides=SMALL + hills) as h:
        grid = h.wait_for_message(OccupancyGrid, "terrain/traversability", LATCHED)
    values = np.asarray(grid.data, dtype=np.int16)
    assert np.any((values > 0) & (values < 100)), "hills give intermediate costs"
    settings = documented_costmap_parameters()
    nav2 = np.array([nav2_interpret_value(int(v), **settings) for v in values])
    intermediate = (values > 0) & (values < 100)
    assert np.all((nav2[intermediate] > FREE_SPACE) & (nav2[intermediate] < LETHAL_OBSTACLE))
    assert np.all(nav2[values == 100] == LETHAL_OBSTACLE) and np.all(nav2[values == 0] == FREE_SPACE)


def test_package_xml_names_the_python_tf2_package_and_bond():
    root = ET.parse(REPO / "package.xml").getroot()
    exec_depends = {e.text for e in root.iter("exec_depend")}
    assert "tf2_ros_py" in exec_depends and "tf2_ros" not in exec_depends  # rosdep: python3 tf2_ros module
    assert {"bond", "lifecycle_msgs", "tf2_msgs", "grid_map_msgs"} <= exec_depends


def _lifecycle(h, transition):
    return h.call(ChangeState, "terrain_deform/change_state",
                  ChangeState.Request(transition=Transition(id=transition))).success


def test_configure_cleanup_cycles_leave_no_managed_entity_behind():
    with TerrainHarness(parameter_overrides=SMALL, node_class=TerrainLifecycleNode) as h:
        counts = []
        for _ in range(3):
            assert _lifecycle(h, Transition.TRANSITION_CONFIGURE)
            counts.append(len(h.node._managed_entities))
            assert _lifecycle(h, Transition.TRANSITION_CLEANUP)
            assert len(h.node._managed_entities) == 0
        assert counts[0] > 0 and counts == [counts[0]] * 3


def test_nav2s_lifecycle_manager_finds_a_bond_after_activate():
    """The manager's side of nav2_lifecycle_manager's createBondConnection, by bond_core's
    protocol: a Status with the node's name as id and the manager's own instance id, and the
    bond is formed when the server's Status with that id arrives active; deactivate breaks it."""
    with TerrainHarness(parameter_overrides=SMALL, node_class=TerrainLifecycleNode, namespace="sim") as h:
        heard: list[Status] = []
        h.probe.create_subscription(Status, "bond", heard.append, BOND_SUB_QOS)
        manager = h.probe.create_publisher(Status, "bond", BOND_PUB_QOS)
        manager_id = str(uuid.uuid4())

        def beat(active=True):
            manager.publish(Status(id="terrain_deform", instance_id=manager_id, active=active,
                                   heartbeat_timeout=4.0, heartbeat_period=0.1))

        def server_alive():
            return any(m.id == "terrain_deform" and m.instance_id != manager_id and m.active for m in heard)

        assert _lifecycle(h, Transition.TRANSITION_CONFIGURE)
        h.spin_for(0.3)
        assert not server_alive(), "no bond before activate (nav2 makes it after)"
        assert _lifecycle(h, Transition.TRANSITION_ACTIVATE)
        # The manager waits bond_timeout / 2 = 2 s for the bond to form.
        assert h.spin_until(server_alive, 2.0), "nav2_lifecycle_manager would abort the bringup"
        beat()
        assert h.spin_until(lambda: h.node.bond is not None and h.node.bond.formed, 2.0)
        server = next(m for m in heard if m.instance_id != manager_id)
        assert server.heartbeat_period == pytest.approx(0.1) and len(server.instance_id) == 36
        heard.clear()
        assert _lifecycle(h, Transition.TRANSITION_DEACTIVATE)
        assert h.spin_until(lambda: any(m.id == "terrain_deform" and not m.active for m in heard), 2.0)


def test_odometry_names_a_frame_that_is_on_tf_and_diagnostics_follow_the_updater():
    bodies = [Parameter("bodies.names", value=["ball", "probe"]),
              Parameter("bodies.ball.mode", value="dynamic"), Parameter("bodies.ball.radius", value=0.6),
              Parameter("bodies.ball.frame", value="/ball/base_link"),
              Parameter("bodies.ball.initial_position", value=[6.0, 6.0, 0.8]),
              Parameter("bodies.probe.mode", value="dynamic"), Parameter("bodies.probe.radius", value=0.5),
              Parameter("bodies.probe.initial_position", value=[3.0, 3.0, 0.6])]
    with TerrainHarness(parameter_overrides=SMALL + bodies) as h:
        odometry = h.collect(Odometry, "bodies/ball/odom")
        tf = h.collect(TFMessage, "/tf")
        diagnostics = h.collect(DiagnosticArray, "/diagnostics")
        assert h.spin_until(lambda: odometry and tf and diagnostics, 10.0)
    assert odometry[-1].child_frame_id == "ball/base_link"  # one leading slash stripped, as tf2 does
    children = {t.child_frame_id: t for m in tf for t in m.transforms}
    assert set(children) == {"ball/base_link", "probe"}
    sample = children["ball/base_link"]
    assert sample.header.frame_id == "map"
    assert abs(sample.transform.translation.z - odometry[-1].pose.pose.position.z) < 0.05
    status = diagnostics[-1].status[0]
    assert status.name == "terrain_deform: simulation"  # "<node name>: <task>", as diagnostic_updater
    assert status.hardware_id == "none"  # the updater's word for what is no device


@pytest.mark.timeout(180)
def test_a_start_after_make_setup_compiles_nothing():
    """`make setup` fills numba's cache: a new process loads every kernel from it, and a scene
    as users run one after the warm-up (wheels on a 2 cm grid, every body sampled at its nodes)
    compiles nothing either. (Its time, a few seconds, is in the note; tests assert no wall-clock
    times.)"""
    code = ("from terrain_deform.core.warmup import warm_up, uncompiled, dispatchers\n"
            "from terrain_deform.core.scenes import wheel_square\n"
            "warm_up()\nsim = wheel_square(2, 160)\nfor _ in range(3):\n    sim.step()\n"
            "print(len(dispatchers()), uncompiled())\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=170,
                            env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert result.returncode == 0, result.stderr[-2000:]
    count, compiled = result.stdout.strip().split(" ", 1)
    assert int(count) > 50 and compiled == "[]", \
        f"compiled at start (after editing the core, `make setup` fills the cache again): {result.stdout}"


@pytest.mark.timeout(120)
def test_the_readmes_command_line_as_a_process_configures_bonds_and_publishes(tmp_path):
    """terrain_lifecycle_node started as a user starts it (`--params-file config/terrain.yaml
    -r __ns:=/sim`), driven from this process as nav2_lifecycle_manager drives it: configure,
    activate, then the bond; the file's body publishes its contact under the namespace."""
    from terrain_deform_msgs.msg import BodyContact
    exe = os.path.join(os.path.dirname(sys.executable), "terrain_lifecycle_node")
    if not os.path.exists(exe):
        pytest.skip("terrain_lifecycle_node is not installed (run make setup)")
    domain = 60
    node = NodeProcess(["--params-file", REPO / "config" / "terrain.yaml", "-r", "__ns:=/sim"],
                       program="terrain_lifecycle_node", domain_id=domain, output="pipe")
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    try:
        manager = rclpy.create_node("lifecycle_manager_probe", context=context)
        executor.add_node(manager)
        heard: list[Status] = []
        contacts: list = []
        manager.create_subscription(Status, "/sim/bond", heard.append, BOND_SUB_QOS)
        manager.create_subscription(BodyContact, "/sim/bodies/wheel/contact", contacts.append, 10)
        bond_pub = manager.create_publisher(Status, "/sim/bond", BOND_PUB_QOS)
        change = manager.create_client(ChangeState, "/sim/terrain_deform/change_state")

        def transition(transition_id):
            future = change.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
            assert spin_until(executor, future.done, 60.0), "no answer from change_state"
            return future.result().success

        assert spin_until(executor, change.service_is_ready, 60.0), "the node's lifecycle services never came up"
        assert transition(Transition.TRANSITION_CONFIGURE)
        assert transition(Transition.TRANSITION_ACTIVATE)
        manager_id = str(uuid.uuid4())
        assert spin_until(executor, lambda: any(m.id == "terrain_deform" and m.active for m in heard), 2.0), \
            "nav2_lifecycle_manager would abort the bringup: no bond within bond_timeout / 2"
        bond_pub.publish(Status(id="terrain_deform", instance_id=manager_id, active=True,
                                heartbeat_timeout=4.0, heartbeat_period=0.1))
        assert spin_until(executor, lambda: len(contacts) > 5, 10.0), "the params file's body is not there"
        assert transition(Transition.TRANSITION_DEACTIVATE)
        assert spin_until(executor, lambda: any(m.id == "terrain_deform" and not m.active for m in heard), 2.0)
        manager.destroy_node()
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        _, out = node.stop()
    assert "Traceback" not in out, out


@pytest.mark.timeout(120)
def test_a_bucket_and_a_blade_from_a_params_file_dig_in_a_node_process(tmp_path):
    """terrain_node started as the README starts it, on a params file that declares a bucket
    (`shape: bucket`) and a blade (`cutting: true`); driven on their pose topics from this process,
    the bucket's BodyContact fills with its load and the blade's carries the draught."""
    import math
    import time

    from geometry_msgs.msg import PoseStamped
    from terrain_deform_msgs.msg import BodyContact
    exe = os.path.join(os.path.dirname(sys.executable), "terrain_node")
    if not os.path.exists(exe):
        pytest.skip("terrain_node is not installed (run make setup)")
    bodies = {"bucket": {"shape": "bucket", "size": [0.4, 0.5, 0.3], "initial_position": [0.5, 0.5, 0.1]},
              "blade": {"shape": "box", "size": [0.05, 0.5, 0.3], "cutting": True,
                        "initial_position": [0.5, 1.1, 0.05]}}
    params = {"grid.size_x": 100, "grid.size_y": 80, "grid.resolution": 0.02, "bodies.names": list(bodies),
              "persistence.directory": str(tmp_path)}
    for name, body in bodies.items():
        settings = {**body, "mode": "kinematic", "mass": 80.0}
        params.update({f"bodies.{name}.{key}": value for key, value in settings.items()})
    params_file = tmp_path / "dig.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    domain = 61
    node = NodeProcess(["--params-file", params_file], domain_id=domain, output="pipe")
    try:
        with client_node("dig_client", domain) as (client, executor):
            contacts: dict[str, list] = {name: [] for name in bodies}
            pubs = {}
            for name in bodies:
                client.create_subscription(BodyContact, f"/bodies/{name}/contact", contacts[name].append, 10)
                pubs[name] = client.create_publisher(PoseStamped, f"/bodies/{name}/pose", 10)
            assert spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60.0)
            start = time.monotonic()
            while (elapsed := time.monotonic() - start) < 2.0:  # both at 0.2 m/s, 5 cm deep, mouth first
                for name, body in bodies.items():
                    pose = PoseStamped()
                    pose.header.frame_id = "map"
                    pose.pose.orientation.w = 1.0
                    x, y, z = body["initial_position"]
                    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x + 0.2 * elapsed, y, z
                    pubs[name].publish(pose)
                executor.spin_once(timeout_sec=0.01)
            assert spin_until(executor, lambda: contacts["bucket"] and contacts["blade"], 5.0)
            assert max(m.load_volume_m3 for m in contacts["bucket"] if math.isfinite(m.load_volume_m3)) > 0.005
            assert max(m.draught_n for m in contacts["blade"] if math.isfinite(m.draught_n)) > 100.0
    finally:
        _, out = node.stop()
    assert "Traceback" not in out, out


@pytest.mark.timeout(120)
def test_a_world_node_process_latches_each_windows_grid_map_where_get_heights_confirms_it(tmp_path):
    """terrain_node started as the README starts it (`--params-file`, `-r __ns:=/sim`) on a world
    (grid.world_size_*): a wheel driven along on its pose topic from this process moves the window;
    the latched GridMap this process reads after the moves, placed by grid_map's own indexing
    (cell (i, j) at centre + (L / 2 - (i + 0.5) res), data[j * nx + i]), is the window the node
    reports, and its cells agree with ~/get_heights there."""
    import time

    from geometry_msgs.msg import PoseStamped
    from terrain_deform_msgs.srv import GetHeights
    if not os.path.exists(os.path.join(os.path.dirname(sys.executable), "terrain_node")):
        pytest.skip("terrain_node is not installed (run make setup)")
    params = {"grid.size_x": 128, "grid.size_y": 128, "grid.resolution": 0.05, "grid.world_size_x": 4096,
              "grid.world_size_y": 4096, "grid.world_tile_nodes": 32, "heightmap_rate_hz": 20.0,
              "bodies.names": ["wheel"], "bodies.wheel.mode": "kinematic", "bodies.wheel.shape": "cylinder",
              "bodies.wheel.radius": 0.1, "bodies.wheel.width": 0.08, "bodies.wheel.mass": 5.0,
              "bodies.wheel.initial_position": [100.0, 100.0, 0.1], "persistence.directory": str(tmp_path)}
    params_file = tmp_path / "world.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    domain = 63
    node = NodeProcess(["--params-file", params_file, "-r", "__ns:=/sim"], domain_id=domain, output="pipe")
    try:
        with client_node("world_client", domain) as (client, executor):
            maps: list = []
            client.create_subscription(GridMap, "/sim/terrain/grid_map", maps.append, LATCHED)
            pose_pub = client.create_publisher(PoseStamped, "/sim/bodies/wheel/pose", 10)
            heights = client.create_client(GetHeights, "/sim/terrain_deform/get_heights")
            assert spin_until(executor, lambda: pose_pub.get_subscription_count() > 0 and maps, 60.0)
            first = maps[-1].info.pose.position.x
            start = time.monotonic()
            while (elapsed := time.monotonic() - start) < 4.0:  # 2 m/s, 2 cm into the soil: 8 m
                pose = PoseStamped()
                pose.header.frame_id = "map"
                pose.pose.orientation.w = 1.0
                pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 100.0 + 2.0 * elapsed, 100.0, 0.08
                pose_pub.publish(pose)
                executor.spin_once(timeout_sec=0.01)
            spin_until(executor, lambda: False, 1.0)  # the node steps on; the last latched map arrives
            grid_map = maps[-1]
            info = grid_map.info
            assert info.pose.position.x > first + 4.0  # the window moved on with the wheel
            nx, ny = round(info.length_x / info.resolution), round(info.length_y / info.resolution)
            assert (nx, ny) == (128, 128)
            data = np.frombuffer(memoryview(grid_map.data[0].data), dtype=np.float32).reshape(ny, nx)
            i, j = np.meshgrid(np.arange(0, nx, 8), np.arange(0, ny, 8))
            x = info.pose.position.x + 0.5 * info.length_x - (i + 0.5) * info.resolution
            y = info.pose.position.y + 0.5 * info.length_y - (j + 0.5) * info.resolution
            behind = x < 100.0 + 2.0 * 4.0 - 1.0  # where the soil has stopped moving
            assert spin_until(executor, heights.service_is_ready, 10.0)
            future = heights.call_async(GetHeights.Request(x=x[behind].tolist(), y=y[behind].tolist()))
            assert spin_until(executor, future.done, 10.0)
            answer = future.result()
            assert all(answer.valid)
            np.testing.assert_allclose(np.asarray(answer.z), data[j[behind], i[behind]], atol=1e-4)
            assert np.min(data[j[behind], i[behind]]) < -0.01  # the rut is among the cells compared
    finally:
        _, out = node.stop()
    assert "Traceback" not in out, out
