"""Rigid bodies that touch the terrain (spheres, wheels, feet), and what it reports for each."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .contact_law import ContactLaw
from .types import BodyMode, BodyShape


@dataclass
class RigidBody:
    name: str
    radius: float  # m; sphere and cylinder
    mass: float  # kg
    mode: BodyMode | str = BodyMode.DYNAMIC  # a name is parsed into the enum
    position: tuple = (0.0, 0.0, 0.0)  # m, terrain frame
    velocity: tuple = (0.0, 0.0, 0.0)  # m/s
    # kg m^2 about any axis; None: the shape's own principal moments (solid, uniform density).
    inertia: float | None = None
    restitution: float = 0.3  # sets the contact damping ratio
    friction: float | None = None  # tan(phi) against the soil; None: the material's
    # Share of the blast impulse the body receives (0: shielded, as in the paper's scene).
    blast_exposure: float = 1.0
    shape: BodyShape | str = BodyShape.SPHERE
    width: float = 0.0  # m, a cylinder's length along its axis (the body frame's y, as ROS wheels)
    size: tuple = (0.0, 0.0, 0.0)  # m, a box's edges along the body frame's x, y, z
    # A kinematic box that cuts: the soil above its lowest edge's path goes ahead of it as a pile,
    # and it meets the earthmoving equation's draught (core.cutting). A bucket always cuts.
    cutting: bool = False

    @property
    def contact_shape(self) -> BodyShape:
        """The shape the contact kernels meet (a bucket's outside is a box)."""
        return BodyShape.parse(self.shape).contact_shape

    @property
    def capacity_m3(self) -> float:
        """The soil a bucket holds (its box's volume: the struck capacity); 0 for other shapes."""
        return float(np.prod(self.size)) if self.shape == BodyShape.BUCKET else 0.0

    def __post_init__(self):
        if not self.name or "/" in self.name:
            raise ValueError(f"body name {self.name!r} must be non-empty and contain no '/'")
        for label, kind in (("mode", BodyMode), ("shape", BodyShape)):
            try:
                setattr(self, label, kind.parse(getattr(self, label)))
            except ValueError:
                raise ValueError(f"body {self.name}: {label} must be one of {kind.names()}") from None
        if self.shape == BodyShape.BUCKET:
            self.cutting = True  # a bucket cuts with its lip
        if self.contact_shape == BodyShape.BOX:
            size = np.asarray(self.size, dtype=np.float64)
            if size.shape != (3,) or not np.all(np.isfinite(size)) or not np.all(size > 0.0):
                raise ValueError(f"body {self.name}: a box needs size [x, y, z], all positive")
            self.size = tuple(float(v) for v in size)
            self.radius = float(np.linalg.norm(size)) / 2.0  # the bounding sphere
        if self.shape == BodyShape.CYLINDER and not (np.isfinite(self.width) and self.width > 0.0):
            raise ValueError(f"body {self.name}: a cylinder needs a positive width")
        for label, value in (("radius", self.radius), ("mass", self.mass)):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"body {self.name}: {label} must be positive and finite")
        if self.inertia is not None and not (np.isfinite(self.inertia) and self.inertia > 0.0):
            raise ValueError(f"body {self.name}: inertia must be positive and finite")
        if not (0.0 < self.restitution <= 1.0):
            raise ValueError(f"body {self.name}: restitution must be in (0, 1]")
        if self.friction is not None and not (np.isfinite(self.friction) and 0.0 <= self.friction <= 10.0):
            raise ValueError(f"body {self.name}: friction must be in [0, 10]")
        if not (0.0 <= self.blast_exposure <= 1.0):
            raise ValueError(f"body {self.name}: blast_exposure must be in [0, 1]")
        if self.cutting and not (self.contact_shape == BodyShape.BOX and self.mode == BodyMode.KINEMATIC):
            raise ValueError(f"body {self.name}: only a kinematic box or bucket cuts (a blade, a bucket's lip)")
        for label in ("position", "velocity"):
            value = np.asarray(getattr(self, label), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"body {self.name}: {label} must be three finite numbers")

    @property
    def dimensions(self) -> tuple[float, float, float]:
        """What the contact kernel needs: sphere (r, 0, 0), cylinder (r, half-width, 0), box
        half-edges (a bucket's too)."""
        if self.contact_shape == BodyShape.BOX:
            return (0.5 * self.size[0], 0.5 * self.size[1], 0.5 * self.size[2])
        if self.shape == BodyShape.CYLINDER:
            return (self.radius, 0.5 * self.width, 0.0)
        return (self.radius, 0.0, 0.0)

    @property
    def principal_inertia(self) -> tuple[float, float, float]:
        """Moments about the body axes, kg m^2."""
        if self.inertia is not None:
            return (self.inertia,) * 3
        m, r = self.mass, self.radius
        if self.shape == BodyShape.CYLINDER:
            side = m * (3.0 * r * r + self.width * self.width) / 12.0
            return (side, 0.5 * m * r * r, side)
        if self.contact_shape == BodyShape.BOX:
            x, y, z = self.size
            return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)
        return (0.4 * m * r * r,) * 3

    @property
    def footprint(self) -> tuple[float, float]:
        """(Bekker width b, the largest plan area it presses with), m and m^2: a cylinder's width
        (a wheel), a box's shorter plan edge (a plate or foot), a sphere's radius (Bekker's
        circular plates take b as the radius)."""
        if self.contact_shape == BodyShape.BOX:
            x, y, _ = self.size
            return min(x, y), x * y
        if self.shape == BodyShape.CYLINDER:
            return min(self.width, 2.0 * self.radius), 2.0 * self.radius * self.width
        return self.radius, math.pi * self.radius * self.radius

    @property
    def contact_damping_ratio(self) -> float:
        """Damping ratio of a penalty contact whose rebound has this restitution."""
        ln_e = np.log(self.restitution)
        return float(-ln_e / np.sqrt(np.pi ** 2 + ln_e ** 2))


@dataclass
class BodyState:
    """A body's pose and velocities (terrain frame)."""

    position: np.ndarray  # m
    velocity: np.ndarray  # m/s
    orientation: np.ndarray  # quaternion (w, x, y, z)
    angular_velocity: np.ndarray  # rad/s


@dataclass
class BodyReport:
    """Per body per step: what the terrain exerts on it (world frame) and where."""

    name: str
    position: np.ndarray
    velocity: np.ndarray
    orientation: np.ndarray  # quaternion (w, x, y, z)
    angular_velocity: np.ndarray
    force: np.ndarray  # N, mean over the step
    torque: np.ndarray  # N m about the body origin, mean over the step
    contact_point: np.ndarray  # m, force-weighted centroid of the contact patch
    sinkage: float  # m, lowest point below the static surface under the body's origin (>= 0)
    in_contact: bool
    contact_area: float = 0.0  # m^2, plan area of the soil columns pressing on the body
    blast_impulse: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N s this step
    normal_load: float = 0.0  # N, vertical (+z) part of the contact force
    wheel: WheelTerms | None = None  # cylinders only
    law: ContactLaw | None = None  # the contact law about the body's state at the step's end
    cut: CutTerms | None = None  # cutting bodies, on a step they moved


class CutTerms(NamedTuple):
    """A cutting body's step (core.cutting): the draught is in the report's force."""

    depth: float  # m, of the ground ahead of its face below its lowest edge
    surcharge: float  # Pa, the pile's weight on the failure wedge ahead
    draught: float  # N, the earthmoving equation's force against the travel
    cut_m3: float  # soil cut on the step (the pile's re-cut soil included)
    load_m3: float = 0.0  # a bucket's load after the step
    load_kg: float = 0.0


class WheelTerms(NamedTuple):
    """A cylinder's terramechanics in its own heading frame (see wheel_terms)."""

    slip_ratio: float  # (r w - v) / max(|r w|, |v|): > 0 driven, < 0 braked; |.| <= 2
    slip_angle: float  # rad, atan2(lateral, |forward|) velocity over ground: > 0 moving to its left
    drawbar_pull: float  # N, contact force along the heading
    rolling_resistance_torque: float  # N m, soil torque about the axle against the spin
    forward_speed: float  # m/s, velocity along the heading
    spin_rate: float  # rad/s, angular velocity about the axle (> 0 rolls it forward)


ROLLING_EPSILON = 1e-3  # m/s; slower than this over ground and at the rim, a wheel has no slip


def wheel_terms(orientation, velocity, angular_velocity, force, torque, radius: float) -> WheelTerms:
    """Slip and drawbar terms of a wheel whose axle is the body's y axis (as ROS wheels).

    The heading is the horizontal direction the wheel rolls to when it spins positively about its
    axle: axle x up (for an axle along +y, +x). Slip ratio (r w - v) / max(|r w|, |v|) is Wong's
    driving slip 1 - v / (r w) when the rim is faster than the ground speed and his skid
    r w / v - 1 when slower (a locked wheel -1, one spinning in place 1); beyond +-1 only when rim
    and ground move opposite ways (a wheel spun forward while it slides back)."""
    # Plain floats: this runs per wheel and step, where numpy's small-array calls cost 10x more.
    w, x, y, z = (float(c) for c in orientation)
    axle = (2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x))  # body y axis
    norm = math.hypot(axle[0], axle[1])
    if norm < 1e-9:  # axle vertical: no rolling direction
        return WheelTerms(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    hx, hy = axle[1] / norm, -axle[0] / norm  # heading: axle x up; lateral: up x heading = (-hy, hx)
    vx, vy = float(velocity[0]), float(velocity[1])
    v = vx * hx + vy * hy
    v_lat = vy * hx - vx * hy
    wx, wy, wz = (float(c) for c in angular_velocity)
    spin = wx * axle[0] + wy * axle[1] + wz * axle[2]
    rim = radius * spin
    scale = max(abs(rim), abs(v))
    slip = (rim - v) / scale if scale > ROLLING_EPSILON else 0.0
    angle = math.atan2(v_lat, abs(v)) if math.hypot(v, v_lat) > ROLLING_EPSILON else 0.0
    tx, ty, tz = (float(c) for c in torque)
    axle_torque = tx * axle[0] + ty * axle[1] + tz * axle[2]
    resistance = -axle_torque if spin >= 0.0 else axle_torque
    return WheelTerms(slip, angle, float(force[0]) * hx + float(force[1]) * hy, resistance, v, spin)
