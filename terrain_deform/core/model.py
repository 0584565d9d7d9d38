"""The constants a simulator integrates with: built once from the grid and the material, frozen.

`Model` is a NamedTuple, so the compiled kernels take it as one argument (as warp.sim's Model or
MuJoCo's mjModel are handed to their kernels); everything that changes in time is in state.py.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .grid import GridGeometry
from .materials import Material

GRAVITY = 9.81
CONTACT_STIFFNESS_RATIO = 4.0  # body contact modulus / support modulus
# A blast's ground load is capped at this multiple of the bearing capacity: stress beyond the
# soil's strength goes into ejecta, which a surface model does not carry. The cap leaves the
# yield surface (where the load equals the bearing capacity) and so the crater unchanged.
BLAST_LOAD_CAP = 2.0
FRICTION_SLIP_SPEED = 0.05  # m/s, regularisation of Coulomb friction at zero slip

BOND_LENNARD_JONES = 0
BOND_MASS_SPRING = 1


class Model(NamedTuple):
    gravity: float  # m/s^2
    particle_mass: float  # kg
    area: float  # m^2, plan area of one particle's column
    support_k: float  # N/m, elastic stiffness of a column
    yield_force: float  # N, bearing force of a column (its own weight included)
    gamma: float  # N s/m, global damping (eq. 3)
    bond_damping: float  # N s/m, viscous damping between neighbours (eq. 2)
    e0_scale: float  # N/m, eq. 6's e0 over r0^2: a resolution-independent bond stiffness
    lj_m: int
    lj_n: int
    bond_model: int  # BOND_LENNARD_JONES or BOND_MASS_SPRING
    contact_modulus: float  # Pa/m, penalty stiffness of body contact per plan area
    blast_depth_attenuation: float  # kappa of the repaired eq. 13
    blast_load_cap: float  # Pa
    friction_slip_speed: float  # m/s
    resolution: float  # m
    bekker_n: float  # exponent of the pressure-sinkage law
    cohesion: float  # Pa, c of the soil's shear strength
    shear_modulus_k: float  # m, Janosi's K; 0: the full strength at once


def build_model(geometry: GridGeometry, material: Material, particle_mass: float | None = None) -> Model:
    res = geometry.resolution
    area = res * res
    mass = float(particle_mass) if particle_mass else material.areal_density * area
    if not (math.isfinite(mass) and mass > 0.0):
        raise ValueError("particle mass must be positive")
    support_k = material.support_modulus * area
    k_bond = material.bond_stiffness()
    return Model(
        gravity=GRAVITY,
        particle_mass=mass,
        area=area,
        support_k=support_k,
        # The bearing capacity is what the soil carries beyond the layer's own weight.
        yield_force=material.bearing_capacity * area + mass * GRAVITY,
        gamma=2.0 * material.damping_ratio * math.sqrt(support_k * mass),
        bond_damping=2.0 * material.bond_damping_ratio * math.sqrt(k_bond * mass),
        e0_scale=material.dissociation_energy / material.e0_reference_spacing ** 2,
        lj_m=int(material.lj_m),
        lj_n=int(material.lj_n),
        bond_model=BOND_MASS_SPRING if material.bond_model == "mass_spring" else BOND_LENNARD_JONES,
        contact_modulus=CONTACT_STIFFNESS_RATIO * material.support_modulus,
        blast_depth_attenuation=float(material.blast_depth_attenuation),
        blast_load_cap=BLAST_LOAD_CAP * material.bearing_capacity,
        friction_slip_speed=FRICTION_SLIP_SPEED,
        resolution=res,
        bekker_n=float(material.bekker_n),
        cohesion=float(material.cohesion_pa),
        shear_modulus_k=float(material.shear_modulus_k_m),
    )
