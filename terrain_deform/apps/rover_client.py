"""The client of `make demo-rover`: the project's MuJoCo rover (bridges/rover_model.py) on
terrain_node, in lockstep over ROS (bridges.ros_terrain.TerrainOverRos: the client owns /clock, so
a run is the same on any machine). The rover settles, a charge goes off beside its path, the rover
drives through the crater's rim at 1 m/s, brakes and holds. The client publishes its tf tree,
records what it hears and publishes to MCAP, and saves run.npz and client.json for rover_demo.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import pathlib
import sys
from dataclasses import dataclass

import mujoco
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from ..bridges.mujoco import MujocoTerrainBridge
from ..bridges.ros_terrain import TerrainOverRos, set_stamp
from ..bridges.rover_model import HALF_TRACK, WHEEL_RADIUS, WHEELS, rover_mjcf
from ..ros.convert import occupancy_grid_array
from ..ros.qos import LATCHED, STREAM
from ..ros.tf_input import TF_QOS, TF_STATIC_QOS
from ..testing.process import spin_until
from .recording import McapRecorder

LEFT = np.array([w.endswith("l") for w in WHEELS])
STEP_RATE_HZ = 60.0  # config/rover_scene.yaml's step_rate_hz
SETTLE_S, CRATER_S, HOLD_S, RAMP_S = 0.5, 2.0, 1.5, 0.8  # the crater settles in 1.6 s; a costmap a second
KP, KI, K_LATERAL, K_HEADING, SKID = 1.0, 2.0, 1.2, 3.0, 2.0  # the drive's gains
PHASES = ("settle", "crater", "drive", "brake", "hold")
LOG_FIELDS = ("t", "phase", "x", "y", "z", "roll", "pitch", "yaw", "speed", "speed_wanted", "spin_cmd")
WHEEL_FIELDS = ("sinkage", "slip", "load", "forward_speed", "spin", "hub_x", "hub_y", "hub_z")
HEARD = {"/terrain/heightmap": (HeightMap, LATCHED), "/terrain/heightmap_updates": (HeightMapUpdate, STREAM),
         "/terrain/traversability": (OccupancyGrid, LATCHED), "/terrain/mesh": (MarkerArray, STREAM),
         "/diagnostics": (DiagnosticArray, STREAM), **{f"/bodies/{w}/contact": (BodyContact, STREAM) for w in WHEELS}}
LINKS = [("odom", "rover/base_link")] + [("rover/base_link", f"rover/{w}") for w in WHEELS]


@dataclass(frozen=True)
class RoverScene:
    """Where the rover starts and drives, and the charge beside its path (eq. 10: a 1.8 m crater
    whose rim, 1.1 m from the centre, lies under the right wheels)."""
    start_x: float = 0.8
    path_y: float = 2.4
    speed: float = 1.0
    charge_xy: tuple = (4.2, 1.1)
    charge_kg: float = 16.0
    material: str = "sand"


class Drive:
    """PI on the speed over ground to the wheels' spin; the left and right wheels turned apart to
    steer onto the path."""

    def __init__(self, scene: RoverScene):
        self.scene, self.integral, self.spin = scene, 0.0, 0.0

    def spins(self, wanted: float, speed: float, y: float, yaw: float) -> np.ndarray:
        self.integral = float(np.clip(self.integral + (wanted - speed) / STEP_RATE_HZ, -0.6, 0.6))
        self.spin = (wanted + KP * (wanted - speed) + KI * self.integral) / WHEEL_RADIUS if wanted > 0 else 0.0
        aim = float(np.clip(K_LATERAL * (self.scene.path_y - y), -0.35, 0.35))
        turn = K_HEADING * math.atan2(math.sin(aim - yaw), math.cos(aim - yaw))
        apart = min(1.0, abs(self.spin) * WHEEL_RADIUS / 0.3) * SKID * turn * HALF_TRACK / WHEEL_RADIUS
        return np.where(LEFT, self.spin - apart, self.spin + apart)


def _set_transform(t: TransformStamped, xyz, wxyz) -> TransformStamped:
    v, r = t.transform.translation, t.transform.rotation
    v.x, v.y, v.z = (float(c) for c in xyz)
    r.w, r.x, r.y, r.z = (float(c) for c in wxyz)
    return t


def _tf_poses(data, bridge: MujocoTerrainBridge, chassis: int) -> list:
    """odom -> base_link (the chassis), base_link -> each wheel (its axle along y, as the node's)."""
    q_inverse = np.empty(4)
    mujoco.mju_negQuat(q_inverse, data.xquat[chassis])
    rot = data.xmat[chassis].reshape(3, 3)
    poses = [(data.xpos[chassis], data.xquat[chassis])]
    for g in bridge.geoms:
        local = np.empty(4)
        mujoco.mju_mulQuat(local, q_inverse, bridge.geom_state(g)[3])
        poses.append((rot.T @ (data.geom_xpos[g] - data.xpos[chassis]), local))
    return poses


def run(out: pathlib.Path, drive_s: float, scene: RoverScene | None = None) -> int:
    scene = scene or RoverScene()
    out.mkdir(parents=True, exist_ok=True)
    rclpy.init()
    node = Node("terrain_rover_client")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = McapRecorder(out / "rover.mcap")
    remote = TerrainOverRos(node, lambda done, timeout: spin_until(executor, done, timeout), None,
                            1.0 / STEP_RATE_HZ, follow_heights=True)
    heard: dict = {"diagnostics": {}, "costmap": np.zeros((0, 0), np.int8), "costmaps": 0}

    def hear(topic: str, msg_type, data: bytes) -> None:
        recorder.write(topic, data, int(remote.time * 1e9))
        if msg_type is DiagnosticArray:
            for status in deserialize_message(data, msg_type).status:
                heard["diagnostics"].update({kv.key: kv.value for kv in status.values})
        elif msg_type is OccupancyGrid:
            heard.update(costmap=occupancy_grid_array(deserialize_message(data, msg_type)),
                         costmaps=heard["costmaps"] + 1)

    for topic, (msg_type, qos) in HEARD.items():
        recorder.add_topic(topic, msg_type)
        node.create_subscription(msg_type, topic, functools.partial(hear, topic, msg_type), qos, raw=True)
    publishers = {}
    for topic, (msg_type, qos) in {"/tf": (TFMessage, TF_QOS), "/tf_static": (TFMessage, TF_STATIC_QOS),
                                   "/explosions": (Explosion, STREAM)}.items():
        recorder.add_topic(topic, msg_type)
        publishers[topic] = node.create_publisher(msg_type, topic, qos)

    def publish(topic: str, msg) -> None:
        publishers[topic].publish(msg)
        recorder.write(topic, serialize_message(msg), int(remote.time * 1e9))

    try:
        if not remote.wait_for_node(120.0):
            raise SystemExit("rover client: no heightmap from terrain_node in 120 s")
        model = mujoco.MjModel.from_xml_string(rover_mjcf(remote, start=(scene.start_x, scene.path_y)))
        data = mujoco.MjData(model)
        bridge = MujocoTerrainBridge(model, data, remote, WHEELS, hfield="terrain")  # steps resend till heard
        publish("/tf_static", TFMessage(transforms=[_set_transform(
            TransformStamped(header=Header(frame_id="map"), child_frame_id="odom"), (0, 0, 0), (1, 0, 0, 0))]))
        tf = TFMessage(transforms=[TransformStamped(header=Header(frame_id=p), child_frame_id=c) for p, c in LINKS])
        chassis, drive = model.body("chassis").id, Drive(scene)
        durations = {"settle": SETTLE_S, "crater": CRATER_S, "drive": drive_s, "brake": RAMP_S + 0.2, "hold": HOLD_S}
        phase, since, costmaps, marks, heights, rows, wheel_rows = "settle", 0.0, 0, {}, {}, [], []
        while True:
            steps = bridge.timers.terrain_steps
            while bridge.timers.terrain_steps == steps:  # MuJoCo's steps up to and with the next terrain step
                bridge.step()
            t, report = data.time, bridge.last_step
            rot = data.xmat[chassis].reshape(3, 3)
            roll, pitch, yaw = math.atan2(rot[2, 1], rot[2, 2]), math.asin(-rot[2, 0]), math.atan2(rot[1, 0], rot[0, 0])
            speed = float(data.qvel[0] * math.cos(yaw) + data.qvel[1] * math.sin(yaw))
            if t - since >= durations[phase] - 1e-9:
                if phase == "hold":
                    break
                heights[phase] = remote.surface.copy()  # as each phase ends: before the charge, the crater
                if phase == "settle":
                    charge = Explosion(header=Header(frame_id="map"), tnt_mass_kg=scene.charge_kg)
                    set_stamp(charge.header.stamp, remote.time)
                    charge.position.x, charge.position.y = scene.charge_xy
                    charge.position.z = float(remote.heights_at([charge.position.x], [charge.position.y])[0][0])
                    publish("/explosions", charge)
                phase, since, costmaps = PHASES[PHASES.index(phase) + 1], t, heard["costmaps"]
                marks[f"{phase}_from_s"] = t
            ramp = min(1.0, (t - since) / RAMP_S)
            wanted = scene.speed * {"drive": ramp, "brake": 1.0 - ramp}.get(phase, 0.0)
            data.ctrl[:] = drive.spins(wanted, speed, float(data.qpos[1]), yaw)
            for link, (xyz, wxyz) in zip(tf.transforms, _tf_poses(data, bridge, chassis)):
                set_stamp(link.header.stamp, remote.time)
                _set_transform(link, xyz, wxyz)
            publish("/tf", tf)
            rows.append([t, PHASES.index(phase), *data.xpos[chassis], roll, pitch, yaw, speed, wanted, drive.spin])
            wheel_rows.append([[b.contact.sinkage_m, b.contact.slip_ratio, b.normal_load, b.contact.forward_speed_mps,
                                b.contact.wheel_spin_rad_s, *data.geom_xpos[g]]
                               for b, g in zip(report.bodies, bridge.geoms)])
            if len(rows) % round(STEP_RATE_HZ) == 0:
                print(f"  [{phase:>6}] sim {t:5.1f} s  x {data.qpos[0]:5.2f} m  speed {speed:4.2f} m/s  sinkage "
                      + " ".join(f"{b.sinkage:.3f}" for b in report.bodies) + " m", flush=True)
        spin_until(executor, lambda: heard["costmaps"] > costmaps, 10.0)  # the hold's costmap
        spin_until(executor, lambda: False, 0.3)  # the last messages into the recording
        g = remote.geometry
        np.savez_compressed(
            out / "run.npz", log=np.array(rows), log_fields=np.array(LOG_FIELDS), wheels=np.array(wheel_rows),
            wheel_fields=np.array(WHEEL_FIELDS), final_heights=remote.surface.astype(np.float32),
            crater_heights=heights["crater"].astype(np.float32),
            before_heights=heights["settle"].astype(np.float32), traversability=heard["costmap"],
            grid_info=np.array([g.size_x, g.size_y, g.resolution, g.origin_x, g.origin_y]))
        info = {**marks, "dt": remote.dt, "drive_s": drive_s, "steps": len(rows), "diagnostics": heard["diagnostics"],
                "recorded_messages": recorder.counts}
        (out / "client.json").write_text(json.dumps(info, indent=2))
        return 0
    finally:
        recorder.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the rover client of make demo-rover")
    parser.add_argument("--out", default="out/rover")
    parser.add_argument("--seconds", type=float, default=6.5, help="simulated seconds of driving")
    args = parser.parse_args(argv)
    return run(pathlib.Path(args.out), args.seconds)


if __name__ == "__main__":
    sys.exit(main())
