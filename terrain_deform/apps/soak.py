"""`make soak`: terrain_node as a process under a long, mixed load; prints and writes a report.

Four kinematic bodies drive circles pressed into the sand, a charge goes off every 5 s and a
salvo every minute, bad input of every class is mixed in, and subscribers to the heavy topics
come and go. The node's RSS is sampled from /proc; its real-time factor, overruns and
rejections come from /diagnostics. Every heightmap, wrench and contact that arrives is checked
for finite values.

    python -m terrain_deform.apps.soak --duration-s 1800 --out out/soak
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap
from visualization_msgs.msg import MarkerArray

from ..ros.convert import heightmap_array
from ..ros.qos import LATCHED, STREAM

BODY_NAMES = ("fl", "fr", "rl", "rr")
GRID_CELLS = 256
RESOLUTION = 0.05  # m: a 12.8 m square
BODY_RADIUS = 0.3
PRESS_M = 0.03  # how far the bodies' lowest points sit below the initial ground
CHARGE_PERIOD_S = 5.0
SALVO_PERIOD_S = 60.0
SALVO_CHARGES = 5
BAD_INPUT_PERIOD_S = 0.25
SUBSCRIBER_PERIOD_S = 7.0  # the heavy subscribers toggle this often
RSS_PERIOD_S = 2.0
POSE_RATE_HZ = 30.0
DOMAIN_ID = 58


def _params(out: pathlib.Path) -> pathlib.Path:
    lines = [
        "/**:", "  ros__parameters:",
        f"    grid: {{size_x: {GRID_CELLS}, size_y: {GRID_CELLS}, resolution: {RESOLUTION}}}",
        "    material: sand", "    heightmap_rate_hz: 5.0", "    mesh_rate_hz: 2.0",
        f"    persistence: {{directory: \"{out / 'maps'}\", autosave_period_s: 10.0}}",
        "    limits: {max_explosions_per_s: 10.0}",
        "    bodies:", f"      names: [{', '.join(BODY_NAMES)}]",
    ]
    for i, name in enumerate(BODY_NAMES):
        lines.append(f"      {name}: {{mode: kinematic, radius: {BODY_RADIUS}, mass: 45.0, "
                     f"initial_position: [{3.0 + 6.0 * (i % 2)}, {3.0 + 6.0 * (i // 2)}, 2.0]}}")
    path = out / "soak_params.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _rss_mb(pid: int) -> float | None:
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class SoakDriver(Node):
    def __init__(self, context: Context, seed: int):
        super().__init__("terrain_soak_driver", context=context)
        self.rng = np.random.default_rng(seed)
        self.pose_pubs = {n: self.create_publisher(PoseStamped, f"/bodies/{n}/pose", STREAM) for n in BODY_NAMES}
        self.explosion_pub = self.create_publisher(Explosion, "/explosions", STREAM)
        self.transform_pub = self.create_publisher(TransformStamped, "/bodies/transforms", STREAM)
        self.non_finite: Counter = Counter()
        self.received: Counter = Counter()
        self.diagnostics: dict[str, str] = {}
        self.rtf_samples: list[float] = []
        self.charges_sent = 0
        self.bad_sent: Counter = Counter()
        self.mesh_bytes = 0
        for n in BODY_NAMES:
            self.create_subscription(WrenchStamped, f"/bodies/{n}/wrench", self._on_wrench, STREAM)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, STREAM)
        self._heavy: list = []

    # ------------------------------------------------------------ checks
    def _on_wrench(self, msg: WrenchStamped) -> None:
        self.received["wrench"] += 1
        w = msg.wrench
        if not all(map(math.isfinite, (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z))):
            self.non_finite["wrench"] += 1

    def _on_heightmap(self, msg: HeightMap) -> None:
        self.received["heightmap"] += 1
        if not np.all(np.isfinite(heightmap_array(msg))):
            self.non_finite["heightmap"] += 1

    def _on_contact(self, msg: BodyContact) -> None:
        self.received["contact"] += 1
        if not (math.isfinite(msg.sinkage_m) and math.isfinite(msg.contact_point.x)):
            self.non_finite["contact"] += 1

    def _on_mesh(self, data: bytes) -> None:
        # Raw: turning a full mesh (15 MB at 256^2) into Python objects would stall this driver
        # for a second, and the bodies it drives would jump. The tiles are made from the same
        # surface the heightmap check covers.
        self.received["mesh"] += 1
        self.mesh_bytes += len(data)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("terrain_deform"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.rtf_samples.append(float(self.diagnostics.get("real_time_factor", "nan")))

    # ------------------------------------------------------------ load
    def toggle_subscribers(self) -> None:
        """Heavy subscribers come and go: late joiners get the latched map and every mesh tile."""
        if self._heavy:
            for sub in self._heavy:
                self.destroy_subscription(sub)
            self._heavy = []
            return
        self._heavy = [self.create_subscription(HeightMap, "/terrain/heightmap", self._on_heightmap, LATCHED),
                       self.create_subscription(MarkerArray, "/terrain/mesh", self._on_mesh, STREAM, raw=True)]
        self._heavy += [self.create_subscription(BodyContact, f"/bodies/{n}/contact", self._on_contact, STREAM)
                        for n in BODY_NAMES]

    def publish_poses(self, t: float) -> None:
        for i, name in enumerate(BODY_NAMES):
            cx, cy = 3.2 + 6.4 * (i % 2), 3.2 + 6.4 * (i // 2)
            angle = 0.8 * t + i * math.pi / 2  # 2 m circles at 0.8 m/s
            msg = PoseStamped()
            msg.header.frame_id = "map"
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.pose.orientation.w = 1.0
            msg.pose.position.x = cx + 1.0 * math.cos(angle)
            msg.pose.position.y = cy + 1.0 * math.sin(angle)
            msg.pose.position.z = BODY_RADIUS - PRESS_M
            self.pose_pubs[name].publish(msg)

    def explode(self, count: int = 1) -> None:
        for _ in range(count):
            msg = Explosion()
            msg.header.frame_id = "map"
            msg.position.x, msg.position.y = (float(v) for v in self.rng.uniform(1.0, 11.8, 2))
            msg.position.z = -0.2
            msg.tnt_mass_kg = float(self.rng.uniform(0.05, 1.0))
            self.explosion_pub.publish(msg)
            self.charges_sent += 1

    def publish_bad_input(self) -> None:
        kind = ("nan_pose", "wrong_frame", "unknown_body", "huge_charge", "future_stamp", "zero_quaternion")[
            int(self.rng.integers(0, 6))]
        self.bad_sent[kind] += 1
        pose = PoseStamped()
        pose.header.frame_id = "map"
        pose.pose.orientation.w = 1.0
        pose.pose.position.z = 2.0
        target = self.pose_pubs[BODY_NAMES[int(self.rng.integers(0, len(BODY_NAMES)))]]
        if kind == "nan_pose":
            pose.pose.position.x = math.nan
        elif kind == "wrong_frame":
            pose.header.frame_id = "odom"
        elif kind == "zero_quaternion":
            pose.pose.orientation.w = 0.0
        elif kind == "future_stamp":
            pose.header.stamp.sec = int(time.time()) + 3600
        elif kind == "unknown_body":
            tf = TransformStamped()
            tf.header.frame_id = "map"
            tf.child_frame_id = "no_such_body"
            tf.transform.rotation.w = 1.0
            self.transform_pub.publish(tf)
            return
        elif kind == "huge_charge":
            charge = Explosion()
            charge.header.frame_id = "map"
            charge.position.x = charge.position.y = 6.0
            charge.tnt_mass_kg = 1e15
            self.explosion_pub.publish(charge)
            return
        target.publish(pose)


LOADS = ("charges", "bad_input", "subscribers")


@dataclass
class Periodic:
    """Something the soak does every period_s, from due_s on (seconds since the start); load
    names the load it belongs to, which --without can leave out."""

    due_s: float
    period_s: float
    run: Callable[[float], object]
    load: str | None = None  # each can be left out to find what costs memory


def run(duration_s: float, out_dir: pathlib.Path, warm_up_s: float | None = None, seed: int = 1,
        progress=print, without: tuple[str, ...] = (), domain_id: int = DOMAIN_ID) -> dict:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # Warm-up: every kernel compiled and every kind of load (charges, merged salvo patches, late
    # subscribers) seen a few times; memory is judged from there on.
    warm_up_s = min(300.0, 0.2 * duration_s) if warm_up_s is None else warm_up_s
    exe = pathlib.Path(sys.executable).with_name("terrain_node")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    log = open(out_dir / "node.log", "w")
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(_params(out_dir))], env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    driver = SoakDriver(context, seed)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(driver)
    rss: list[tuple[float, float]] = []
    try:
        # Up when its diagnostics arrive (a fresh install compiles the kernels first).
        deadline = time.monotonic() + 300.0
        while not driver.diagnostics and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        if not driver.diagnostics:
            raise RuntimeError(f"terrain_node did not come up; see {out_dir / 'node.log'}")
        start = time.monotonic()

        def sample_rss(t):
            value = _rss_mb(proc.pid)
            if value is not None:
                rss.append((t, value))

        def report_progress(t):
            progress(f"soak: {t:.0f} / {duration_s:.0f} s, node RSS {rss[-1][1] if rss else float('nan'):.0f} MB, "
                     f"real-time factor {driver.diagnostics.get('real_time_factor')}")

        tasks = [
            Periodic(0.0, 1.0 / POSE_RATE_HZ, driver.publish_poses),
            Periodic(1.0, CHARGE_PERIOD_S, lambda t: driver.explode(), "charges"),
            Periodic(SALVO_PERIOD_S / 2, SALVO_PERIOD_S, lambda t: driver.explode(SALVO_CHARGES), "charges"),
            Periodic(0.0, BAD_INPUT_PERIOD_S, lambda t: driver.publish_bad_input(), "bad_input"),
            Periodic(0.0, SUBSCRIBER_PERIOD_S, lambda t: driver.toggle_subscribers(), "subscribers"),
            Periodic(0.0, RSS_PERIOD_S, sample_rss),
            Periodic(60.0, 60.0, report_progress),
        ]
        tasks = [task for task in tasks if task.load not in without]
        while (now := time.monotonic()) - start < duration_s and proc.poll() is None:
            t = now - start
            for task in tasks:
                if t >= task.due_s:
                    task.run(t)
                    task.due_s += task.period_s
            next_due = start + min(task.due_s for task in tasks)
            executor.spin_once(timeout_sec=max(0.0, next_due - time.monotonic()))
        alive = proc.poll() is None
        elapsed = time.monotonic() - start
        # Quiet, then the diagnostics that count everything sent (published once a second).
        quiet_until = time.monotonic() + 2.5
        while time.monotonic() < quiet_until:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()
        executor.shutdown()
        driver.destroy_node()
        rclpy.try_shutdown(context=context)
    report = _report(driver, rss, warm_up_s, elapsed, duration_s, alive, proc.returncode)
    report["loads_left_out"] = list(without)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _report(driver: SoakDriver, rss, warm_up_s, elapsed, duration_s, alive, returncode) -> dict:
    after_warm_up = [v for t, v in rss if t >= warm_up_s] or [v for _, v in rss]
    rss_start = after_warm_up[0] if after_warm_up else float("nan")
    rss_end = after_warm_up[-1] if after_warm_up else float("nan")
    d = driver.diagnostics
    rtf = [v for v in driver.rtf_samples if math.isfinite(v) and v > 0.0]
    return {
        "duration_s": round(elapsed, 1),
        "requested_duration_s": duration_s,
        "node_alive_at_end": alive,
        "node_exit_code": returncode,
        "rss_first_mb": round(rss[0][1], 1) if rss else None,
        "rss_after_warm_up_mb": round(rss_start, 1),
        "rss_end_mb": round(rss_end, 1),
        "rss_max_mb": round(max(v for _, v in rss), 1) if rss else None,
        "rss_growth_after_warm_up_pct": round(100.0 * (rss_end / rss_start - 1.0), 2) if rss else None,
        "warm_up_s": warm_up_s,
        "real_time_factor_last": float(d.get("real_time_factor", "nan")),
        "real_time_factor_median": float(np.median(rtf)) if rtf else None,
        "overruns": int(d.get("overruns", 0)),
        "step_time_median_ms": float(d.get("step_time_median_ms", "nan")),
        "step_time_p90_ms": float(d.get("step_time_p90_ms", "nan")),
        "ros_overhead_median_ms": float(d.get("ros_overhead_median_ms", "nan")),
        "free_particles_last": int(d.get("free_particles", 0)),
        "charges_sent": driver.charges_sent,
        "explosions_accepted": int(d.get("explosions_accepted", 0)),
        "autosaves": int(d.get("autosaves", 0)),
        "autosave_failures": int(d.get("autosave_failures", 0)),
        "bad_inputs_sent": dict(driver.bad_sent),
        "rejections": {k[len("rejected."):]: int(v) for k, v in d.items() if k.startswith("rejected.")},
        "teleports": {k[len("teleported."):]: int(v) for k, v in d.items() if k.startswith("teleported.")},
        "mesh_mb_received": round(driver.mesh_bytes / 2 ** 20, 1),
        "messages_checked": dict(driver.received),
        "non_finite_messages": dict(driver.non_finite),
        "rss_mb_every_10_s": [round(v, 1) for t, v in rss if int(t) % 10 < RSS_PERIOD_S],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=1800.0)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/soak"))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--without", nargs="*", choices=LOADS, default=[], help="leave these loads out")
    parser.add_argument("--domain-id", type=int, default=DOMAIN_ID)
    args = parser.parse_args(argv)
    report = run(args.duration_s, args.out, seed=args.seed, without=tuple(args.without), domain_id=args.domain_id)
    width = max(len(k) for k in report)
    for key, value in report.items():
        print(f"{key:<{width}}  {value}")
    print(f"report: {args.out / 'report.json'}")
    ok = report["node_alive_at_end"] and report["node_exit_code"] == 0 and not report["non_finite_messages"] and \
        (report["rss_growth_after_warm_up_pct"] or 0.0) <= 5.0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
