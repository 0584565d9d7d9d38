"""The MuJoCo rover driving on a terrain_node in lockstep, in one process (the node in a
TerrainHarness, the client beside it on the same executor): what the lockstep test and the
`node_lockstep_rover_1024` benchmark row run."""
from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core import GridGeometry, TerrainSimulator, material_preset
from ..testing import TerrainHarness
from .mujoco import MujocoTerrainBridge
from .ros_terrain import TerrainOverRos
from .rover_model import WHEEL_MASS, WHEEL_RADIUS, WHEEL_WIDTH, WHEELS, rover_mjcf


@dataclass
class LockstepRun:
    trajectory: np.ndarray  # (terrain steps, nq): MuJoCo's qpos at every terrain step
    surface: np.ndarray  # the node's terrain at the end
    sim_time: float  # s, the node's
    overruns: int
    teleports: int
    step_errors: int
    wall_s: float  # of the drive
    steps: int


def node_parameters(geometry: GridGeometry, data: mujoco.MjData) -> list[Parameter]:
    """terrain_node's parameters for the rover: sim time, lockstep, the grid, a kinematic
    cylinder per wheel on its pose topic."""
    params = [Parameter("use_sim_time", value=True), Parameter("lockstep", value=True),
              Parameter("grid.size_x", value=geometry.size_x), Parameter("grid.size_y", value=geometry.size_y),
              Parameter("grid.resolution", value=geometry.resolution), Parameter("material", value="sand"),
              Parameter("bodies.names", value=list(WHEELS))]
    for name in WHEELS:
        body = {"mode": "kinematic", "shape": "cylinder", "radius": WHEEL_RADIUS, "width": WHEEL_WIDTH,
                "mass": WHEEL_MASS, "initial_position": [float(c) for c in data.geom(name).xpos]}
        params += [Parameter(f"bodies.{name}.{key}", value=value) for key, value in body.items()]
    return params


def drive(geometry: GridGeometry, seconds: float, spin_rad_s: float = 4.0, start_x: float = 0.6,
          pause_s: float = 0.0) -> LockstepRun:
    """The rover at a fixed wheel spin for `seconds`; the client sleeps pause_s every terrain step
    (a client slower than real time)."""
    local = TerrainSimulator(geometry, material_preset("sand"))  # the MJCF's ground and start heights
    model = mujoco.MjModel.from_xml_string(rover_mjcf(local, start=(start_x, None)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with TerrainHarness(parameter_overrides=node_parameters(geometry, data)) as h:
        client = Node("rover_client", context=h.context)
        h.executor.add_node(client)
        remote = TerrainOverRos(client, lambda done, timeout: h.spin_until(done, timeout), geometry,
                                h.node.sim.dt)
        bridge = MujocoTerrainBridge(model, data, remote, list(WHEELS))
        trajectory = []
        wall0 = time.perf_counter()
        while data.time < seconds:
            data.ctrl[:] = spin_rad_s
            bridge.step()
            if bridge.timers.mujoco_steps % round(remote.dt / model.opt.timestep) == 1:
                trajectory.append(data.qpos.copy())
                if pause_s:
                    time.sleep(pause_s)
        wall = time.perf_counter() - wall0
        node = h.node
        run = LockstepRun(np.array(trajectory), np.array(node.sim.surface), node.sim.time, node.step_clock.overruns,
                          sum(node.teleported.values()), node.step_errors, wall, bridge.timers.terrain_steps)
        client.destroy_node()
        return run
