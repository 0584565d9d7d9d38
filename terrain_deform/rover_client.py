"""The client of `make demo-rover`: a four-wheel rover whose chassis this process integrates and
whose wheels terrain_node carries as kinematic bodies on the client's tf tree.

The chassis is a rigid body (6 DOF) on four spring-damper suspensions. Each wheel is taken as
massless along its suspension axis and quasi-static on it: every step its hub moves along that
axis to where the soil carries what the suspension presses on it, by the residual over a
conservative estimate of the soil's stiffness (stiff under a wheel at rest, whose contact patch
answers elastically; soft under a rolling one, whose patch renews and yields), plus the change
of the ground height just ahead of the wheel (from the node's heightmap). Across that axis the
wheel is rigid to the chassis: the soil's force there and its torque about the hub (the drive's
reaction included) act on the chassis. Because they come a step late, they are integrated
implicitly in their velocity terms: the force of the last step plus an estimate of its
derivative with the hub's velocity (a wheel's slip and friction stiffness over its speed), which
keeps a co-simulation against stiff, plastic soil from oscillating.

Coupling: the client takes one step per set of wheel wrenches and contacts the node returns (all
eight messages of one node step) and publishes the wheel poses for the node's next step on /tf,
stamped on the node's step grid (the least of its recent stamps less the step index times dt
gives its clock origin; config/rover_scene.yaml has the node look poses up at the step's time,
tf_lookup_delay_s 0), with a second sample extrapolated three steps ahead: a step the node takes
before the client's pose has arrived (a late client, or steps it catches up on) takes the pose on
the rover's way rather than holding the wheels. A wheel whose reported speed shows a step taken
without its pose keeps its last force for up to three steps; steps that arrive together move the
hubs once.

Sequence: the rover settles on the sand, a charge is detonated through `explosions` beside its
path, the client waits until the crater's heights stop changing, then a speed controller spins
the wheels (PI on the chassis speed over ground, skid steering on heading and lateral offset)
to hold 1 m/s along +x; then it brakes and waits for the final heightmap and costmap. Records
every topic it uses to MCAP and saves run.npz and client.json for terrain_deform.rover_demo.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import pathlib
import sys
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .core.bodies import quaternion_matrix
from .core.grid import GridGeometry, bilinear_heights
from .core.materials import rigid_wheel_sinkage_closed_form

GRAVITY = 9.81
WHEELS = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
LEFT = np.array([True, False, True, False])
FRONT = np.array([True, True, False, False])
Z = np.array([0.0, 0.0, 1.0])
MAP_FRAME, ODOM_FRAME, BASE_FRAME = "map", "odom", "rover/base_link"
GRID_WINDOW = 240  # node steps the estimate of its step grid looks back over
PREDICTION_S = 3.0 / 60.0  # how far ahead each published pose is extrapolated (three node steps)
SMOOTHING_S = 0.03  # time constant of the velocities the extrapolation uses
MAX_HELD_STEPS = 3  # a wheel keeps its last force through at most this many steps the node took apart


# ------------------------------------------------------------------ the rover (ROS-free)
@dataclass
class RoverSpec:
    chassis_mass: float = 42.0  # kg; with the four wheels 50 kg
    wheel_mass: float = 2.0
    wheel_radius: float = 0.15
    wheel_width: float = 0.10
    wheelbase: float = 0.6
    track: float = 0.5
    chassis_size: tuple = (0.8, 0.42, 0.2)  # m, the box whose inertia the chassis has
    mount_z: float = -0.05  # suspension mounts below the chassis centre of mass, m
    spring_k: float = 1500.0  # N/m per corner: 1.9 Hz heave, omega dt = 0.2 at 60 Hz
    damper_c: float = 100.0  # N s/m per corner (damping ratio 0.4)
    extension: float = 0.15  # m, hub below its mount with the spring free
    travel: float = 0.12  # m, from there up to the bump stop
    bump_k: float = 2.0e4  # N/m beyond the travel
    # The hubs' quasi-static relaxation: residual / stiffness per step, the stiffness an
    # overestimate of the soil's (a wheel at rest: the patch's elastic support, some 3e5 N/m;
    # rolling, the patch renews and the plastic stiffness, some 2e4 N/m, rules).
    k_rest: float = 8.0e5  # N/m
    renewal_speed: float = 0.1  # m/s: k = k_rest / (1 + speed / renewal_speed)
    airborne_drop: float = 0.001  # m per step a wheel out of contact for a few steps falls at least
    lookahead: float = 0.1  # m ahead of the axle the ground is followed at (undisturbed there)
    # d(horizontal soil force)/d(hub velocity), per newton of load: a rolling wheel's slip and
    # slip-angle stiffness over its speed, at most the friction of a wheel at rest.
    slip_stiffness: float = 0.8
    lateral_stiffness: float = 0.7
    rest_damping: float = 20.0  # s/m
    speed_floor: float = 0.05  # m/s

    @property
    def mass(self) -> float:
        return self.chassis_mass + 4.0 * self.wheel_mass

    def mounts(self) -> np.ndarray:
        """Suspension mounts in the chassis frame, in WHEELS order."""
        a, b = 0.5 * self.wheelbase, 0.5 * self.track
        return np.array([[a, b, self.mount_z], [a, -b, self.mount_z],
                         [-a, b, self.mount_z], [-a, -b, self.mount_z]])

    def inertia(self) -> np.ndarray:
        """Principal moments of the chassis box, the wheels as point masses at the mounts."""
        x, y, z = self.chassis_size
        m = self.chassis_mass
        r = self.mounts()
        wheels = self.wheel_mass * np.array([np.sum(r[:, 1] ** 2), np.sum(r[:, 0] ** 2),
                                             np.sum(r[:, 0] ** 2 + r[:, 1] ** 2)])
        return np.array([y * y + z * z, x * x + z * z, x * x + y * y]) * m / 12.0 + wheels

    def wheel_load(self) -> float:
        """Static load of each wheel on level ground, N."""
        return self.mass * GRAVITY / 4.0


def axis_angle_quaternion(axis, angle: float) -> np.ndarray:
    s = math.sin(0.5 * angle)
    return np.array([math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s])


def quaternion_product(a, b) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def euler_angles(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a quaternion (w, x, y, z), rad (z-y-x)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _skews(r: np.ndarray) -> np.ndarray:
    """(n, 3, 3) cross-product matrices [r]x of (n, 3) vectors."""
    out = np.zeros((len(r), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b row by row, either a single vector (numpy's cross costs ten times this on 3-vectors)."""
    a, b = np.broadcast_arrays(a, b)
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@dataclass
class RoverState:
    position: np.ndarray  # chassis centre of mass, world (map = odom), m
    velocity: np.ndarray  # m/s, world
    orientation: np.ndarray  # (w, x, y, z), chassis to world
    angular_velocity: np.ndarray  # rad/s, world
    hub_z: np.ndarray  # (4,) world heights of the hubs: the quasi-static state of the wheels
    hub_rate: np.ndarray = field(default_factory=lambda: np.zeros(4))  # m/s, their last motion
    spin_angle: np.ndarray = field(default_factory=lambda: np.zeros(4))  # rad about each axle
    spin_rate: np.ndarray = field(default_factory=lambda: np.zeros(4))  # rad/s


class RoverModel:
    """The chassis and its four quasi-static wheels; step() advances one node step."""

    def __init__(self, spec: RoverSpec, position_xy, heading: float = 0.0, ground: float = 0.0,
                 substeps: int = 2, initial_sinkage: float = 0.0):
        self.spec = spec
        self.substeps = substeps
        self.mounts = spec.mounts()
        self.inertia = spec.inertia()
        d = spec.extension - spec.chassis_mass * GRAVITY / 4.0 / spec.spring_k  # static extension
        hub = ground + spec.wheel_radius - initial_sinkage
        self.state = RoverState(np.array([position_xy[0], position_xy[1], hub + d - spec.mount_z]), np.zeros(3),
                                axis_angle_quaternion(Z, heading), np.zeros(3), np.full(4, hub))
        self.smooth_velocity = np.zeros(3)  # low-passed over SMOOTHING_S, for extrapolating
        self.smooth_angular_velocity = np.zeros(3)

    # -- geometry
    def rotation(self) -> np.ndarray:
        return quaternion_matrix(self.state.orientation)

    def mount_world(self, rot=None) -> np.ndarray:
        rot = self.rotation() if rot is None else rot
        return self.state.position + self.mounts @ rot.T

    def extensions(self, rot=None) -> np.ndarray:
        """Hub below each mount along the chassis z axis, m."""
        rot = self.rotation() if rot is None else rot
        return (self.mount_world(rot)[:, 2] - self.state.hub_z) / max(rot[2, 2], 0.2)

    def hub_world(self, rot=None) -> np.ndarray:
        rot = self.rotation() if rot is None else rot
        return self.mount_world(rot) - self.extensions(rot)[:, None] * rot[:, 2][None, :]

    def suspension_force(self, d: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Along the chassis z axis, on the chassis (> 0 pushes it up), per corner."""
        s = self.spec
        f = s.spring_k * (s.extension - d) - s.damper_c * rate
        f = np.where(d < s.extension - s.travel, f + s.bump_k * (s.extension - s.travel - d), f)
        return np.where(d >= s.extension, np.minimum(f, 0.0), f)

    def wheel_poses(self):
        """(hub positions (4, 3), wheel orientations (4, 4), both world; hub offsets in the
        chassis frame (4, 3); spin quaternions about each axle (4, 4))."""
        rot = self.rotation()
        hubs = self.hub_world(rot)
        local = (hubs - self.state.position) @ rot
        spins = np.array([axis_angle_quaternion((0.0, 1.0, 0.0), a) for a in self.state.spin_angle])
        quats = np.array([quaternion_product(self.state.orientation, q) for q in spins])
        return hubs, quats, local, spins

    def pose_ahead(self, seconds: float):
        """(chassis position, orientation, hub offsets in the chassis frame (4, 3), spin
        quaternions (4, 4)) extrapolated `seconds` ahead at the smoothed velocities (a jitter
        of the chassis on the soil is not extrapolated); the hubs move with the chassis across
        the suspension axis and keep their heights (where the soil holds them)."""
        st = self.state
        rot = self.rotation()
        hubs = self.hub_world(rot)
        position = st.position + seconds * self.smooth_velocity
        angle = float(np.linalg.norm(self.smooth_angular_velocity)) * seconds
        orientation = st.orientation
        if angle > 0.0:
            turn = axis_angle_quaternion(self.smooth_angular_velocity * seconds / angle, angle)
            orientation = quaternion_product(turn, orientation)
            orientation = orientation / np.linalg.norm(orientation)
        rot_ahead = quaternion_matrix(orientation)
        hubs_ahead = position + (hubs - st.position) @ rot @ rot_ahead.T
        hubs_ahead[:, 2] = hubs[:, 2]
        local = (hubs_ahead - position) @ rot_ahead
        spins = np.array([axis_angle_quaternion((0.0, 1.0, 0.0), a)
                          for a in st.spin_angle + seconds * st.spin_rate])
        return position, orientation, local, spins

    def hub_velocities(self) -> np.ndarray:
        st = self.state
        return st.velocity[None, :] + _cross(st.angular_velocity, self.hub_world() - st.position)

    def soil_damping(self, heading: np.ndarray, speeds: np.ndarray, loads: np.ndarray) -> np.ndarray:
        """(4, 3, 3) estimates of -d(horizontal soil force)/d(hub velocity), N s/m."""
        s = self.spec
        lateral = _cross(Z, heading)
        rim = np.abs(self.state.spin_rate) * s.wheel_radius
        out = np.zeros((4, 3, 3))
        for i in range(4):
            w = max(float(loads[i]), 0.0)
            c_long = min(s.slip_stiffness * w / max(rim[i], abs(speeds[i]), s.speed_floor), s.rest_damping * w)
            c_lat = min(s.lateral_stiffness * w / max(abs(speeds[i]), s.speed_floor), s.rest_damping * w)
            out[i] = c_long * np.outer(heading, heading) + c_lat * np.outer(lateral, lateral)
        return out

    # -- one step
    def step(self, dt: float, forces: np.ndarray, torques: np.ndarray, spin_rate, hub_velocity_used=None,
             ground_ahead=None, relax: bool = True, airborne=None) -> dict:
        """Advance dt under the soil's wrenches on the wheels ((4, 3) forces, N, and torques about
        the hubs, N m, world), measured with the hubs moving at hub_velocity_used ((4, 3), m/s;
        None: as they move now), the wheels spinning at spin_rate (4,) rad/s from now.
        ground_ahead(points (4, 2)) -> (4,) ground heights. relax: move the hubs on the residual
        (once for steps that all saw the same hub heights); airborne (4,) bool: wheels out of
        contact for a while, which fall at least airborne_drop. Returns the step's suspension
        forces and hub residuals."""
        s, st = self.spec, self.state
        st.spin_rate = np.asarray(spin_rate, dtype=np.float64)
        rot = self.rotation()
        hubs_before = self.hub_world(rot)
        heading_before = rot[:, 0].copy()
        heading = np.array([rot[0, 0], rot[1, 0], 0.0])
        heading /= max(float(np.linalg.norm(heading)), 1e-9)
        if hub_velocity_used is None:
            hub_velocity_used = self.hub_velocities()
        damping = self.soil_damping(heading, hub_velocity_used @ heading, forces @ Z)
        h = dt / self.substeps
        g = np.array([0.0, 0.0, -GRAVITY])
        inertia_b = np.diag(self.inertia)
        mass = np.zeros((6, 6))
        for _ in range(self.substeps):
            rot = self.rotation()
            ez = rot[:, 2]
            tilt = max(float(ez[2]), 0.2)
            w = st.angular_velocity
            mounts = self.mount_world(rot)
            d = (mounts[:, 2] - st.hub_z) / tilt
            hubs = mounts - d[:, None] * ez[None, :]
            r_m, r_h = mounts - st.position, hubs - st.position
            rate = ((st.velocity[None, :] + _cross(w, r_m)) @ ez - st.hub_rate) / tilt
            fs = self.suspension_force(d, rate)
            v_hub = st.velocity[None, :] + _cross(w, r_h)
            soil = forces - np.einsum("ijk,ik->ij", damping, v_hub - hub_velocity_used)
            across = soil + s.wheel_mass * g  # what a wheel passes on across its suspension axis
            across = across - np.outer(across @ ez, ez)
            hanging = d >= s.extension  # a wheel at full extension hangs from its mount
            across += np.where(hanging[:, None], s.wheel_mass * g[None, :], 0.0)
            force = s.chassis_mass * g + across.sum(axis=0) + fs.sum() * ez
            inertia_w = rot @ inertia_b @ rot.T
            torque = (_cross(r_m, fs[:, None] * ez[None, :]).sum(axis=0) + _cross(r_h, across).sum(axis=0)
                      + torques.sum(axis=0) - _cross(w, inertia_w @ w))
            # Implicit in the soil's and the dampers' velocity terms: (M + h D) du = h Q, with the
            # mass across the suspension axis the rover's, along it the chassis's; D sums
            # J^T C J over the hubs and mounts, J = [I, -[r]x] mapping (v, w) to a point's velocity.
            mass[:3, :3] = s.mass * np.eye(3) - (s.mass - s.chassis_mass) * np.outer(ez, ez)
            mass[3:, 3:] = inertia_w
            c = np.concatenate([damping, np.broadcast_to(s.damper_c * np.outer(ez, ez), (4, 3, 3))])
            sk = _skews(np.concatenate([r_h, r_m]))
            c_sk = c @ sk
            big_d = np.empty((6, 6))
            big_d[:3, :3] = c.sum(axis=0)
            big_d[:3, 3:] = -c_sk.sum(axis=0)
            big_d[3:, :3] = (sk @ c).sum(axis=0)
            big_d[3:, 3:] = -(sk @ c_sk).sum(axis=0)
            du = np.linalg.solve(mass + h * big_d, h * np.concatenate([force, torque]))
            st.velocity = st.velocity + du[:3]
            st.angular_velocity = w + du[3:]
            st.position = st.position + h * st.velocity
            angle = float(np.linalg.norm(st.angular_velocity)) * h
            if angle > 0.0:
                q = quaternion_product(axis_angle_quaternion(st.angular_velocity / (angle / h), angle), st.orientation)
                st.orientation = q / np.linalg.norm(q)
        # The hubs, massless across the suspension axis: each moves to where the soil carries
        # what its suspension presses on it, and with the ground ahead of it.
        rot = self.rotation()
        ez = rot[:, 2]
        tilt = max(float(ez[2]), 0.2)
        mounts = self.mount_world(rot)
        d = (mounts[:, 2] - st.hub_z) / tilt
        rate = ((st.velocity[None, :] + _cross(st.angular_velocity, mounts - st.position)) @ ez - st.hub_rate) / tilt
        fs = self.suspension_force(d, rate)
        carried = forces @ ez
        pressed = np.maximum(fs + s.wheel_mass * GRAVITY * ez[2], 1e-6)
        residual = carried - pressed
        hubs_after = self.hub_world(rot)
        speed = np.linalg.norm((hubs_after - hubs_before)[:, :2], axis=1) / dt
        move = residual / (s.k_rest / (1.0 + speed / s.renewal_speed)) if relax else np.zeros(4)
        if airborne is not None:
            move = np.where(airborne, np.minimum(move, -s.airborne_drop), move)
        follow = np.zeros(4)
        if ground_ahead is not None:
            def ahead(hubs, head):
                return hubs[:, :2] + s.lookahead * head[:2] / max(float(np.linalg.norm(head[:2])), 1e-9)
            z0 = ground_ahead(ahead(hubs_before, heading_before))
            z1 = ground_ahead(ahead(hubs_after, rot[:, 0]))
            follow = np.where(np.isfinite(z0) & np.isfinite(z1), z1 - z0, 0.0)
        old = st.hub_z.copy()
        st.hub_z = np.maximum(st.hub_z + move * ez[2] + follow, mounts[:, 2] - s.extension * ez[2])
        st.hub_rate = (st.hub_z - old) / dt
        st.spin_angle = st.spin_angle + st.spin_rate * dt
        a = min(1.0, dt / SMOOTHING_S)
        self.smooth_velocity += a * (st.velocity - self.smooth_velocity)
        self.smooth_angular_velocity += a * (st.angular_velocity - self.smooth_angular_velocity)
        return {"suspension_n": fs, "residual_n": residual}


@dataclass
class DriveController:
    """PI on the chassis speed over ground to the wheels' spin; skid steering (the left and right
    wheels' spins apart) on the heading and the lateral offset from the path y = path_y."""

    radius: float
    track: float
    path_y: float
    speed: float = 1.0  # m/s
    ramp_s: float = 0.8  # to full speed
    kp: float = 1.0  # (m/s of rim speed) per (m/s of error)
    ki: float = 2.0
    integral_limit: float = 0.6  # m
    spin_accel: float = 25.0  # rad/s^2, the drive's most
    k_lateral: float = 1.2  # rad of heading per m off the path
    max_heading: float = 0.35  # rad
    k_heading: float = 3.0  # rad/s of yaw per rad
    skid: float = 2.0  # skid steering needs about this many times the kinematic spin difference
    integral: float = 0.0
    spin: float = 0.0  # rad/s, the mean of the four

    def command(self, t: float, dt: float, velocity: np.ndarray, heading: np.ndarray, y: float, yaw: float,
                braking: bool = False) -> tuple[np.ndarray, float]:
        """Spin rates (4,) in WHEELS order and the speed wanted now: up the ramp from t = 0 to
        the set speed, or (braking) down it from t = 0 to a stop."""
        share = min(1.0, t / self.ramp_s)
        wanted = self.speed * (1.0 - share if braking else share)
        error = wanted - float(velocity @ heading)
        self.integral = float(np.clip(self.integral + error * dt, -self.integral_limit, self.integral_limit))
        target = (wanted + self.kp * error + self.ki * self.integral) / self.radius
        if braking and wanted == 0.0:
            target, self.integral = 0.0, 0.0
        step = self.spin_accel * dt
        self.spin += float(np.clip(target - self.spin, -step, step))
        heading_wanted = float(np.clip(self.k_lateral * (self.path_y - y), -self.max_heading, self.max_heading))
        yaw_rate = self.k_heading * math.atan2(math.sin(heading_wanted - yaw), math.cos(heading_wanted - yaw))
        ramp = min(1.0, abs(self.spin) * self.radius / 0.3)  # no steering while standing
        apart = ramp * self.skid * yaw_rate * 0.5 * self.track / self.radius
        return np.where(LEFT, self.spin - apart, self.spin + apart), wanted


# ------------------------------------------------------------------ the scene
@dataclass(frozen=True)
class RoverScene:
    """Where the rover starts and drives, and the charge beside its path (with the crater it
    opens in sand: config/rover_scene.yaml's grid)."""

    start_x: float = 0.8
    path_y: float = 2.4
    speed: float = 1.0
    charge_xy: tuple = (4.2, 1.1)
    charge_kg: float = 16.0  # eq. 10: a 1.8 m crater; its rim (1.1 m from the centre) under the right wheels
    material: str = "sand"

    @property
    def wheel_frames(self) -> dict[str, str]:
        return {w: f"rover/{w}" for w in WHEELS}


def flat_sinkage_band(material: str, load: float, spec: RoverSpec) -> tuple[float, float]:
    """Bekker's rigid-wheel sinkage for a load: (at rest, both halves of the contact bearing it;
    rolling, the front half bearing it), m."""
    d, b = 2.0 * spec.wheel_radius, spec.wheel_width
    return (rigid_wheel_sinkage_closed_form(material, load, d, b, at_rest=True),
            rigid_wheel_sinkage_closed_form(material, load, d, b))


# ------------------------------------------------------------------ ROS
def _ros_client_class():
    """The rclpy node class (its imports kept out of the model's)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TransformStamped, WrenchStamped
    from nav_msgs.msg import OccupancyGrid
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message, serialize_message
    from rclpy.time import Time
    from terrain_deform_msgs.msg import BodyContact, Explosion, HeightMap, HeightMapUpdate
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import Marker, MarkerArray

    from .convert import apply_update, heightmap_array, occupancy_grid_array
    from .node import LATCHED, STREAM
    from .tf_input import TF_QOS, TF_STATIC_QOS

    recorded = {"/terrain/heightmap": (HeightMap, LATCHED), "/terrain/heightmap_updates": (HeightMapUpdate, STREAM),
                "/terrain/traversability": (OccupancyGrid, LATCHED), "/terrain/mesh": (MarkerArray, STREAM),
                "/diagnostics": (DiagnosticArray, STREAM)}
    for w in WHEELS:
        recorded[f"/bodies/{w}/wrench"] = (WrenchStamped, STREAM)
        recorded[f"/bodies/{w}/contact"] = (BodyContact, STREAM)
    published = {"/tf": TFMessage, "/tf_static": TFMessage, "/explosions": Explosion, "/rover/markers": MarkerArray}

    def transform(stamp, parent: str, child: str, translation, rotation) -> TransformStamped:
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = parent
        t.child_frame_id = child
        set_transform(t, translation, rotation)
        return t

    def set_transform(t: TransformStamped, translation, rotation) -> None:
        v, r = t.transform.translation, t.transform.rotation
        v.x, v.y, v.z = float(translation[0]), float(translation[1]), float(translation[2])
        r.w, r.x, r.y, r.z = float(rotation[0]), float(rotation[1]), float(rotation[2]), float(rotation[3])

    class RoverClient(Node):
        """Subscribes (raw, recording every message) to the node's wheel wrenches and contacts,
        heightmaps, costmap, mesh and diagnostics; publishes the rover's tf, its markers and the
        charge. Complete wheel sets (all eight messages of one node step) queue on `ready`."""

        def __init__(self, recorder, scene: RoverScene, spec: RoverSpec, step_rate: float):
            super().__init__("terrain_rover_client")
            self.recorder, self.scene, self.spec = recorder, scene, spec
            self.step_ns = int(round(1e9 / step_rate))
            self.horizon = Duration(nanoseconds=int(PREDICTION_S * 1e9))
            self.pending: dict[int, dict] = {}  # node step stamp (ns): {(wheel, "wrench"|"contact"): message}
            self.ready: list[tuple[int, int, dict]] = []  # (stamp ns, step index, messages)
            self.sets = 0  # complete sets so far: the node's step index, counted from the first
            self.offsets: deque = deque(maxlen=GRID_WINDOW)  # stamp - index dt of the recent sets
            self.heightmap: np.ndarray | None = None
            self.geometry: GridGeometry | None = None
            self.watch_box: tuple | None = None  # (row0, col0, row1, col1) around the crater
            self.last_change_in_box = -math.inf  # wall time of the last height change there
            self.traversability: np.ndarray | None = None
            self.traversability_at = -math.inf
            self.diagnostics: dict[str, str] = {}
            self._tf_msg: TFMessage | None = None
            for topic, (msg_type, qos) in recorded.items():
                recorder.add_topic(topic, msg_type)
                self.create_subscription(msg_type, topic, functools.partial(self._on_message, topic, msg_type), qos,
                                         raw=True)
            for topic, msg_type in published.items():
                recorder.add_topic(topic, msg_type)
            self.tf_pub = self.create_publisher(TFMessage, "/tf", TF_QOS)
            self.tf_static_pub = self.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
            self.explosion_pub = self.create_publisher(Explosion, "/explosions", STREAM)
            self.marker_pub = self.create_publisher(MarkerArray, "/rover/markers", LATCHED)

        # -- out
        def publish(self, topic: str, publisher, msg) -> None:
            publisher.publish(msg)
            self.recorder.write(topic, serialize_message(msg), time.time_ns())

        def publish_static(self) -> None:
            stamp = self.get_clock().now().to_msg()
            self.publish("/tf_static", self.tf_static_pub,
                         TFMessage(transforms=[transform(stamp, MAP_FRAME, ODOM_FRAME, (0, 0, 0), (1, 0, 0, 0))]))

        def publish_pose(self, model: RoverModel, stamp_ns: int | None = None, parked_s: float = 0.0) -> None:
            """odom -> rover/base_link (the chassis) and rover/base_link -> each wheel (its hub,
            with the suspension's travel, turned by its spin about the axle), stamped stamp_ns
            (wall clock; None: now), and the same extrapolated PREDICTION_S ahead, stamped then:
            a node step that comes before the next pose (a late client, or steps the node
            catches up on) takes the pose on the rover's way instead of holding the wheels.
            parked_s > 0: the second sample is the same pose that much later (the rover stays)."""
            now = self.get_clock().now() if stamp_ns is None else Time(nanoseconds=int(stamp_ns))
            later = Duration(nanoseconds=int(parked_s * 1e9)) if parked_s > 0.0 else self.horizon
            stamps = (now.to_msg(), (now + later).to_msg())
            if self._tf_msg is None:
                links = [(ODOM_FRAME, BASE_FRAME)] + [(BASE_FRAME, self.scene.wheel_frames[w]) for w in WHEELS]
                self._tf_msg = TFMessage(transforms=[transform(stamp, parent, child, (0, 0, 0), (1, 0, 0, 0))
                                                     for stamp in stamps for parent, child in links])
            poses = []
            for ahead in (0.0, 0.0 if parked_s > 0.0 else PREDICTION_S):
                position, orientation, local, spins = model.pose_ahead(ahead)
                poses += [(position, orientation)] + [(local[i], spins[i]) for i in range(4)]
            for k, (t, pose) in enumerate(zip(self._tf_msg.transforms, poses)):
                t.header.stamp = stamps[k // 5]
                set_transform(t, *pose)
            self.publish("/tf", self.tf_pub, self._tf_msg)

        def publish_markers(self) -> None:
            """The chassis and the wheels as frame-locked markers (Foxglove and RViz draw the
            rover from these and the tf tree), a white bar on each wheel to show it turn."""
            s = self.spec
            markers: list = []

            def marker(frame: str, kind: int, scale, colour, position=(0.0, 0.0, 0.0), rotation=(1.0, 0.0, 0.0, 0.0)):
                m = Marker(ns="rover", id=len(markers), type=kind, action=Marker.ADD, frame_locked=True)
                m.header.frame_id = frame
                m.pose.position.x, m.pose.position.y, m.pose.position.z = position
                m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = rotation
                m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
                m.color.r, m.color.g, m.color.b, m.color.a = colour
                markers.append(m)

            marker(BASE_FRAME, Marker.CUBE, s.chassis_size, (0.85, 0.45, 0.1, 0.9))
            axle = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # the cylinder's z onto the wheel's y
            for w in WHEELS:
                frame = self.scene.wheel_frames[w]
                marker(frame, Marker.CYLINDER, (2 * s.wheel_radius, 2 * s.wheel_radius, s.wheel_width),
                       (0.15, 0.15, 0.15, 1.0), rotation=axle)
                side = 0.5 * s.wheel_width + 0.005
                marker(frame, Marker.CUBE, (1.8 * s.wheel_radius, 0.01, 0.03), (0.9, 0.9, 0.9, 1.0),
                       position=(0.0, side if LEFT[WHEELS.index(w)] else -side, 0.0))
            self.publish("/rover/markers", self.marker_pub, MarkerArray(markers=markers))

        def detonate(self, position, tnt_kg: float) -> None:
            msg = Explosion(tnt_mass_kg=float(tnt_kg))
            msg.header.frame_id = MAP_FRAME
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.position.x, msg.position.y, msg.position.z = (float(v) for v in position)
            self.publish("/explosions", self.explosion_pub, msg)

        # -- in
        def _on_message(self, topic: str, msg_type, data: bytes) -> None:
            self.recorder.write(topic, data, time.time_ns())
            if topic.startswith("/bodies/"):
                _, _, wheel, kind = topic.split("/")
                msg = deserialize_message(data, msg_type)
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                entry = self.pending.setdefault(stamp, {})
                entry[(wheel, kind)] = msg
                if len(entry) == 2 * len(WHEELS):
                    del self.pending[stamp]
                    for older in [s for s in self.pending if s < stamp]:  # sets complete in order: lost
                        del self.pending[older]
                    self.sets += 1
                    self.offsets.append(stamp - self.sets * self.step_ns)
                    self.ready.append((stamp, self.sets, entry))
            elif topic == "/terrain/heightmap":
                msg = deserialize_message(data, msg_type)
                info = msg.info
                self.geometry = GridGeometry(info.width, info.height, info.resolution, info.origin.position.x,
                                             info.origin.position.y)
                self.heightmap = heightmap_array(msg).astype(np.float64)
            elif topic == "/terrain/heightmap_updates" and self.heightmap is not None:
                msg = deserialize_message(data, msg_type)
                apply_update(self.heightmap, msg)
                box = self.watch_box
                if box is not None and not (msg.y > box[2] or msg.y + msg.height - 1 < box[0]
                                            or msg.x > box[3] or msg.x + msg.width - 1 < box[1]):
                    self.last_change_in_box = time.monotonic()
            elif topic == "/terrain/traversability":
                self.traversability = occupancy_grid_array(deserialize_message(data, msg_type))
                self.traversability_at = time.monotonic()
            elif topic == "/diagnostics":
                for status in deserialize_message(data, msg_type).status:
                    self.diagnostics.update({kv.key: kv.value for kv in status.values})

        def step_time_ns(self, index: int) -> int:
            """When the node's step `index` is due on its clock: steps fall due at origin +
            index dt and are stamped when done, so the origin is the least of the recent stamps
            less index dt."""
            return int(min(self.offsets) + index * self.step_ns)

        def ground_ahead(self, points: np.ndarray) -> np.ndarray:
            if self.heightmap is None or self.geometry is None:
                return np.full(len(points), np.nan)
            return bilinear_heights(self.geometry, self.heightmap, points[:, 0], points[:, 1])[0]

    return RoverClient


def _spin_until(executor, condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.005)
    return condition()


LOG_FIELDS = ("t", "phase", "x", "y", "z", "roll", "pitch", "yaw", "speed", "speed_wanted", "spin_cmd")
WHEEL_FIELDS = ("sinkage", "slip", "load", "area", "drawbar", "resistance_torque", "forward_speed", "spin",
                "in_contact", "hub_x", "hub_y", "hub_z", "suspension", "stalled")
PHASES = ("settle", "crater", "drive", "brake", "hold")
SETTLE_S = 0.5  # at rest before the charge
CRATER_MIN_S, CRATER_QUIET_S, CRATER_MAX_S = 1.0, 0.5, 4.0  # waiting for the crater's heights to stop changing
HOLD_S = 1.2  # at rest after the stop, for the last heightmap and costmap
BRAKE_EXTRA_S = 0.2  # after the speed ramp down


class DriveRun:
    """One run of the scene: the phases, the model stepped once per node step, the logs."""

    def __init__(self, client, model: RoverModel, scene: RoverScene, drive_s: float, step_rate: float):
        self.client, self.model, self.scene = client, model, scene
        self.drive_s, self.dt = drive_s, 1.0 / step_rate
        spec = model.spec
        self.drive = DriveController(spec.wheel_radius, spec.track, scene.path_y, scene.speed)
        self.phase, self.phase_start, self.steps = "settle", 0, 0
        self.marks: dict[str, float | None] = {"detonated_at_s": None, "settled_at_s": None,
                                               "drive_started_s": None, "drive_ended_s": None}
        self.last_forces, self.last_torques = np.zeros((4, 3)), np.zeros((4, 3))
        self.hubs_prev = model.hub_world()
        self.hub_velocity = np.zeros((4, 3))  # over the last published step: what the node moves the hubs at
        self.held = np.zeros(4, dtype=int)
        self.out_of_contact = np.zeros(4, dtype=int)
        self.stalled_steps = 0
        self.latencies: list[float] = []  # ms from a node step's stamp to the client's pose for the next
        self.rows: list[list[float]] = []
        self.wheel_rows: list[np.ndarray] = []
        # Heights before the charge and once the crater has settled.
        self.before: np.ndarray = np.zeros((0, 0))
        self.crater: np.ndarray = np.zeros((0, 0))
        self.hold_since = math.inf
        g = client.geometry
        cx, cy = scene.charge_xy
        col, row = int((cx - g.origin_x) / g.resolution), int((cy - g.origin_y) / g.resolution)
        reach = int(1.6 / g.resolution)
        client.watch_box = (max(row - reach, 0), max(col - reach, 0), min(row + reach, g.size_y - 1),
                            min(col + reach, g.size_x - 1))
        self.ground = float(client.ground_ahead(np.array([[cx, cy]]))[0])

    @property
    def done(self) -> bool:
        quiet = time.monotonic() - self.hold_since
        return self.phase == "hold" and ((quiet >= HOLD_S and self.client.traversability_at > self.hold_since + 0.2)
                                         or quiet > 4.0)

    def _advance_phase(self, t: float) -> None:
        in_phase = (self.steps - self.phase_start) * self.dt
        c, phase = self.client, self.phase
        if phase == "settle" and in_phase >= SETTLE_S:
            self.before = c.heightmap.copy()
            c.detonate((*self.scene.charge_xy, self.ground), self.scene.charge_kg)
            self.marks["detonated_at_s"] = t
            self.phase, self.phase_start = "crater", self.steps
        elif phase == "crater":
            quiet = time.monotonic() - c.last_change_in_box
            if (in_phase >= CRATER_MIN_S and quiet >= CRATER_QUIET_S) or in_phase >= CRATER_MAX_S:
                self.crater = c.heightmap.copy()
                self.marks["settled_at_s"] = self.marks["drive_started_s"] = t
                self.phase, self.phase_start = "drive", self.steps
        elif phase == "drive" and in_phase >= self.drive_s:
            self.marks["drive_ended_s"] = t
            self.phase, self.phase_start = "brake", self.steps
        elif phase == "brake" and in_phase >= self.drive.ramp_s + BRAKE_EXTRA_S:
            self.phase, self.phase_start, self.hold_since = "hold", self.steps, time.monotonic()

    def step(self, stamp: int, index: int, entry: dict, relax: bool) -> None:
        """One node step's wheel set: the model advances one step and publishes its pose for the
        node's next. relax: move the hubs on this set's residuals (the last of a batch)."""
        model, dt = self.model, self.dt
        self.steps += 1
        t = self.steps * dt
        forces, torques = np.zeros((4, 3)), np.zeros((4, 3))
        contacts = []
        for i, w in enumerate(WHEELS):
            wrench = entry[(w, "wrench")].wrench  # what the chassis integrates
            forces[i] = (wrench.force.x, wrench.force.y, wrench.force.z)
            torques[i] = (wrench.torque.x, wrench.torque.y, wrench.torque.z)
            contacts.append(entry[(w, "contact")])
        rot = model.rotation()
        heading = np.array([rot[0, 0], rot[1, 0], 0.0])
        heading /= np.linalg.norm(heading)
        # The node's wheel speed against the one the published poses imply: a step the node took
        # without the pose meant for it does not belong to the motion; that wheel keeps the last
        # force for a few steps.
        used = np.array([c.forward_speed_mps for c in contacts])
        expected = self.hub_velocity @ heading
        stalled = np.abs(used - expected) > 0.25 + 0.3 * np.abs(expected)
        self.held = np.where(stalled, self.held + 1, 0)
        stalled &= self.held <= MAX_HELD_STEPS
        self.stalled_steps += int(np.any(stalled))
        forces = np.where(stalled[:, None], self.last_forces, forces)
        torques = np.where(stalled[:, None], self.last_torques, torques)
        self.out_of_contact = np.where([c.in_contact for c in contacts], 0, self.out_of_contact + 1)
        self._advance_phase(t)
        roll, pitch, yaw = euler_angles(model.state.orientation)
        if self.phase in ("drive", "brake"):
            spins, wanted = self.drive.command((self.steps - self.phase_start) * dt, dt, model.state.velocity,
                                               heading, float(model.state.position[1]), yaw, self.phase == "brake")
        else:
            spins, wanted = np.zeros(4), 0.0
        info = model.step(dt, forces, torques, spins, self.hub_velocity, self.client.ground_ahead, relax,
                          self.out_of_contact >= 3)
        hubs = model.hub_world()
        self.hub_velocity = (hubs - self.hubs_prev) / dt
        self.hubs_prev = hubs
        self.last_forces, self.last_torques = forces, torques
        self.client.publish_pose(model, self.client.step_time_ns(index + 1))  # on the node's step grid
        self.latencies.append((time.time_ns() - stamp) * 1e-6)
        self.rows.append([t, PHASES.index(self.phase), *model.state.position, roll, pitch, yaw,
                          float(model.state.velocity @ heading), wanted, self.drive.spin])
        self.wheel_rows.append(np.array([[c.sinkage_m, c.slip_ratio, c.normal_load_n, c.contact_area_m2,
                                          c.drawbar_pull_n, c.rolling_resistance_torque_nm, c.forward_speed_mps,
                                          c.wheel_spin_rad_s, float(c.in_contact), *hubs[i], info["suspension_n"][i],
                                          float(stalled[i])] for i, c in enumerate(contacts)]))
        if self.steps % int(round(1.0 / dt)) == 0:
            print(f"  [{self.phase:>6}] sim {t:5.1f} s  x {model.state.position[0]:5.2f} m  "
                  f"speed {self.rows[-1][8]:4.2f} m/s  sinkage "
                  + " ".join(f"{c.sinkage_m * 100:4.1f}" for c in contacts) + " cm  slip "
                  + " ".join(f"{c.slip_ratio:+.2f}" for c in contacts)
                  + f"  real-time factor {self.client.diagnostics.get('real_time_factor', '?')}", flush=True)

    def save(self, out: pathlib.Path, result: dict) -> None:
        c, g = self.client, self.client.geometry
        cost = c.traversability if c.traversability is not None else np.zeros((0, 0), np.int8)
        np.savez_compressed(
            out / "run.npz", log=np.array(self.rows), log_fields=np.array(LOG_FIELDS), wheels=np.array(self.wheel_rows),
            wheel_fields=np.array(WHEEL_FIELDS), wheel_names=np.array(WHEELS),
            final_heights=c.heightmap.astype(np.float32), crater_heights=self.crater.astype(np.float32),
            before_heights=self.before.astype(np.float32), traversability=cost,
            grid_info=np.array([g.size_x, g.size_y, g.resolution, g.origin_x, g.origin_y]))
        lat = np.array(self.latencies)
        result.update(self.marks)
        result.update({"steps": self.steps, "stalled_steps": self.stalled_steps,
                       "pose_latency_ms": {"median": float(np.median(lat)), "p90": float(np.percentile(lat, 90)),
                                           "max": float(lat.max())},
                       "diagnostics": c.diagnostics, "recorded_messages": c.recorder.counts})
        (out / "client.json").write_text(json.dumps(result, indent=2))


def _handshake(executor, client, model: RoverModel, load: float) -> bool:
    """The model waits, publishing its pose for every step the node reports, until the node has
    carried every wheel on it for three steps (its first steps may use older poses, or none)."""
    carried, deadline = 0, time.monotonic() + 20.0
    while carried < 3:
        if time.monotonic() > deadline or not _spin_until(executor, lambda: bool(client.ready), 10.0):
            return False
        _, index, entry = client.ready.pop()
        client.ready.clear()
        if index % 30 == 0:  # latched, but a slow discovery can miss it
            client.publish_static()
        loads = np.array([entry[(w, "contact")].normal_load_n for w in WHEELS])
        carried = carried + 1 if np.all(loads > 0.3 * load) else 0
        client.publish_pose(model, client.step_time_ns(index + 1))
    return True


def run(out: pathlib.Path, drive_s: float, scene: RoverScene | None = None, step_rate: float = 60.0) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from .recording import McapRecorder

    scene = scene or RoverScene()
    spec = RoverSpec()
    out.mkdir(parents=True, exist_ok=True)
    rclpy.init()
    recorder = McapRecorder(out / "rover.mcap")
    client = _ros_client_class()(recorder, scene, spec, step_rate)
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    load = spec.wheel_load()
    at_rest, _ = flat_sinkage_band(scene.material, load, spec)
    model = RoverModel(spec, (scene.start_x, scene.path_y), 0.0, initial_sinkage=at_rest)
    result: dict = {"dt": 1.0 / step_rate, "drive_s": drive_s,
                    "scene": {**scene.__dict__, "charge_xy": list(scene.charge_xy)}, "wheel_load_static_n": load}
    wall0 = time.monotonic()
    try:
        client.publish_static()
        client.publish_markers()
        # Until the node steps, the pose on a wall-clock timer, so that its first step finds it.
        waiting = client.create_timer(0.05, lambda: client.publish_pose(model))
        if not _spin_until(executor, lambda: client.heightmap is not None and bool(client.ready), 90.0):
            print("rover client: terrain_node did not come up (no heightmap or wheel wrenches)", file=sys.stderr)
            return 1
        client.destroy_timer(waiting)
        if not _handshake(executor, client, model, load):
            print("rover client: terrain_node does not carry the wheels on the client's tf", file=sys.stderr)
            return 1
        drive = DriveRun(client, model, scene, drive_s, step_rate)
        while not drive.done:
            if not _spin_until(executor, lambda: bool(client.ready), 10.0):
                print("rover client: the wheel wrenches stopped", file=sys.stderr)
                return 1
            batch, client.ready = client.ready, []
            for j, (stamp, index, entry) in enumerate(batch):
                # Steps the node took back to back saw the same published hub heights: the hubs
                # relax on the last of them only.
                drive.step(stamp, index, entry, relax=j == len(batch) - 1)
        client.publish_pose(model, parked_s=3.0)  # parked where it stopped while the node runs on
        _spin_until(executor, lambda: False, 0.3)  # the last messages into the recording
        result["wall_s"] = time.monotonic() - wall0
        drive.save(out, result)
        return 0
    finally:
        recorder.close()
        executor.shutdown()
        client.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the rover client of make demo-rover")
    parser.add_argument("--out", default="out/rover")
    parser.add_argument("--seconds", type=float, default=6.5, help="simulated seconds of driving")
    args = parser.parse_args(argv)
    return run(pathlib.Path(args.out), args.seconds)


if __name__ == "__main__":
    sys.exit(main())
