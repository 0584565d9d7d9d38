"""Terrain material presets: the physical constants of the surface particle system.

Every quantity is SI and per area or per bond, so a preset means the same soil at any grid
resolution (docs/MODEL.md, "Materials"). A particle of a grid with spacing h carries the
tributary area A = h^2: mass = areal_density * A, support stiffness = support_modulus * A,
bearing force = bearing_capacity * A. The Lennard-Jones dissociation energy is given at a
reference spacing and scaled with r0^2, which keeps the bond stiffness k = e0*m*n/r0^2 (and so the
surface's membrane stiffness) independent of the resolution.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

BOND_MODELS = ("lennard_jones", "mass_spring")


@dataclass(frozen=True)
class Material:
    name: str
    # Mass of the mobile surface layer per area, kg/m^2 (layer thickness * bulk density).
    areal_density: float
    # Eq. 6: dissociation energy e0 (J) of one bond at rest length e0_reference_spacing (m).
    dissociation_energy: float
    e0_reference_spacing: float
    # Eq. 6 exponents: attractive m, repulsive n (integers, m < n).
    lj_m: int
    lj_n: int
    # Elastic support of the soil below a particle (Winkler modulus of subgrade reaction), N/m^3.
    support_modulus: float
    # Pressure at which that support yields plastically (bearing capacity), Pa. Load beyond it
    # moves the particle's rest height down for good: ruts and craters are permanent.
    bearing_capacity: float
    # Damping ratio of the support oscillation, used to set the global damping gamma (eq. 3).
    damping_ratio: float
    # Damping ratio of a bond, used to set the viscous damping k_d between neighbours (eq. 2).
    bond_damping_ratio: float
    # Fraction of a charge's energy that works on the ground (blast coupling), dimensionless.
    blast_coupling: float
    # Ratio of the blast's horizontal to vertical reach in the ground (crater width / 2 depth).
    blast_depth_attenuation: float
    # Mohr-Coulomb shear strength of the soil, tau = c + sigma tan(phi) (Janosi-Hanamoto:
    # reached as the shear displacement j grows, tau (1 - exp(-j / K))).
    cohesion_pa: float
    friction_angle_deg: float
    shear_modulus_k_m: float  # K, m; 0: the full strength at once (Coulomb friction)
    # Stress at which the ground yields under a blast, Pa (docs/MODEL.md, "Craters by material"):
    # the bearing capacity for soils; for a pavement, the base course under the broken slab.
    blast_strength: float = 3.0e4
    # Share of a crater's volume that is compacted rather than thrown out as rim and ejecta.
    compaction_fraction: float = 0.6
    # Steepest slope loose soil stands at once a crater has settled, degrees.
    angle_of_repose_deg: float = 34.0
    # Bond model: eq. 6 (Lennard-Jones potential field) or eq. 1 (linear mass-spring).
    bond_model: str = "lennard_jones"
    # Bekker pressure-sinkage law under a body of width b, p = (k_c / b + k_phi) z^n: the yield
    # pressure of a loaded column grows with its sinkage z below the undisturbed surface. Both
    # moduli 0: no hardening, the column yields at bearing_capacity (a pavement).
    bekker_kc: float = 0.0  # N/m^(n+1)
    bekker_kphi: float = 0.0  # N/m^(n+2)
    bekker_n: float = 1.0
    # Eq. 6's dissociation energy of the bonds under a blast (J, at e0_reference_spacing); 0: the
    # same as under bodies. Soils have weaker bonds under bodies: Bekker's k_c / b term is the
    # edge effect of a loaded patch already, which a stiff membrane would add a second time.
    blast_dissociation_energy: float = 0.0
    # Bulk density of the soil a blade cuts, kg/m^3 (the earthmoving equation's unit weight over g):
    # typical figures for dry sand (1600), a tilled sandy loam (1500), wet clay (1800), asphalt (2300).
    bulk_density: float = 1600.0

    def __post_init__(self):
        positive = ("areal_density", "dissociation_energy", "e0_reference_spacing",
                    "support_modulus", "bearing_capacity", "blast_coupling",
                    "blast_depth_attenuation", "blast_strength", "bulk_density")
        for name in positive:
            value = float(getattr(self, name))
            if not (value > 0.0 and value < float("inf")):
                raise ValueError(f"material {self.name}: {name} must be positive and finite, got {value}")
        for name in ("damping_ratio", "bond_damping_ratio"):
            value = float(getattr(self, name))
            if not (0.0 <= value <= 10.0):
                raise ValueError(f"material {self.name}: {name} must be in [0, 10], got {value}")
        for name, hi in (("cohesion_pa", 1e8), ("shear_modulus_k_m", 1.0), ("bekker_kc", 1e9), ("bekker_kphi", 1e11),
                         ("blast_dissociation_energy", 1e12)):
            value = float(getattr(self, name))
            if not (0.0 <= value <= hi):
                raise ValueError(f"material {self.name}: {name} must be in [0, {hi:g}], got {value}")
        if not (0.0 <= float(self.friction_angle_deg) < 85.0):
            raise ValueError(f"material {self.name}: friction_angle_deg must be in [0, 85)")
        if not (0.05 <= float(self.bekker_n) <= 3.0):
            raise ValueError(f"material {self.name}: bekker_n must be in [0.05, 3]")
        if not (0.0 <= float(self.compaction_fraction) <= 1.0):
            raise ValueError(f"material {self.name}: compaction_fraction must be in [0, 1]")
        if not (5.0 <= float(self.angle_of_repose_deg) <= 85.0):
            raise ValueError(f"material {self.name}: angle_of_repose_deg must be in [5, 85]")
        if not (1 <= int(self.lj_m) < int(self.lj_n) <= 16):
            raise ValueError(f"material {self.name}: need 1 <= lj_m < lj_n <= 16")
        if self.bond_model not in BOND_MODELS:
            raise ValueError(f"material {self.name}: bond_model must be one of {BOND_MODELS}")

    @property
    def friction(self) -> float:
        """tan(phi): the soil's friction coefficient against a body."""
        return math.tan(math.radians(self.friction_angle_deg))

    @property
    def hardens(self) -> bool:
        return self.bekker_kc > 0.0 or self.bekker_kphi > 0.0

    def bekker_modulus(self, width: float) -> float:
        """k_c / b + k_phi for a body whose contact patch is `width` wide, N/m^(n+2)."""
        return self.bekker_kc / width + self.bekker_kphi

    def e0_at(self, rest_length: float) -> float:
        """Dissociation energy of a bond of the given rest length (scaled with r0^2)."""
        return self.dissociation_energy * (rest_length / self.e0_reference_spacing) ** 2

    def bond_stiffness(self) -> float:
        """k = Phi''(r0) = e0*m*n/r0^2 (N/m); resolution-independent by the r0^2 scaling."""
        return self.dissociation_energy * self.lj_m * self.lj_n / self.e0_reference_spacing ** 2

    def for_blast(self) -> "Material":
        """The ground as a blast loads it: it yields at the blast strength, its bonds have the
        blast's dissociation energy, and a pavement that the shock breaks (blast strength below
        its bearing capacity) keeps its elastic range: its support modulus and bond energy scale
        with the strength, so it costs no more substeps than a soil."""
        e0 = self.blast_dissociation_energy or self.dissociation_energy
        if self.blast_strength == self.bearing_capacity and e0 == self.dissociation_energy:
            return self
        weakening = min(1.0, self.blast_strength / self.bearing_capacity)
        return replace(self, bearing_capacity=self.blast_strength,
                       support_modulus=self.support_modulus * weakening,
                       dissociation_energy=e0 * weakening)

    def with_overrides(self, **overrides) -> "Material":
        known = {f.name for f in fields(self)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(f"unknown material constants: {sorted(unknown)}")
        return replace(self, **overrides)

    def as_dict(self) -> dict:
        return asdict(self)


# Sand is the reference soil: its blast coupling is chosen so that a 1 t surface burst opens the
# crater of eq. 10 (W = 7.13232 m); the other materials keep that coupling and differ in blast
# strength, so that their crater radii stand to sand's as the surface-burst cratering tables'
# coefficients do (TM 5-855-1, m/kg^(1/3)): the radius goes as strength^(-1/3).
_REFERENCE_COUPLING = 1.362e-3  # = 4/3 pi (W_1t / 2)^3 * 30 kPa / 4.184 GJ
_SAND_STRENGTH = 3.0e4
CRATER_RADIUS_COEFFICIENTS = {  # TM 5-855-1 surface bursts, m/kg^(1/3)
    "sand": 0.30,  # dry sand
    "wheat_field": 0.39,  # sandy clay (tilled loam)
    "mud": 0.46,  # wet clay
    "asphalt": 0.15,  # concrete and pavement
}


def _blast_strength(material: str) -> float:
    return _SAND_STRENGTH * (CRATER_RADIUS_COEFFICIENTS["sand"] / CRATER_RADIUS_COEFFICIENTS[material]) ** 3


def _angle(friction_coefficient: float) -> float:
    return math.degrees(math.atan(friction_coefficient))


# Bekker and Mohr-Coulomb constants measured by bevameter and shear-ring tests, as tabulated by
# Wong (Theory of Ground Vehicles, 4th ed., Table 2.3; Land Locomotion Laboratory and Hanamoto
# data). Wong gives no shear deformation modulus for these soils; K = 2 cm is in the range he
# reports for sands and loams (1 to 2.5 cm).
_WONG: dict[str, dict[str, Any]] = {
    "dry_sand": dict(bekker_n=1.1, bekker_kc=0.99e3, bekker_kphi=1528.43e3, cohesion_pa=1.04e3,
                     friction_angle_deg=28.0, shear_modulus_k_m=0.02),
    "sandy_loam_15": dict(bekker_n=0.7, bekker_kc=5.27e3, bekker_kphi=1515.04e3, cohesion_pa=1.72e3,
                          friction_angle_deg=29.0, shear_modulus_k_m=0.02),  # 15 % moisture
    "sandy_loam_32": dict(bekker_n=0.5, bekker_kc=0.77e3, bekker_kphi=51.91e3, cohesion_pa=5.17e3,
                          friction_angle_deg=11.0, shear_modulus_k_m=0.02),  # 32 % moisture
}


PRESETS: dict[str, Material] = {
    # Wet, soft clay: weak bearing (6 kPa), soft support; deep ruts, wide craters. Under bodies
    # it hardens as the softest soil of Wong's table does (sandy loam at 32 % moisture).
    "mud": Material(
        name="mud", areal_density=360.0, dissociation_energy=150.0, e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=5.0e6, bearing_capacity=6.0e3, damping_ratio=0.9,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=2.2,
        blast_strength=_blast_strength("mud"), compaction_fraction=0.6, angle_of_repose_deg=25.0,
        bulk_density=1800.0, **_WONG["sandy_loam_32"]),
    # Medium-dense dry sand: 30 MN/m^3 subgrade modulus, 30 kPa surface bearing capacity; under
    # bodies Wong's dry sand (LLL). The subgrade modulus is the unloading modulus too: Wong's
    # k_u = A_u z_u for sand (A_u = 503 MN/m^4) is 30 MN/m^3 at z_u = 6 cm.
    "sand": Material(
        name="sand", areal_density=320.0, dissociation_energy=30.0, blast_dissociation_energy=300.0,
        e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=3.0e7, bearing_capacity=3.0e4, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=2.0,
        blast_strength=_blast_strength("sand"), compaction_fraction=0.6, angle_of_repose_deg=34.0,
        bulk_density=1600.0, **_WONG["dry_sand"]),
    # Tilled field soil with crop cover: softer than sand, a little cohesive; under bodies Wong's
    # sandy loam at 15 % moisture (LLL).
    "wheat_field": Material(
        name="wheat_field", areal_density=300.0, dissociation_energy=22.0, blast_dissociation_energy=220.0,
        e0_reference_spacing=1.0, lj_m=2, lj_n=4, support_modulus=1.2e7, bearing_capacity=1.5e4,
        damping_ratio=0.8, bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING,
        blast_depth_attenuation=2.0, blast_strength=_blast_strength("wheat_field"),
        compaction_fraction=0.55, angle_of_repose_deg=30.0, bulk_density=1500.0, **_WONG["sandy_loam_15"]),
    # Asphalt pavement on a base course: stiff (1 GN/m^3) and strong (5 MPa); deformation by a
    # rolling body stays elastic and well under a millimetre.
    "asphalt": Material(
        name="asphalt", areal_density=240.0, dissociation_energy=2000.0, e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=1.0e9, bearing_capacity=5.0e6, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=1.6,
        blast_strength=_blast_strength("asphalt"), compaction_fraction=0.7, angle_of_repose_deg=40.0,
        bulk_density=2300.0,
        # Rubber on asphalt: Coulomb friction 0.8 at once, no cohesion; a pavement does not harden.
        cohesion_pa=0.0, friction_angle_deg=_angle(0.8), shear_modulus_k_m=0.0),
    # The paper's §4 scene: its 1 kg particles and e0 = 300 J at the scene's 8 m spacing; the
    # support and bearing constants (which the paper lacks) scaled to such light particles, and a
    # coupling for which 5000 t open eq. 10's 122 m crater (docs/MODEL.md, "The paper's scene").
    "paper": Material(
        name="paper", areal_density=1.0 / 64.0, dissociation_energy=300.0, e0_reference_spacing=8.0,
        lj_m=2, lj_n=4, support_modulus=14.0, bearing_capacity=5.0, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=2.3e-7, blast_depth_attenuation=2.0,
        blast_strength=5.0, compaction_fraction=0.6, angle_of_repose_deg=34.0,
        cohesion_pa=0.0, friction_angle_deg=_angle(0.5), shear_modulus_k_m=0.0),
}


def material_preset(name: str, **overrides) -> Material:
    if name not in PRESETS:
        raise ValueError(f"unknown material {name!r}; presets: {sorted(PRESETS)}")
    return PRESETS[name].with_overrides(**overrides) if overrides else PRESETS[name]


def rigid_wheel_sinkage_closed_form(material: str | Material, load: float, diameter: float, width: float,
                                    at_rest: bool = False) -> float:
    """Bekker's sinkage of a rolling rigid wheel, z0 = (3 W / ((3 - n)(k_c + b k_phi) sqrt D))^(2/(2n+1)),
    from the pressure on the front half of its contact (the rear unloads). At rest both halves
    bear it, which halves W in the formula. Metres, below the undisturbed surface; `material`
    is a preset's name or a Material."""
    m = material_preset(material) if isinstance(material, str) else material
    n = m.bekker_n
    stiffness = (3.0 - n) * (m.bekker_kc + width * m.bekker_kphi) * math.sqrt(diameter)
    bearing = load / 2.0 if at_rest else load
    return (3.0 * bearing / stiffness) ** (2.0 / (2.0 * n + 1.0))
