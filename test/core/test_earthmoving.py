"""The earthmoving equation (core.earthmoving) against closed forms and hand-computed figures:
Rankine's passive wedge for a smooth upright blade, the wedge's equilibrium for a rough one, and
how the force goes with depth, surcharge and rake."""
import math

import numpy as np
import pytest

from terrain_deform.core.earthmoving import blade_force, earthmoving_factors

PHI = 28.0  # the sand preset's friction angle, deg
COHESION = 1.04e3  # Pa, the sand preset's


@pytest.mark.parametrize("phi", [20.0, 28.0, 35.0])
def test_a_smooth_upright_blade_meets_rankines_passive_wedge(phi):
    """delta = 0, alpha = 90: the plane of least resistance at 45 - phi/2 from the horizontal and
    N_gamma = K_p / 2, N_c = 2 sqrt(K_p), N_q = K_p, K_p = tan^2(45 + phi/2)."""
    k_p = math.tan(math.radians(45.0 + phi / 2.0)) ** 2
    force = blade_force(1.0, 0.2, 1600.0, 0.0, phi, blade_friction_angle_deg=0.0)
    assert force.failure_angle_deg == pytest.approx(45.0 - phi / 2.0, abs=0.01)
    assert force.factors.n_gamma == pytest.approx(k_p / 2.0, rel=1e-6)
    assert force.factors.n_c == pytest.approx(2.0 * math.sqrt(k_p), rel=1e-6)
    assert force.factors.n_q == pytest.approx(k_p, rel=1e-6)
    assert force.total == pytest.approx(0.5 * k_p * 1600.0 * 9.81 * 0.2 ** 2, rel=1e-6)
    assert force.horizontal == pytest.approx(force.total) and force.vertical == pytest.approx(0.0, abs=1e-6)


def test_a_rough_upright_blade_in_sand_by_hand():
    """0.5 m wide, 10 cm deep, sand (1600 kg/m^3, phi 28, c 1.04 kPa), delta = 2 phi / 3: the
    wedge's two force balances solved by hand on the plane at 20.9 deg give 512 N of draught."""
    force = blade_force(0.5, 0.1, 1600.0, COHESION, PHI)
    assert force.failure_angle_deg == pytest.approx(20.9, abs=0.1)
    assert force.horizontal == pytest.approx(512.0, rel=0.005)
    assert force.vertical == pytest.approx(-force.total * math.sin(math.radians(2.0 * PHI / 3.0)), rel=1e-9)
    # The same figure from the wedge's equilibrium written out: weight, cohesion on the plane,
    # the blade's push at delta to its normal, the plane's reaction at phi to its normal.
    beta, phi, delta = (math.radians(a) for a in (force.failure_angle_deg, PHI, 2.0 * PHI / 3.0))
    weight = 0.5 * 1600.0 * 9.81 * 0.1 ** 2 / math.tan(beta) * 0.5
    cohesion = COHESION * 0.1 / math.sin(beta) * 0.5
    # x: P cos(delta) = R sin(beta + phi) + C cos(beta); z: R cos(beta + phi) = W + C sin(beta) + P sin(delta)
    matrix = np.array([[math.cos(delta), -math.sin(beta + phi)], [-math.sin(delta), math.cos(beta + phi)]])
    push, _ = np.linalg.solve(matrix, [cohesion * math.cos(beta), weight + cohesion * math.sin(beta)])
    assert force.total == pytest.approx(push, rel=1e-9)


def test_the_force_goes_as_depth_squared_and_rises_with_the_surcharge_as_n_q_says():
    shallow = blade_force(0.5, 0.05, 1600.0, 0.0, PHI)
    deep = blade_force(0.5, 0.2, 1600.0, 0.0, PHI)
    assert deep.total == pytest.approx(16.0 * shallow.total, rel=1e-6)
    bare = blade_force(0.5, 0.1, 1600.0, COHESION, PHI)
    loaded = blade_force(0.5, 0.1, 1600.0, COHESION, PHI, surcharge=2.0e3)
    assert loaded.total > bare.total
    # The surcharge moves the plane of least resistance; on the bare wedge's plane the q term is q d N_q w.
    on_the_same_plane = earthmoving_factors(PHI, 2.0 * PHI / 3.0, 90.0, bare.failure_angle_deg)
    assert loaded.total <= bare.total + 2.0e3 * 0.1 * on_the_same_plane.n_q * 0.5 + 1e-9
    assert loaded.total == pytest.approx(bare.total + 2.0e3 * 0.1 * loaded.factors.n_q * 0.5, rel=0.02)


def test_a_raked_blade_cuts_with_less_draught_than_an_upright_one():
    upright = blade_force(0.5, 0.1, 1600.0, COHESION, PHI, rake_angle_deg=90.0)
    raked = blade_force(0.5, 0.1, 1600.0, COHESION, PHI, rake_angle_deg=60.0)
    assert raked.horizontal < upright.horizontal
    assert raked.vertical > 0.0  # a raked blade lifts its wedge: it presses down on the blade


@pytest.mark.parametrize("bad", [dict(width=0.0), dict(depth=-0.1), dict(density=float("nan")),
                                 dict(friction_angle_deg=95.0), dict(cohesion=-1.0)])
def test_impossible_blades_are_refused(bad):
    args = dict(width=0.5, depth=0.1, density=1600.0, cohesion=0.0, friction_angle_deg=PHI) | bad
    with pytest.raises(ValueError):
        blade_force(**args)
