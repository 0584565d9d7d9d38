"""The explosion pressure model, eq. 7-14 of the paper, made dimensionally consistent.

Eq. 7-12 are used as written. Eq. 13 divides a pressure by a volume; the repair used here
(docs/MODEL.md, "Explosions") reads it as volume dilution of the epicentre pressure:

    P(x) = P_total * V_N / (4/3 pi x^3)  for x >= R_N,    P(x) = P_total inside R_N,

where V_N = 4/3 pi R_N^3 is the epicentre volume, the sphere in which the coupled blast energy
eta * E_N sits at the pressure P_total: V_N = eta * E_N / P_total. Eq. 14 then gives the force on a
particle as that pressure times the particle's share of the crater area, pi W^2 / (4 C), which for
particles tiling the ground is their tributary area A_i.

The radius at which P(x) falls to the soil's bearing capacity sigma,
    x_c = (3 eta E_N / (4 pi sigma))^(1/3),
grows exactly as N^(1/3), the cube-root scaling of eq. 10.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .materials import Material

# A milligram of TNT: smaller charges are below the model's range (a denormal mass makes eq. 12's
# pressure 0 and eq. 13's epicentre radius a division by zero).
MIN_TNT_MASS_KG = 1e-6

REFERENCE_PRESSURE_PA = 2.0e-5  # eq. 8: 0 dB (threshold of hearing)
ATMOSPHERIC_PRESSURE_PA = 101325.0  # eq. 11
SHOCK_PRESSURE_1T_DB = 210.6  # eq. 9: starting shock pressure of 1 t TNT
CRATER_WIDTH_1T_M = 7.13232  # eq. 10: crater width of 1 t TNT (23.4 ft)
BLAST_WAVE_THRESHOLD_DB = 207.46  # the paper: above this the blast wave dominates
TNT_ENERGY_J_PER_TON = 4.184e9
SPEED_OF_SOUND_M_S = 343.0


def pressure(force_n: float, area_m2: float) -> float:
    """Eq. 7: P = F / S."""
    return force_n / area_m2


def pressure_to_db(pressure_pa):
    """Eq. 8: P_dB = 20 log10(P / 2e-5 Pa)."""
    return 20.0 * np.log10(np.asarray(pressure_pa, dtype=np.float64) / REFERENCE_PRESSURE_PA)


def db_to_pressure(pressure_db):
    """Inverse of eq. 8, Pa."""
    return REFERENCE_PRESSURE_PA * 10.0 ** (np.asarray(pressure_db, dtype=np.float64) / 20.0)


def shock_pressure_db(tons):
    """Eq. 9: starting shock pressure of N tons of TNT, dB."""
    return SHOCK_PRESSURE_1T_DB + 6.67 * np.log10(tons)


def crater_width(tons):
    """Eq. 10: crater width W = W_1t * N^(1/3), metres."""
    return CRATER_WIDTH_1T_M * np.cbrt(tons)


def blast_wave_pressure(shock_pa):
    """Eq. 11: P_Q = 2.5 Ps^2 / (7 P_atm + Ps), Pa (Rankine-Hugoniot dynamic pressure)."""
    shock_pa = np.asarray(shock_pa, dtype=np.float64)
    return 2.5 * shock_pa * shock_pa / (7.0 * ATMOSPHERIC_PRESSURE_PA + shock_pa)


def total_pressure(tons):
    """Eq. 12: P_total = Ps + P_Q at the epicentre, Pa."""
    shock = db_to_pressure(shock_pressure_db(tons))
    return shock + blast_wave_pressure(shock)


def pressure_at_distance(total_pa, distance_m, epicentre_radius_m):
    """Eq. 13 (repaired): the epicentre pressure diluted over the sphere of radius x, Pa."""
    x = np.maximum(np.asarray(distance_m, dtype=np.float64), epicentre_radius_m)
    ratio = epicentre_radius_m / x
    return total_pa * ratio * ratio * ratio


def particle_force(total_pa, distance_m, epicentre_radius_m, width_m, particle_count):
    """Eq. 14 (repaired): P(x) times the particle's share pi W^2 / (4 C) of the crater area, N."""
    share = math.pi * width_m * width_m / (4.0 * particle_count)
    return pressure_at_distance(total_pa, distance_m, epicentre_radius_m) * share


@dataclass(frozen=True)
class Blast:
    """One charge against one material: the pressure field and what it predicts."""

    tnt_mass_kg: float
    material: Material

    @property
    def tons(self) -> float:
        return self.tnt_mass_kg / 1000.0

    @property
    def energy_j(self) -> float:
        return self.tons * TNT_ENERGY_J_PER_TON

    @property
    def total_pressure_pa(self) -> float:
        return float(total_pressure(self.tons))

    @property
    def epicentre_radius_m(self) -> float:
        """R_N: radius of the sphere holding the coupled energy at P_total."""
        coupled = self.material.blast_coupling * self.energy_j
        return (3.0 * coupled / (4.0 * math.pi * self.total_pressure_pa)) ** (1.0 / 3.0)

    @property
    def yield_radius_m(self) -> float:
        """x_c: where the ground pressure has fallen to the material's blast strength. The
        ground field continues eq. 13's 1/x^3 law inside R_N (a contact burst's ground shock
        exceeds the epicentre pressure), so every charge craters every material."""
        sigma = self.material.blast_strength
        coupled = self.material.blast_coupling * self.energy_j
        return (3.0 * coupled / (4.0 * math.pi * sigma)) ** (1.0 / 3.0)

    def pressure_at(self, distance_m):
        return pressure_at_distance(self.total_pressure_pa, distance_m, self.epicentre_radius_m)

    def predicted_crater(self, height_above_ground_m: float = 0.0) -> tuple[float, float]:
        """Quasi-static apparent crater (width at original ground level, depth), metres.

        A ground point at horizontal distance rho and depth d below the charge yields while
        P(sqrt(rho^2 + (kappa d)^2)) exceeds the bearing capacity, so the settled crater is the
        spheroid rho^2 + kappa^2 d^2 = x_c^2 cut by the ground at the charge's height h.
        """
        x_c = self.yield_radius_m
        kappa = self.material.blast_depth_attenuation
        h = max(height_above_ground_m, 0.0)
        if x_c <= kappa * h:
            return 0.0, 0.0
        width = 2.0 * math.sqrt(x_c * x_c - (kappa * h) ** 2)
        depth = x_c / kappa - h
        return width, depth

    @property
    def response_rate(self) -> float:
        """omega_b (rad/s): rate of the soil's approach to the yield surface under the blast.

        Linearising the net load (P - sigma) A around x_c gives a spring of stiffness
        3 sigma A kappa / x_c on a particle of mass rho_A A.
        """
        x_c = max(self.yield_radius_m, 1e-6)
        m = self.material
        return math.sqrt(3.0 * m.blast_strength * m.blast_depth_attenuation / (m.areal_density * x_c))

    @property
    def duration_s(self) -> float:
        """How long the pressure field acts: twenty response times, so the crater converges."""
        return 20.0 / self.response_rate

    @property
    def air_epicentre_radius_m(self) -> float:
        """Like R_N, for the air blast, which carries the whole charge energy."""
        return (3.0 * self.energy_j / (4.0 * math.pi * self.total_pressure_pa)) ** (1.0 / 3.0)

    def air_pressure_at(self, distance_m):
        return pressure_at_distance(self.total_pressure_pa, distance_m, self.air_epicentre_radius_m)

    def body_impulse(self, distance_m: float, body_radius_m: float) -> float:
        """Impulse on a sphere (N s): the air-blast pressure on its cross-section while the
        shock crosses it (diffraction loading)."""
        transit = 2.0 * body_radius_m / SPEED_OF_SOUND_M_S
        return float(self.air_pressure_at(distance_m)) * math.pi * body_radius_m ** 2 * transit


@dataclass(eq=False)  # one charge is itself only: its position is an array
class Charge:
    """A charge from its acceptance to the end of its pressure field: queued, then detonated
    (its field acts until ends_at, on a blast patch), then settled."""

    position: np.ndarray  # (3,) m, terrain frame
    blast: Blast
    # m, the quasi-static crater (Blast.predicted_crater) against the ground it went off over.
    predicted_width: float = 0.0
    predicted_depth: float = 0.0
    ends_at: float = math.inf  # simulated time its field stops acting (set when it goes off)

    @property
    def tnt_mass_kg(self) -> float:
        return self.blast.tnt_mass_kg

    @property
    def radius(self) -> float:
        """m, the predicted apparent crater's radius (where the ejecta blanket starts)."""
        return 0.5 * self.predicted_width

    def acting(self, time: float) -> bool:
        return self.ends_at > time
