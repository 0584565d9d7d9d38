"""Terrain material presets: the physical constants of the surface particle system.

Every quantity is SI and per area or per bond, so a preset means the same soil at any grid
resolution (docs/MODEL.md, "Materials"). A particle of a grid with spacing h carries the
tributary area A = h^2: mass = areal_density * A, support stiffness = support_modulus * A,
bearing force = bearing_capacity * A. The Lennard-Jones dissociation energy is given at a
reference spacing and scaled with r0^2, which keeps the bond stiffness k = e0*m*n/r0^2 (and so the
surface's membrane stiffness) independent of the resolution.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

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
    # Coulomb friction coefficient between bodies and this terrain.
    friction: float
    # Stress at which the ground yields under a blast, Pa (docs/MODEL.md, "Craters by material"):
    # the bearing capacity for soils; for a pavement, the base course under the broken slab.
    blast_strength: float = 3.0e4
    # Share of a crater's volume that is compacted rather than thrown out as rim and ejecta.
    compaction_fraction: float = 0.6
    # Steepest slope loose soil stands at once a crater has settled, degrees.
    angle_of_repose_deg: float = 34.0
    # Bond model: eq. 6 (Lennard-Jones potential field) or eq. 1 (linear mass-spring).
    bond_model: str = "lennard_jones"

    def __post_init__(self):
        positive = ("areal_density", "dissociation_energy", "e0_reference_spacing",
                    "support_modulus", "bearing_capacity", "blast_coupling",
                    "blast_depth_attenuation", "blast_strength")
        for name in positive:
            value = float(getattr(self, name))
            if not (value > 0.0 and value < float("inf")):
                raise ValueError(f"material {self.name}: {name} must be positive and finite, got {value}")
        for name in ("damping_ratio", "bond_damping_ratio", "friction"):
            value = float(getattr(self, name))
            if not (0.0 <= value <= 10.0):
                raise ValueError(f"material {self.name}: {name} must be in [0, 10], got {value}")
        if not (0.0 <= float(self.compaction_fraction) <= 1.0):
            raise ValueError(f"material {self.name}: compaction_fraction must be in [0, 1]")
        if not (5.0 <= float(self.angle_of_repose_deg) <= 85.0):
            raise ValueError(f"material {self.name}: angle_of_repose_deg must be in [5, 85]")
        if not (1 <= int(self.lj_m) < int(self.lj_n) <= 16):
            raise ValueError(f"material {self.name}: need 1 <= lj_m < lj_n <= 16")
        if self.bond_model not in BOND_MODELS:
            raise ValueError(f"material {self.name}: bond_model must be one of {BOND_MODELS}")

    def e0_at(self, rest_length: float) -> float:
        """Dissociation energy of a bond of the given rest length (scaled with r0^2)."""
        return self.dissociation_energy * (rest_length / self.e0_reference_spacing) ** 2

    def bond_stiffness(self) -> float:
        """k = Phi''(r0) = e0*m*n/r0^2 (N/m); resolution-independent by the r0^2 scaling."""
        return self.dissociation_energy * self.lj_m * self.lj_n / self.e0_reference_spacing ** 2

    def for_blast(self) -> "Material":
        """The ground as a blast loads it: it yields at the blast strength, and a pavement that
        the shock breaks (blast strength below its bearing capacity) keeps its elastic range:
        its support modulus and bond energy scale with the strength, so it costs no more
        substeps than a soil."""
        if self.blast_strength == self.bearing_capacity:
            return self
        weakening = min(1.0, self.blast_strength / self.bearing_capacity)
        return replace(self, bearing_capacity=self.blast_strength,
                       support_modulus=self.support_modulus * weakening,
                       dissociation_energy=self.dissociation_energy * weakening)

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


PRESETS: dict[str, Material] = {
    # Wet, soft clay: weak bearing (6 kPa), soft support; deep ruts, wide craters.
    "mud": Material(
        name="mud", areal_density=360.0, dissociation_energy=150.0, e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=5.0e6, bearing_capacity=6.0e3, damping_ratio=0.9,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=2.2,
        friction=0.4, blast_strength=_blast_strength("mud"), compaction_fraction=0.6,
        angle_of_repose_deg=25.0),
    # Medium-dense dry sand: 30 MN/m^3 subgrade modulus, 30 kPa surface bearing capacity.
    "sand": Material(
        name="sand", areal_density=320.0, dissociation_energy=300.0, e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=3.0e7, bearing_capacity=3.0e4, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=2.0,
        friction=0.6, blast_strength=_blast_strength("sand"), compaction_fraction=0.6,
        angle_of_repose_deg=34.0),
    # Tilled field soil with crop cover: softer than sand, a little cohesive.
    "wheat_field": Material(
        name="wheat_field", areal_density=300.0, dissociation_energy=220.0,
        e0_reference_spacing=1.0, lj_m=2, lj_n=4, support_modulus=1.2e7, bearing_capacity=1.5e4,
        damping_ratio=0.8, bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING,
        blast_depth_attenuation=2.0, friction=0.55, blast_strength=_blast_strength("wheat_field"),
        compaction_fraction=0.55, angle_of_repose_deg=30.0),
    # Asphalt pavement on a base course: stiff (1 GN/m^3) and strong (5 MPa); deformation by a
    # rolling body stays elastic and well under a millimetre.
    "asphalt": Material(
        name="asphalt", areal_density=240.0, dissociation_energy=2000.0, e0_reference_spacing=1.0,
        lj_m=2, lj_n=4, support_modulus=1.0e9, bearing_capacity=5.0e6, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=_REFERENCE_COUPLING, blast_depth_attenuation=1.6,
        friction=0.8, blast_strength=_blast_strength("asphalt"), compaction_fraction=0.7,
        angle_of_repose_deg=40.0),
    # The paper's §4 scene: its 1 kg particles and e0 = 300 J at the scene's 8 m spacing; the
    # support and bearing constants (which the paper lacks) scaled to such light particles, and a
    # coupling for which 5000 t open eq. 10's 122 m crater (docs/MODEL.md, "The paper's scene").
    "paper": Material(
        name="paper", areal_density=1.0 / 64.0, dissociation_energy=300.0, e0_reference_spacing=8.0,
        lj_m=2, lj_n=4, support_modulus=14.0, bearing_capacity=5.0, damping_ratio=0.7,
        bond_damping_ratio=0.3, blast_coupling=2.3e-7, blast_depth_attenuation=2.0, friction=0.5,
        blast_strength=5.0, compaction_fraction=0.6, angle_of_repose_deg=34.0),
}


def material_preset(name: str, **overrides) -> Material:
    if name not in PRESETS:
        raise ValueError(f"unknown material {name!r}; presets: {sorted(PRESETS)}")
    return PRESETS[name].with_overrides(**overrides) if overrides else PRESETS[name]
