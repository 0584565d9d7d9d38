"""A client that integrates a wheel's height from terrain_node's contact laws over ROS, in lockstep
(bridges.ros_terrain: the client owns /clock, the node steps when the wheel's pose for its step is
in): with the law as it comes and held back two steps, against the explicit client, which flies off."""
from __future__ import annotations

import collections

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from terramechanics_cases import wheel_at_rest

from terrain_deform.bridges.ros_terrain import TerrainOverRos
from terrain_deform.core import GridGeometry, RigidBody
from terrain_deform.core.contact_law import ContactCoupling
from terrain_deform.testing import TerrainHarness

MASS, RADIUS, WIDTH, GRAVITY = 25.0, 0.3, 0.2, 9.81
GRID = GridGeometry(80, 80, 0.02)
CENTRE = 0.8


def _client_over_ros(delay: int, seconds: float, law: bool = True) -> np.ndarray:
    params = [Parameter("use_sim_time", value=True), Parameter("lockstep", value=True),
              Parameter("grid.size_x", value=GRID.size_x), Parameter("grid.size_y", value=GRID.size_y),
              Parameter("grid.resolution", value=GRID.resolution), Parameter("material", value="sand"),
              Parameter("bodies.names", value=["wheel"])]
    body = {"mode": "kinematic", "shape": "cylinder", "radius": RADIUS, "width": WIDTH, "mass": MASS,
            "initial_position": [CENTRE, CENTRE, RADIUS]}
    params += [Parameter(f"bodies.wheel.{key}", value=value) for key, value in body.items()]
    with TerrainHarness(parameter_overrides=params) as h:
        client = Node("wheel_client", context=h.context)
        h.executor.add_node(client)
        terrain = TerrainOverRos(client, lambda done, timeout: h.spin_until(done, timeout), GRID, h.node.sim.dt)
        terrain.add_body(RigidBody("wheel", RADIUS, MASS, mode="kinematic", shape="cylinder", width=WIDTH,
                                   position=(CENTRE, CENTRE, RADIUS)))
        held = collections.deque(maxlen=delay + 1)
        coupling = ContactCoupling()
        x, v = np.array([CENTRE, CENTRE, RADIUS]), np.zeros(3)
        dt = terrain.dt
        sinkage = []
        for _ in range(int(round(seconds / dt))):
            terrain.set_body_pose("wheel", x)
            held.append(terrain.step().bodies[0])
            used = held[0]  # `delay` steps old once the queue is full
            if law:
                coupling.update(used.law)
                v = coupling.step(MASS, x, v, dt, external=(0.0, 0.0, -MASS * GRAVITY), free=(False, False, True))
            else:
                v[2] += dt * (used.force[2] / MASS - GRAVITY)
            x = x + dt * v
            sinkage.append(RADIUS - x[2])
            if abs(x[2]) > 5.0:
                break
        assert h.node.step_errors == 0 and h.node.step_clock.overruns == 0
        client.destroy_node()
        return np.array(sinkage)


@pytest.mark.parametrize("delay", [0, 2])
def test_a_client_integrating_the_law_over_ros_settles_where_the_terrain_does(delay):
    sinkage = _client_over_ros(delay, seconds=5.0)
    own = wheel_at_rest(load=MASS * GRAVITY, seconds=4.0)[0]
    settled = float(sinkage[-30:].mean())
    assert np.all(np.isfinite(sinkage)) and len(sinkage) == 300
    assert np.ptp(sinkage[-30:]) < 0.01 * own
    assert sinkage.max() - settled <= 0.2 * settled
    # As in the core (test_contact_law.py): within 2 % in lockstep and with the law two steps late.
    assert settled == pytest.approx(own, rel=0.05)


def test_the_explicit_client_over_ros_flies_off():
    sinkage = _client_over_ros(1, seconds=2.0, law=False)
    assert np.abs(sinkage).max() > 0.3
