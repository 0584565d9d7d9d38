"""Rigid spheres that touch the terrain, and what the terrain reports back for each."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BODY_MODES = ("kinematic", "dynamic")


@dataclass
class SphereBody:
    name: str
    radius: float  # m
    mass: float  # kg
    mode: str = "dynamic"
    position: tuple = (0.0, 0.0, 0.0)  # m, terrain frame
    velocity: tuple = (0.0, 0.0, 0.0)  # m/s
    inertia: float | None = None  # kg m^2 about any axis; None: solid sphere, 2/5 m r^2
    restitution: float = 0.3  # sets the contact damping ratio
    friction: float | None = None  # None: the material's
    # Share of the blast impulse the body receives (0: shielded, as in the paper's scene).
    blast_exposure: float = 1.0

    def __post_init__(self):
        if not self.name or "/" in self.name:
            raise ValueError(f"body name {self.name!r} must be non-empty and contain no '/'")
        if self.mode not in BODY_MODES:
            raise ValueError(f"body {self.name}: mode must be one of {BODY_MODES}")
        for label, value in (("radius", self.radius), ("mass", self.mass)):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"body {self.name}: {label} must be positive and finite")
        if self.inertia is None:
            self.inertia = 0.4 * self.mass * self.radius ** 2
        if not (np.isfinite(self.inertia) and self.inertia > 0.0):
            raise ValueError(f"body {self.name}: inertia must be positive and finite")
        if not (0.0 < self.restitution <= 1.0):
            raise ValueError(f"body {self.name}: restitution must be in (0, 1]")
        if not (0.0 <= self.blast_exposure <= 1.0):
            raise ValueError(f"body {self.name}: blast_exposure must be in [0, 1]")
        for label in ("position", "velocity"):
            value = np.asarray(getattr(self, label), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"body {self.name}: {label} must be three finite numbers")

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
    sinkage: float  # m, lowest point below the undisturbed local surface (>= 0)
    in_contact: bool
    blast_impulse: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N s this step


MIN_QUATERNION_NORM = 1e-6  # shorter than this, a quaternion is taken for an unset (zero) one


def unit_quaternion(q) -> np.ndarray:
    """q (w, x, y, z) scaled to unit length; ValueError when it is not finite or about zero.

    The norm is taken of q / max|q_i|, so components near 1e308 do not overflow it to inf (which
    would normalise to the zero quaternion) and denormals do not underflow it to 0."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError("orientation must be four finite numbers (w, x, y, z)")
    scale = float(np.max(np.abs(q)))
    if scale == 0.0:
        raise ValueError("orientation is the zero quaternion")
    unit = q / scale
    length = float(np.linalg.norm(unit))  # in [1, 2]
    if scale * length < MIN_QUATERNION_NORM:  # the product may be inf: that is long enough
        raise ValueError(f"orientation quaternion has length {scale * length:.3g}, about zero")
    return unit / length
