"""terrain_node as a process: kill -9 it, start it again on its autosave, find the terrain."""
import os
import signal
import sys
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from terrain_deform_msgs.msg import Explosion
from terrain_deform_msgs.srv import GetHeights

from terrain_deform.core.persistence import TEMP_PREFIX, load_map
from terrain_deform.testing.process import NodeProcess, spin_until

EXE = os.path.join(os.path.dirname(sys.executable), "terrain_node")
DOMAIN_ID = 57  # away from the default domain, so other ROS processes on the machine do not interfere
pytestmark = pytest.mark.skipif(not os.path.exists(EXE), reason="terrain_node is not installed (run make setup)")


def _params_file(tmp_path, size, resolution, autosave_period_s, initial_surface="flat"):
    path = tmp_path / f"params-{time.monotonic_ns()}.yaml"
    path.write_text(f"""/**:
  ros__parameters:
    grid: {{size_x: {size}, size_y: {size}, resolution: {resolution}, initial_surface: "{initial_surface}"}}
    material: sand
    persistence: {{directory: "{tmp_path / 'maps'}", autosave_period_s: {autosave_period_s}}}
    bodies:
      names: [press]
      press: {{mode: kinematic, radius: 0.5, initial_position: [2.0, 12.0, 3.0]}}
""")
    return path


def _start(params_file):
    return NodeProcess(["--params-file", params_file], domain_id=DOMAIN_ID).proc


class Client:
    """A separate rclpy context on the test's domain, talking to the node process."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = Node("kill_restart_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.heights = self.node.create_client(GetHeights, "/terrain_deform/get_heights")
        self.explosions = self.node.create_publisher(Explosion, "/explosions", 10)
        self.poses = self.node.create_publisher(PoseStamped, "/bodies/press/pose", 10)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, condition, timeout_s):
        return spin_until(self.executor, condition, timeout_s)

    def wait_for_node(self, timeout_s=240.0):  # a fresh install compiles the kernels first
        assert self.spin_until(lambda: self.heights.service_is_ready() and self.explosions.get_subscription_count()
                               and self.poses.get_subscription_count(), timeout_s), "node did not come up"

    def heights_at(self, x, y):
        request = GetHeights.Request(x=list(map(float, x)), y=list(map(float, y)))
        # A service seen as ready may not yet have matched our response reader: ask again.
        for _ in range(5):
            future = self.heights.call_async(request)
            if self.spin_until(future.done, 3.0):
                return np.asarray(future.result().z)
            self.heights.remove_pending_request(future)
        raise AssertionError("get_heights did not answer")

    def drive_press(self, x0, x1, y, z, speed=1.0, rate=30.0):
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.pose.orientation.w = 1.0
        for x in np.arange(x0, x1, speed / rate):
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), y, z
            self.poses.publish(msg)
            self.spin_until(lambda: False, 1.0 / rate)
        msg.pose.position.z = 3.0  # lift it clear
        self.poses.publish(msg)


def _wait_until_settled(client, x, y, timeout_s=30.0):
    last = client.heights_at(x, y)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        client.spin_until(lambda: False, 0.5)
        now = client.heights_at(x, y)
        if np.array_equal(now, last):
            return now
        last = now
    raise AssertionError("terrain did not settle")


def test_a_killed_node_restarts_on_its_autosave_with_crater_and_rut(tmp_path):
    xs, ys = np.meshgrid(np.arange(0.125, 16.0, 0.25), np.arange(0.125, 16.0, 0.25))
    x, y = xs.ravel(), ys.ravel()
    client = Client()
    proc = _start(_params_file(tmp_path, 64, 0.25, 2.0))
    try:
        client.wait_for_node()
        charge = Explosion()
        charge.header.frame_id = "map"
        charge.position.x, charge.position.y, charge.tnt_mass_kg = 10.0, 5.0, 20.0
        client.explosions.publish(charge)
        client.drive_press(2.0, 7.0, 12.0, 0.42)  # 8 cm into the sand, along y = 12
        before = _wait_until_settled(client, x, y)
        time.sleep(3.0)  # at least one autosave after the terrain settled
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    rut = before[(np.abs(y - 12.0) < 0.2) & (x > 3.0) & (x < 6.0)]
    assert before.min() < -0.3 and rut.max() < -0.01, "no crater or no rut was made"

    proc = _start(_params_file(tmp_path, 64, 0.25, 0.0, initial_surface=tmp_path / "maps" / "autosave"))
    try:
        client.wait_for_node()
        after = client.heights_at(x, y)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        client.close()
    print(f"after kill -9 and restart: largest height difference {np.max(np.abs(after - before)):.2e} m")
    np.testing.assert_allclose(after, before, atol=1e-3)


def test_a_node_killed_during_a_save_leaves_the_previous_autosave_loadable(tmp_path):
    autosave = tmp_path / "maps" / "autosave"
    params = _params_file(tmp_path, 1024, 0.05, 0.05)  # 4 MB a save, one every 50 ms
    for _attempt in range(3):
        proc = _start(params)
        caught = False
        try:
            deadline = time.monotonic() + 240.0
            while time.monotonic() < deadline and proc.poll() is None:
                committed = (autosave / "map.yaml").exists()
                if committed and any(p.name.startswith(TEMP_PREFIX) for p in autosave.iterdir()):
                    proc.send_signal(signal.SIGKILL)
                    proc.wait(10)
                    # Still there after the process died: the kill came in the middle of a write.
                    caught = any(p.name.startswith(TEMP_PREFIX) for p in autosave.iterdir())
                    break
                time.sleep(0.0005)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        if caught:
            break
    assert caught, "never killed the node in the middle of a save"
    terrain = load_map(autosave)
    assert terrain.heights.shape == (1024, 1024)
    np.testing.assert_array_equal(terrain.heights, 0.0)
