"""terrain_node: the ROS 2 shell around TerrainSimulator.

Subscribes to body poses and explosions, steps the core on a timer (the node clock, so
use_sim_time works), publishes heightmaps, mesh tiles, wrenches, odometry and diagnostics.
Everything that arrives is validated by InputGuard before it can touch the simulation. The node
wires its parts together: MapOutputs (the maps), BodyOutputs (each body's topics),
TerrainRequests (explosions, edits, queries, maps saved and loaded), BodyInputs and the tf input
(poses), StepClock (when to step) and StepStats (diagnostics).
"""
from __future__ import annotations

import functools
import logging
import sys
import time
import traceback
from collections import Counter
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from ..core import StepReport, TerrainSimulator
from ..core.types import BodyMode
from ..core.warmup import uncompiled, warm_up
from ..core.world import TiledWorld
from ..shell.body_inputs import BodyInputs
from ..shell.heap import trim_heap
from ..shell.input_guard import InputGuard
from ..shell.map_store import MapStore
from ..shell.stats import StepStats, diagnose
from ..shell.step_clock import StepClock
from ..shell.tf_tree import StaleTransform, TransformGap
from . import convert
from .body_outputs import BodyOutputs
from .log_bridge import LogBridge
from .map_outputs import MapOutputs
from .params import declare_all, read_limits, read_traversability
from .qos import STREAM
from .spin import run
from .terrain_build import build_terrain
from .terrain_requests import TerrainRequests
from .tf_input import make_tf_input

STEP_HISTORY = 600  # steps kept for the step-time statistics
RTF_WINDOW_STEPS = 300  # the real-time factor is measured over the last this many steps
TELEPORT_LOG_PERIOD_S = 2.0  # one teleport message per body per period
MAX_CATCH_UP = 15  # most steps one timer callback takes to catch up with the clock (0.25 s at 60 Hz)
HEAP_TRIM_PERIOD_S = 30.0
TF_SPIN_WINDOW_S = 0.05  # a tf body's angular velocity: its turn over this long before the step


class TerrainShell(Node):
    """terrain_node over an rclpy node (a mixin of Node or LifecycleNode): its parts wired together.

    Its life has four stages, which the plain node runs back to back and the managed node maps
    onto lifecycle transitions: _declare (parameters, at construction), _build (terrain, kernels,
    simulator, publishers, subscriptions, services: configure), _start / _stop (timers: activate,
    deactivate) and _teardown (cleanup, shutdown).
    """

    # None only while unconfigured (the managed node before configure and after cleanup).
    sim: TerrainSimulator = None  # type: ignore[assignment]
    world: TiledWorld | None = None  # the world the grid is a window over (grid.world_size_*), if any
    active = False

    def _declare(self) -> None:
        self.config = declare_all(self)
        self._bridge = LogBridge(self.get_logger())
        logging.getLogger("terrain_deform").addHandler(self._bridge)
        logging.getLogger("terrain_deform").setLevel(logging.INFO)
        self._terrain_timers: dict[str, Timer] = {}
        self._terrain_entities: list = []  # subscriptions and services made by _build
        self.add_post_set_parameters_callback(self._on_parameters_set)

    def _publisher(self, msg_type, topic: str, qos):
        return self.create_publisher(msg_type, topic, qos)

    def _destroy_publisher(self, publisher) -> None:
        self.destroy_publisher(publisher)

    def _build(self) -> None:
        cfg = self.config
        t0 = time.perf_counter()
        warm_up(self.get_logger().info)
        compiled = uncompiled()
        self.get_logger().info(f"kernels ready in {time.perf_counter() - t0:.1f} s"
                               + (f" ({len(compiled)} compiled: numba's cache was cold; `make setup` fills it)"
                                  if compiled else " (from numba's cache)"))
        options: dict[str, Any] = dict(dt=1.0 / cfg.node.step_rate_hz, particle_mass=cfg.particle_mass,
                                       optimise=cfg.node.optimise, max_body_speed=read_limits(self).max_body_speed_mps)
        sim, self.world, heights = build_terrain(cfg, options, self.get_logger().info)
        self.maps = MapStore(cfg.persistence.directory, cfg.geometry, cfg.frame_id, cfg.material.name,
                             sim.surface, cfg.persistence.autosave_name)
        self.sim = sim
        self.guard = InputGuard(self.world.extent if self.world is not None else sim.geometry, cfg.frame_id,
                                read_limits(self),
                                warn=self.get_logger().warning)

        # Publishers, subscriptions and services, all with relative names.
        self.step_stats = StepStats(STEP_HISTORY)
        self.outputs = MapOutputs(self, sim, heights, self.step_stats)
        self.diag_pub = self._publisher(DiagnosticArray, "/diagnostics", STREAM)
        self.body_outputs = BodyOutputs(self, cfg.bodies, cfg.dynamic_frames, cfg.frame_id)
        self.body_frames = dict(cfg.body_frames)
        self.inputs = BodyInputs(self.guard, [b.name for b in cfg.bodies if b.mode == BodyMode.KINEMATIC],
                                 self.body_frames)
        self.received: Counter = Counter()  # messages per subscribed topic kind, good or bad
        self.requests = TerrainRequests(self)
        entities: list[Subscription | Service] = list(self.requests.entities)
        for body in cfg.bodies:
            n = body.name
            entities.append(self.create_subscription(PoseStamped, f"bodies/{n}/pose",
                                                     functools.partial(self._on_pose, n), STREAM))
            if body.mode == BodyMode.KINEMATIC:
                entities.append(self.create_subscription(TwistStamped, f"bodies/{n}/twist",
                                                         functools.partial(self._on_twist, n), STREAM))
        self.tf_input = None
        self.follow_frame = cfg.outputs.window_frame.lstrip("/") if self.world is not None else ""
        if self.body_frames or self.follow_frame:
            self.tf_input = make_tf_input(self, on_bad=lambda detail: self.guard.reject("bad_tf", detail))
        tf_path = self.tf_input.path if self.tf_input else "none (no body names a frame)"
        self.config_body_names = {b.name for b in cfg.bodies}
        entities.append(self.create_subscription(TransformStamped, "bodies/transforms", self._on_transform, STREAM))
        self._terrain_entities = entities

        self.step_clock = StepClock(sim.dt, MAX_CATCH_UP, RTF_WINDOW_STEPS)
        self.step_errors = 0
        self.teleported: Counter = Counter()  # per body: poses that teleported it
        self._teleport_logged: dict[str, float] = {}
        self._last_report: StepReport | None = None
        self.get_logger().info(
            f"terrain {cfg.geometry.size_x} x {cfg.geometry.size_y} at {cfg.geometry.resolution} m, "
            f"material {cfg.material.name}, {len(cfg.bodies)} bodies, frame {cfg.frame_id!r}, tf input: {tf_path}")

    def _start(self) -> None:
        """Step and publish; the clock restarts, so a pause is not caught up afterwards."""
        self.step_clock.restart()
        self.active = True
        self._set_timer("step", 1.0 / self._param("step_rate_hz"), self._on_step)
        self._set_timer("diagnostics", 1.0 / self._param("diagnostics_rate_hz"), self._publish_diagnostics)
        self._set_timer("heap_trim", HEAP_TRIM_PERIOD_S, trim_heap)
        self._schedule_autosave()
        self.outputs.publish_heightmap(force=True)
        self.outputs.publish_traversability(force=True)

    def _stop(self) -> None:
        self.active = False
        for name in list(self._terrain_timers):
            self._set_timer(name, 0.0, None)

    def _teardown(self) -> None:
        """Release everything _build made; a running autosave finishes first."""
        if self.sim is None:
            return
        self._stop()
        self.maps.close()
        for entity in self._terrain_entities:
            if hasattr(entity, "srv_type"):
                self.destroy_service(entity)
            else:
                self.destroy_subscription(entity)
        self._terrain_entities = []
        if self.tf_input is not None:
            self.tf_input.close()
            self.tf_input = None
        for pub in [*self.outputs.publishers, self.diag_pub, *self.body_outputs.publishers]:
            self._destroy_publisher(pub)
        self.sim = None  # type: ignore[assignment]

    def _set_timer(self, name: str, period_s: float, callback) -> None:
        """(Re)create timer `name`; a zero period or no callback removes it."""
        old = self._terrain_timers.pop(name, None)
        if old is not None:
            self.destroy_timer(old)
        if period_s > 0.0 and callback is not None:
            self._terrain_timers[name] = self.create_timer(period_s, callback)

    def stats(self) -> dict:
        """The figures /diagnostics reports, as numbers, the last STEP_HISTORY step times (core
        and ROS shell, ms) and the times of the first full HeightMaps (build and publish, ms)."""
        return self.step_stats.summary(self.step_clock.real_time_factor, self.step_clock.overruns)

    def reset_stats(self) -> None:
        """Forget the step times so far (overruns are counted on)."""
        self.step_stats.reset()


    # ------------------------------------------------------------------ helpers
    def _param(self, name):
        return self.get_parameter(name).value

    def _stamp(self):
        return self.get_clock().now().to_msg()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---------------------------------------------------------------- callbacks
    def _on_parameters_set(self, params) -> None:
        """Runs after a successful change (ranges are checked by the descriptors first)."""
        if self.sim is None:  # not configured yet: _build reads them
            return
        if any(p.name.startswith("limits.") for p in params):
            self.guard.set_limits(read_limits(self))
            self.sim.max_body_speed = self.guard.limits.max_body_speed_mps
            self.get_logger().info(f"limits now {self.guard.limits}")
        if any(p.name.startswith("traversability.") for p in params):
            t = read_traversability(self)
            try:
                self.outputs.traversability_limits_changed(t.max_slope_deg, t.max_step_m, t.footprint_radius_m,
                                                           self.active)
            except ValueError as error:  # a footprint below a cell, say: keep the costs as they were
                self.get_logger().warning(f"traversability limits refused: {error}")
        if not self.active:  # _start creates the timers from the current values
            return
        if any(p.name == "diagnostics_rate_hz" for p in params):
            self._set_timer("diagnostics", 1.0 / self._param("diagnostics_rate_hz"), self._publish_diagnostics)
        if any(p.name == "persistence.autosave_period_s" for p in params):
            self._schedule_autosave()

    def _schedule_autosave(self) -> None:
        self._set_timer("autosave", float(self._param("persistence.autosave_period_s")), self.requests.autosave)

    def _on_pose(self, name: str, msg: PoseStamped) -> None:
        self.received["pose"] += 1
        p, q = msg.pose.position, msg.pose.orientation
        self._accept_pose(name, msg.header, (p.x, p.y, p.z), (q.w, q.x, q.y, q.z))
        if self.config.node.lockstep and self.active:
            self._on_step()  # a step due on the clock may have been waiting for this pose

    def _on_twist(self, name: str, msg: TwistStamped) -> None:
        """bodies/<name>/twist: the body's angular velocity (a wheel's spin), in the terrain frame
        or, when header.frame_id names the body (or its tf frame), in the body's own axes."""
        self.received["twist"] += 1
        w = msg.twist.angular
        self.inputs.accept_twist(name, msg.header.frame_id, (w.x, w.y, w.z), self.sim.body_state(name).orientation,
                                 self._now_s())

    def _poses_from_tf(self, step_time: float) -> None:
        """Each tf body's pose in the terrain frame at the step's time (node clock); a stale or
        broken chain is counted and the body keeps its last pose."""
        max_age = self.guard.limits.max_tf_age_s
        frame = self.config.frame_id
        tf_input = self.tf_input
        assert tf_input is not None
        for name, body_frame in self.body_frames.items():
            try:
                pose = tf_input.lookup(frame, body_frame, step_time, max_age)
            except StaleTransform as error:
                self.guard.reject("stale_tf", f"body {name!r} holds its pose: {error}")
                continue
            except TransformGap as error:
                self.guard.reject("tf_gap", f"body {name!r} holds its pose: {error}")
                continue
            current = self.sim.body_positions[self.sim.body_index(name)]
            if self.inputs.accept_tf_pose(name, frame, pose.translation, pose.rotation, current, step_time,
                                          functools.partial(tf_input.spin, frame, body_frame, step_time,
                                                            TF_SPIN_WINDOW_S)):
                self.received["tf_pose"] += 1

    def _on_transform(self, msg: TransformStamped) -> None:
        """bodies/transforms: any body's pose, named by child_frame_id (as tf carries it)."""
        self.received["transform"] += 1
        name = msg.child_frame_id
        if name not in self.config_body_names:
            self.guard.reject("unknown_body",
                              f"transform for body {name[:80]!r}; bodies are {sorted(self.config_body_names)}")
            return
        t, q = msg.transform.translation, msg.transform.rotation
        self._accept_pose(name, msg.header, (t.x, t.y, t.z), (q.w, q.x, q.y, q.z))

    def _accept_pose(self, name: str, header, position, orientation) -> None:
        stamp = header.stamp.sec + header.stamp.nanosec * 1e-9
        self.inputs.accept_pose(name, header.frame_id, stamp, position, orientation,
                                self.sim.body_positions[self.sim.body_index(name)], self._now_s())

    def _terrain_replaced(self) -> None:
        """After a reset or a load: nothing pending, the clock restarted, everything republished."""
        self.inputs.terrain_replaced()
        self.step_clock.restart()
        self.maps.terrain_replaced(self.sim.surface)
        self.outputs.terrain_replaced()

    # ----------------------------------------------------------------- stepping
    def _on_step(self) -> None:
        """Advance as many steps as the node clock says are due (shell.step_clock.StepClock: at
        most MAX_CATCH_UP, an overrun counted and dropped, never queued)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        due = self.step_clock.due(now)
        if not due:
            return  # nothing due, or use_sim_time and no /clock yet (a lockstep pose may come first)
        for step_time in due:
            if self.config.node.lockstep and not self.inputs.poses_in_for(step_time, self.sim.dt):
                break  # the pose that arrives last steps it (_on_pose)
            self.step_clock.taken()
            self._step_once(step_time)
        self.step_clock.sample(now, self.sim.time)

    def _step_once(self, step_time: float) -> None:
        """One step that ends at step_time on the node clock."""
        t0 = time.perf_counter()
        if self.tf_input is not None:
            self._poses_from_tf(step_time - self._param("tf_lookup_delay_s"))
        for name, position, orientation, spin in self.inputs.take(self._now_s(), self.sim.time):
            self.sim.set_body_pose(name, position, orientation, spin)
        t_core = time.perf_counter()
        if self.world is not None and self.world.follow(self._followed(step_time)):
            self._window_moved(self.world)
        try:
            report = self.sim.step()
            if self.world is not None:
                self.world.step_sites()
        except Exception as error:  # a defect in the core must not take the node and its terrain down
            self.step_errors += 1
            if self.step_errors == 1:
                self.get_logger().error(f"first failed step:\n{traceback.format_exc()}")
            self.get_logger().error(f"step failed ({self.step_errors} so far): {error!r}; the terrain is kept "
                                    f"and ~/save still answers", throttle_duration_sec=5.0)
            return
        core_ms = (time.perf_counter() - t_core) * 1e3
        self._last_report = report
        for name in report.teleported:
            self.teleported[name] += 1
            now = time.monotonic()
            if now - self._teleport_logged.get(name, -1e9) >= TELEPORT_LOG_PERIOD_S:
                self._teleport_logged[name] = now
                self.get_logger().info(f"body {name} teleported ({self.teleported[name]} so far): its pose "
                                       f"implied more than limits.max_body_speed_mps; no swept contact")
        self._note_terrain_change(report.changed_box, report.loaded_box)
        self.body_outputs.publish(report.bodies, self._stamp())
        self.outputs.after_step()
        self.step_stats.add_step(core_ms, (time.perf_counter() - t0) * 1e3)

    def _followed(self, step_time: float):
        """Where the world's window is to follow: outputs.window_frame's position in the
        terrain frame (None, the bodies, where no frame is set; [] while it cannot be looked up:
        the window stays)."""
        if not self.follow_frame or self.tf_input is None:
            return None
        try:
            pose = self.tf_input.lookup(self.config.frame_id, self.follow_frame,
                                        step_time - self._param("tf_lookup_delay_s"), self.guard.limits.max_tf_age_s)
        except (StaleTransform, TransformGap) as error:
            self.guard.reject("stale_tf" if isinstance(error, StaleTransform) else "tf_gap",
                              f"the window holds where it is: {error}")
            return []
        return [pose.translation[:2]]

    def _world_values(self) -> dict[str, str]:
        """A world's window and store, for /diagnostics."""
        world = self.world
        if world is None:
            return {}
        g = self.sim.geometry
        return {"world_window_origin": f"{g.origin_x:.2f}, {g.origin_y:.2f}", "world_window_moves": str(world.moves),
                "world_tiles_kept": str(len(world.store.tiles)), "world_tiles_mb": f"{world.store.nbytes / 1e6:.1f}",
                "world_blast_sites": str(len(world.sites))}

    def _window_moved(self, world: TiledWorld) -> None:
        """The grid moved over its world: every map of the new window goes out at once."""
        g = self.sim.geometry
        self.outputs.window_moved()
        self.get_logger().debug(f"window moved to ({g.origin_x:.2f}, {g.origin_y:.2f}) ({world.moves} moves, "
                                f"{len(world.store.tiles)} tiles kept)")

    def _note_terrain_change(self, changed_box, loaded_box=None) -> None:
        """Heights changed over a node box (a step's or an edit's): every output and the autosave
        take it from here."""
        if changed_box is not None:
            self.maps.note_change(changed_box)
        self.outputs.note_change(changed_box, loaded_box)

    def _publish_diagnostics(self) -> None:
        report = self._last_report
        maps = self.maps
        diagnosis = diagnose(
            self.stats(),
            {"free_particles": report.free_particles if report else 0,
             "total_particles": report.total_particles if report else 0,
             "substeps_per_step": report.substeps if report else 0, "step_errors": self.step_errors,
             "explosions_accepted": self.requests.explosions_accepted,
             "edits_accepted": self.requests.edits_accepted,
             "rejected_total": sum(self.guard.rejected.values()), "autosaves": maps.autosaves,
             "autosave_failures": maps.autosave_failures, "autosaves_skipped": maps.autosaves_skipped},
            {"sim_time_s": f"{self.sim.time:.3f}", "autosave_snapshot_max_ms": f"{maps.max_snapshot_ms:.3f}",
             "tf_input": self.tf_input.path if self.tf_input else "none", **self._world_values()},
            {"rejected": self.guard.rejected, "received": self.received, "teleported": self.teleported},
            len(self.sim.bodies))
        self.diag_pub.publish(convert.diagnostic_array(f"{self.get_name()}: simulation", diagnosis, self._stamp()))


class TerrainNode(TerrainShell):
    """terrain_node: configured, built and running from construction."""

    def __init__(self, **kwargs):
        kwargs.setdefault("node_name", "terrain_deform")
        super().__init__(kwargs.pop("node_name"), **kwargs)
        self._declare()
        self._build()
        self._start()

    def destroy_node(self):
        self._teardown()
        logging.getLogger("terrain_deform").removeHandler(self._bridge)
        return super().destroy_node()


def main(args=None) -> int:
    return run(TerrainNode, "terrain_node", args)


if __name__ == "__main__":
    sys.exit(main())
