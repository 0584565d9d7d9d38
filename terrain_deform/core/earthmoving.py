"""The soil's resistance to a cutting blade: the fundamental earthmoving equation with McKyes'
factors (McKyes, Soil Cutting and Tillage, 1985; the form is Reece's, 1964).

A flat blade of width w cuts to depth d at rake angle alpha (between its face and the
horizontal, 90 degrees upright). The soil ahead fails as a wedge on a plane from the blade's tip
at angle beta to the horizontal; the blade pushes it at delta to the face's normal (soil-blade
friction), the soil below holds it at phi to the plane's normal (internal friction). Equilibrium
of the wedge's weight, a surcharge q on its top, cohesion c along the plane and adhesion c_a
along the face gives the blade's force per width

    P / w = gamma d^2 N_gamma + c d N_c + q d N_q + c_a d N_a        gamma = rho g

    N_gamma = (cot alpha + cot beta) / (2 D)        N_c = (1 + cot beta cot(beta + phi)) / D
    N_q = (cot alpha + cot beta) / D                 N_a = (1 - cot alpha cot(beta + phi)) / D
    D = cos(alpha + delta) + sin(alpha + delta) cot(beta + phi)

at angle alpha + delta from the vertical: horizontal P sin(alpha + delta), vertical
P cos(alpha + delta), up on the soil where positive (a raked blade lifts its wedge, which presses
the blade down; an upright rough blade drags its wedge down as the wedge rises along it). The soil fails on
the plane that resists least: beta minimises P. For a smooth upright blade the wedge is
Rankine's passive wedge (beta = 45 - phi/2, N_gamma = K_p / 2, N_c = 2 sqrt(K_p), N_q = K_p,
K_p = tan^2(45 + phi/2)).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .model import GRAVITY

_COARSE_ANGLES = np.radians(np.linspace(0.25, 89.75, 359))  # beta, searched every 0.25 deg, then
_FINE_OFFSETS = np.radians(np.linspace(-0.25, 0.25, 101))  # every 0.005 deg about the coarse least


class EarthmovingFactors(NamedTuple):
    n_gamma: float
    n_c: float
    n_q: float
    n_a: float


class BladeForce(NamedTuple):
    total: float  # N, P: the blade's push on the soil
    horizontal: float  # N, along the travel: the draught
    vertical: float  # N, P cos(alpha + delta): up on the soil where positive
    failure_angle_deg: float  # beta of the plane that resists least
    factors: EarthmovingFactors


def earthmoving_factors(friction_angle_deg: float, blade_friction_angle_deg: float, rake_angle_deg: float,
                        failure_angle_deg: float) -> EarthmovingFactors:
    """McKyes' N-factors for one failure plane (angles in degrees)."""
    n = _factors(math.radians(friction_angle_deg), math.radians(blade_friction_angle_deg),
                 math.radians(rake_angle_deg), np.array([math.radians(failure_angle_deg)]))
    return EarthmovingFactors(*(float(f[0]) for f in n))


def blade_force(width: float, depth: float, density: float, cohesion: float, friction_angle_deg: float,
                blade_friction_angle_deg: float | None = None, rake_angle_deg: float = 90.0, surcharge: float = 0.0,
                adhesion: float = 0.0, gravity: float = GRAVITY) -> BladeForce:
    """The earthmoving equation's force on a blade (SI units, angles in degrees): width and depth
    m, density kg/m^3, cohesion, surcharge and adhesion Pa. The soil-blade friction angle is two
    thirds of the soil's where not given, the usual figure for steel on soil."""
    if not (width > 0.0 and depth > 0.0 and density > 0.0 and cohesion >= 0.0 and surcharge >= 0.0
            and adhesion >= 0.0 and 0.0 < friction_angle_deg < 90.0 and 0.0 < rake_angle_deg < 180.0):
        raise ValueError("blade_force: a positive width, depth and density, non-negative cohesion, surcharge "
                         "and adhesion, a friction angle in (0, 90) and a rake angle in (0, 180) degrees")
    phi = math.radians(friction_angle_deg)
    delta = math.radians(2.0 * friction_angle_deg / 3.0 if blade_friction_angle_deg is None
                         else blade_friction_angle_deg)
    alpha = math.radians(rake_angle_deg)
    unit_weight = density * gravity

    def least(betas):
        betas = betas[(betas > 0.0) & (betas + phi < math.pi)]
        n_gamma, n_c, n_q, n_a = _factors(phi, delta, alpha, betas)
        per_width = unit_weight * depth * depth * n_gamma + depth * (cohesion * n_c + surcharge * n_q + adhesion * n_a)
        # Only wedges the blade must push (every factor positive) are failure mechanisms.
        per_width = np.where((n_gamma > 0.0) & (n_c > 0.0) & (n_q > 0.0), per_width, np.inf)
        k = int(np.argmin(per_width))
        return per_width[k], betas[k], (n_gamma[k], n_c[k], n_q[k], n_a[k])

    coarse, beta, _ = least(_COARSE_ANGLES)
    if not np.isfinite(coarse):
        raise ValueError("blade_force: no failure wedge for these angles")
    per_width, beta, factors = least(beta + _FINE_OFFSETS)
    total = float(width * per_width)
    return BladeForce(total, total * math.sin(alpha + delta), total * math.cos(alpha + delta),
                      math.degrees(float(beta)), EarthmovingFactors(*(float(f) for f in factors)))


def _factors(phi: float, delta: float, alpha: float, beta: np.ndarray):
    cot_alpha = math.cos(alpha) / math.sin(alpha)
    cot_beta = 1.0 / np.tan(beta)
    cot_plane = 1.0 / np.tan(beta + phi)
    denominator = math.cos(alpha + delta) + math.sin(alpha + delta) * cot_plane
    return ((cot_alpha + cot_beta) / (2.0 * denominator), (1.0 + cot_beta * cot_plane) / denominator,
            (cot_alpha + cot_beta) / denominator, (1.0 - cot_alpha * cot_plane) / denominator)
