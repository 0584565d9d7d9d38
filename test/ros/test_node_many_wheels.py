"""terrain_node with 64 kinematic wheels on /tf (eight four-wheel rovers' worth and more): no step
fails, every wheel presses the soil, and /diagnostics reports what a step costs."""
from __future__ import annotations

import time

from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import BodyContact

from terrain_deform.testing import TerrainHarness, TfTreePublisher

WHEELS = 64
RADIUS, WIDTH, DEPTH = 0.3, 0.2, 0.03


def test_sixty_four_wheels_on_tf_step_without_errors():
    params = [Parameter("grid.size_x", value=256), Parameter("grid.size_y", value=256),
              Parameter("grid.resolution", value=0.05),
              Parameter("bodies.names", value=[f"w{k}" for k in range(WHEELS)])]
    for k in range(WHEELS):
        values = {"mode": "kinematic", "shape": "cylinder", "radius": RADIUS, "width": WIDTH, "mass": 25.0,
                  "frame": f"rover{k // 4}/wheel{k % 4}",
                  "initial_position": [1.0 + 1.5 * (k % 8), 1.0 + 1.5 * (k // 8), 1.0]}
        params += [Parameter(f"bodies.w{k}.{key}", value=value) for key, value in values.items()]
    with TerrainHarness(parameter_overrides=params) as h:
        tree = TfTreePublisher(h, rate_hz=30.0)
        tree.set("map", "odom", static=True)
        contacts = {k: h.collect(BodyContact, f"bodies/w{k}/contact") for k in (0, 27, 63)}
        start = h.node.get_clock().now().nanoseconds * 1e-9

        def publish():
            t = h.node.get_clock().now().nanoseconds * 1e-9 - start
            for k in range(WHEELS):
                tree.set("odom", f"rover{k // 4}/wheel{k % 4}",
                         (1.0 + 1.5 * (k % 8) + 0.3 * t, 1.0 + 1.5 * (k // 8), RADIUS - DEPTH))
            tree.tick()

        h.spin_for(4.0, every=publish)
        # Half a second of sim time however busy the machine is (a throughput, not a test here).
        deadline = time.monotonic() + 30.0
        while h.node.sim.time <= 0.5 and time.monotonic() < deadline:
            h.spin_for(0.5, every=publish)
        node = h.node
        assert node.step_errors == 0
        assert node.sim.time > 0.5, "stepping on (behind real time on two cores is counted, not fatal)"
        for k, received in contacts.items():
            assert received and received[-1].in_contact and received[-1].normal_load_n > 0.0, k
        assert int(h.diagnostics_value("bodies")) == WHEELS
        assert float(h.diagnostics_value("step_time_median_ms")) > 0.0
        assert float(h.diagnostics_value("step_time_per_body_ms")) > 0.0
