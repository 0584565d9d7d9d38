"""A client that integrates a wheel's height from terrain_node's contact laws over ROS: poses on
bodies/<name>/pose, laws back on bodies/<name>/contact, one step late at the least, later when the
client holds them back, against the explicit client that flies off."""
from __future__ import annotations

import collections

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import BodyContact
from terramechanics_cases import wheel_at_rest

from terrain_deform.convert import contact_law_from_msg
from terrain_deform.core.contact_law import ContactCoupling
from terrain_deform.testing import TerrainHarness

MASS, RADIUS, WIDTH, GRAVITY = 25.0, 0.3, 0.2, 9.81
CENTRE = 0.8


def _client_over_ros(extra_delay: int, seconds: float, law: bool = True):
    params = [Parameter("grid.size_x", value=80), Parameter("grid.size_y", value=80),
              Parameter("grid.resolution", value=0.02), Parameter("material", value="sand"),
              Parameter("bodies.names", value=["wheel"])]
    body = {"mode": "kinematic", "shape": "cylinder", "radius": RADIUS, "width": WIDTH, "mass": MASS,
            "initial_position": [CENTRE, CENTRE, RADIUS]}
    params += [Parameter(f"bodies.wheel.{key}", value=value) for key, value in body.items()]
    with TerrainHarness(parameter_overrides=params) as h:
        pose_pub = h.publisher(PoseStamped, "bodies/wheel/pose")
        held = collections.deque(maxlen=extra_delay + 1)
        coupling = ContactCoupling(memory=extra_delay + 4)
        x, v = np.array([CENTRE, CENTRE, RADIUS]), np.zeros(3)
        dt = h.node.sim.dt
        sinkage = []

        def on_contact(msg: BodyContact) -> None:
            nonlocal x, v
            held.append(msg)
            used = held[0]
            if law:
                coupling.update(contact_law_from_msg(used))
                v = coupling.step(MASS, x, v, dt, external=(0.0, 0.0, -MASS * GRAVITY), free=(False, False, True))
            else:
                v[2] += dt * (used.wrench.force.z / MASS - GRAVITY)
            x = x + dt * v
            sinkage.append(RADIUS - x[2])
            pose = PoseStamped()
            pose.header.frame_id = "map"
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(c) for c in x)
            pose.pose.orientation.w = 1.0
            pose_pub.publish(pose)

        h.node.create_subscription(BodyContact, "bodies/wheel/contact", on_contact, 10)
        steps = int(seconds / dt)
        h.spin_until(lambda: len(sinkage) >= steps or abs(x[2]) > 5.0, timeout_s=20.0 * seconds)
        assert h.node.step_errors == 0
        return np.array(sinkage)


@pytest.mark.parametrize("extra_delay", [0, 2])
def test_a_client_integrating_the_law_over_ros_settles_where_the_terrain_does(extra_delay):
    sinkage = _client_over_ros(extra_delay, seconds=5.0)
    own = wheel_at_rest(load=MASS * GRAVITY, seconds=4.0)[0]
    settled = float(sinkage[-30:].mean())
    assert np.all(np.isfinite(sinkage)) and len(sinkage) >= 250
    assert sinkage.max() - settled <= 0.2 * settled
    assert settled == pytest.approx(own, rel=0.3)


def test_the_explicit_client_over_ros_flies_off():
    sinkage = _client_over_ros(0, seconds=2.0, law=False)
    assert np.abs(sinkage).max() > 0.3
