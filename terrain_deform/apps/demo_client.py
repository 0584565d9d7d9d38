"""The scripted client of `make demo`: drives the paper's scene through terrain_node's topics and
services only, records every topic to MCAP and saves what the pictures need.

Two runs of the same scene: first the sphere alone, then (after ~/reset) with the 5000 t bomb,
which this client drops under gravity (RK4) and detonates through `explosions` when it reaches
the ground.

The node runs on simulated time (use_sim_time) and this client owns /clock: it advances the clock
by one step only once it holds that step's odometry, and no faster than the wall clock. So the
run is the same on a busy machine, only slower; the real-time factor it reaches is reported.
"""
from __future__ import annotations

import argparse
import functools
import json
import pathlib
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate
from visualization_msgs.msg import MarkerArray

from ..core.grid import GridGeometry, bilinear_heights
from ..core.scenes import BOMB_RADIUS, BOMB_START, PAPER_TNT_KG, FallingBomb
from ..ros.convert import heightmap_array
from ..ros.qos import LATCHED, STREAM
from ..testing.process import spin_until
from .recording import McapRecorder

NODE = "terrain_deform"
RECORDED = {
    "/terrain/heightmap": (HeightMap, LATCHED),
    "/terrain/heightmap_updates": (HeightMapUpdate, STREAM),
    "/terrain/mesh": (MarkerArray, STREAM),
    "/bodies/sphere/wrench": (WrenchStamped, STREAM),
    "/bodies/sphere/odom": (Odometry, STREAM),
    "/bodies/sphere/contact": (BodyContact, STREAM),
    "/diagnostics": (DiagnosticArray, STREAM),
    "/explosions": (Explosion, STREAM),
}


class DemoClient(Node):
    def __init__(self, recorder: McapRecorder):
        super().__init__("terrain_demo_client")
        self.recorder = recorder
        self.odometry: list[np.ndarray] = []
        self.heightmap: HeightMap | None = None
        self.diagnostics: dict[str, str] = {}
        for topic, (msg_type, qos) in RECORDED.items():
            recorder.add_topic(topic, msg_type)
            self.create_subscription(msg_type, topic, functools.partial(self._record, topic), qos, raw=True)
        self.explosion_pub = self.create_publisher(Explosion, "/explosions", STREAM)
        self.clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=1))
        self.reset_client = self.create_client(Trigger, f"/{NODE}/reset")

    def _record(self, topic: str, data: bytes) -> None:
        self.recorder.write(topic, data, time.time_ns())
        if topic == "/bodies/sphere/odom":
            msg = deserialize_message(data, Odometry)
            p = msg.pose.pose.position
            self.odometry.append(np.array([p.x, p.y, p.z]))
        elif topic == "/terrain/heightmap":
            self.heightmap = deserialize_message(data, HeightMap)
        elif topic == "/diagnostics":
            msg = deserialize_message(data, DiagnosticArray)
            for status in msg.status:
                self.diagnostics.update({kv.key: kv.value for kv in status.values})

    def ground_at(self, x: float, y: float) -> float:
        assert self.heightmap is not None, "no heightmap received yet"
        info = self.heightmap.info
        g = GridGeometry(info.width, info.height, info.resolution, info.origin.position.x, info.origin.position.y)
        z, valid = bilinear_heights(g, heightmap_array(self.heightmap).astype(np.float64), np.array([x]), np.array([y]))
        return float(z[0]) if valid[0] else float("nan")


    def publish_clock(self, seconds: float) -> None:
        msg = Clock()
        _set_time(msg.clock, seconds)
        self.clock_pub.publish(msg)


def _set_time(stamp, seconds: float) -> None:
    ns = int(round(seconds * 1e9))
    stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def _odometry_beyond(client, steps: int) -> bool:
    return len(client.odometry) > steps


CLOCK_START_S = 1.0  # simulated time 0 means "no clock yet" to ROS
CLOCK_LEAD_S = 1e-6  # each tick passes the step's timer deadline for sure (rounding to ns)
STEP_WAIT_S = 120.0  # one step's odometry, at worst: a blast step on a loaded machine


def run(out: pathlib.Path, seconds: float, step_rate: float = 60.0) -> int:
    out.mkdir(parents=True, exist_ok=True)
    rclpy.init()
    recorder = McapRecorder(out / "demo.mcap")
    client = DemoClient(recorder)
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    steps = int(round(seconds * step_rate))
    dt = 1.0 / step_rate
    result: dict[str, object] = {"steps_per_run": steps, "dt": dt}
    try:
        ready = lambda: client.heightmap is not None and client.reset_client.service_is_ready()  # noqa: E731
        waited = 0.0
        while not spin_until(executor, ready, 10.0):
            waited += 10.0
            if waited >= 600.0:
                print("demo client: terrain_node did not come up in 10 minutes", file=sys.stderr)
                return 1
            print(f"  waiting for terrain_node ({waited:.0f} s; a first start compiles its kernels)", flush=True)
        sim_clock = CLOCK_START_S
        client.publish_clock(sim_clock)
        runs: dict[str, dict] = {}
        snapshots: list[dict] = []
        for label in ("without_bomb", "with_bomb"):
            future = client.reset_client.call_async(Trigger.Request())
            spin_until(executor, future.done, 10.0)
            client.odometry.clear()
            bomb = FallingBomb(np.array(BOMB_START), np.zeros(3), BOMB_RADIUS, PAPER_TNT_KG)
            bomb_path, detonated_at, done = [], None, 0
            wanted = {1, int(1.5 * step_rate), steps}  # panels: start, bomb falling, end
            wall0 = time.monotonic()
            while done < steps:
                # Pace at real time where the machine can; wait for the step where it cannot.
                time.sleep(max(0.0, wall0 + done * dt - time.monotonic()))
                sim_clock += dt
                client.publish_clock(sim_clock + CLOCK_LEAD_S)
                if not spin_until(executor, functools.partial(_odometry_beyond, client, done), STEP_WAIT_S):
                    print(f"demo client: no odometry for step {done + 1} in {STEP_WAIT_S:.0f} s", file=sys.stderr)
                    return 1
                while done < len(client.odometry) and done < steps:
                    done += 1
                    if label == "with_bomb" and not bomb.exploded:
                        bomb.advance(dt)
                        if bomb.position[2] - bomb.radius <= client.ground_at(*bomb.position[:2]):
                            msg = Explosion(tnt_mass_kg=PAPER_TNT_KG)
                            msg.header.frame_id = "map"
                            _set_time(msg.header.stamp, sim_clock)  # the node's clock is ours
                            msg.position.x, msg.position.y, msg.position.z = (float(v) for v in bomb.position)
                            client.explosion_pub.publish(msg)
                            bomb.exploded = True
                            detonated_at = done * dt
                            wanted |= {done + int(0.5 * step_rate), done + int(2.0 * step_rate)}
                    bomb_path.append(bomb.position.copy())
                    if label == "with_bomb" and done in wanted:
                        snapshots.append({"t": done * dt, "grid": heightmap_array(client.heightmap).copy(),
                                          "sphere": client.odometry[done - 1].copy(),
                                          "bomb": None if bomb.exploded else bomb.position.copy()})
                    if done % int(step_rate) == 0:
                        d = client.diagnostics
                        print(f"  [{label}] sim {done * dt:5.1f} s   "
                              f"real-time factor {done * dt / (time.monotonic() - wall0):5.2f}   "
                              f"particles {d.get('free_particles', '?'):>4}   "
                              f"step {d.get('step_time_median_ms', '?')} ms",
                              flush=True)
            runs[label] = {"path": np.array(client.odometry[:steps]), "bomb": np.array(bomb_path),
                           "detonated_at": detonated_at, "wall_s": time.monotonic() - wall0}
        for _ in range(2):  # the clock on by a second: one more diagnostics message (on the node clock)
            sim_clock += 0.6
            client.publish_clock(sim_clock)
            spin_until(executor, lambda: False, 0.6)
        assert client.heightmap is not None
        final = heightmap_array(client.heightmap).copy()
        info = client.heightmap.info
        np.savez_compressed(
            out / "run.npz", path_without=runs["without_bomb"]["path"], path_with=runs["with_bomb"]["path"],
            bomb_path=runs["with_bomb"]["bomb"], final_grid=final,
            grid_info=np.array([info.width, info.height, info.resolution,
                                info.origin.position.x, info.origin.position.y]),
            snapshot_t=np.array([s["t"] for s in snapshots]), snapshot_grids=np.array([s["grid"] for s in snapshots]),
            snapshot_sphere=np.array([s["sphere"] for s in snapshots]),
            snapshot_bomb=np.array([s["bomb"] if s["bomb"] is not None else [np.nan] * 3 for s in snapshots]))
        result.update({"detonated_at_s": runs["with_bomb"]["detonated_at"],
                       "wall_s": {k: v["wall_s"] for k, v in runs.items()},
                       "diagnostics": client.diagnostics, "recorded_messages": recorder.counts})
        (out / "client.json").write_text(json.dumps(result, indent=2))
        return 0
    finally:
        recorder.close()
        executor.shutdown()
        client.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="scripted client of the paper-scene demo")
    parser.add_argument("--out", default="out/demo")
    parser.add_argument("--seconds", type=float, default=8.0, help="simulated seconds per run")
    args = parser.parse_args(argv)
    return run(pathlib.Path(args.out), args.seconds)


if __name__ == "__main__":
    sys.exit(main())
