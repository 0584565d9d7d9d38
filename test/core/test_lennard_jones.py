"""The bond laws of eq. 6 and eq. 1: derivatives, stiffness and the dynamics they predict."""
import math

import numpy as np
import pytest

from terrain_deform.core import kernels
from terrain_deform.core.model import BOND_LENNARD_JONES, BOND_MASS_SPRING, Model
from terrain_deform.core.state import NO_BLAST, Bonds, Particles


@pytest.mark.parametrize("m, n", [(2, 4), (6, 12), (3, 5)])
def test_force_is_minus_gradient_of_potential(m, n):
    r0, e0 = 1.3, 300.0
    for r in np.linspace(0.7 * r0, 2.5 * r0, 23):
        h = 1e-6 * r
        numeric = (kernels.lj_potential(r + h, r0, e0, m, n) - kernels.lj_potential(r - h, r0, e0, m, n)) / (2 * h)
        assert kernels.lj_dphi_dr(r, r0, e0, m, n) == pytest.approx(numeric, rel=1e-6, abs=1e-6)


def test_minimum_is_minus_e0_at_rest_length_and_closed_form_for_2_4():
    r0, e0 = 0.5, 300.0
    assert kernels.lj_potential(r0, r0, e0, 2, 4) == pytest.approx(-e0)
    assert kernels.lj_dphi_dr(r0, r0, e0, 2, 4) == pytest.approx(0.0, abs=1e-9)
    r = 0.8 * r0
    x = r0 / r
    assert kernels.lj_potential(r, r0, e0, 2, 4) == pytest.approx(e0 * (x ** 4 - 2 * x ** 2))
    assert kernels.lj_dphi_dr(r, r0, e0, 2, 4) == pytest.approx(4 * e0 / r * (x ** 2 - x ** 4))


def test_stiffness_at_rest_is_e0_m_n_over_r0_squared():
    r0, e0, m, n = 2.0, 300.0, 2, 4
    h = 1e-5
    k = (kernels.lj_dphi_dr(r0 + h, r0, e0, m, n) - kernels.lj_dphi_dr(r0 - h, r0, e0, m, n)) / (2 * h)
    assert k == pytest.approx(e0 * m * n / r0 ** 2, rel=1e-6)
    # Compression stiffening used for blast substeps.
    r = 0.8 * r0
    k_c = (kernels.lj_dphi_dr(r + h, r0, e0, m, n) - kernels.lj_dphi_dr(r - h, r0, e0, m, n)) / (2 * h)
    assert k_c / k == pytest.approx(5.9, rel=0.02)


def test_largest_attraction_where_the_notes_say():
    r0, e0 = 1.0, 300.0
    rs = np.linspace(1.0, 2.0, 20001)
    f = np.array([kernels.lj_dphi_dr(r, r0, e0, 2, 4) for r in rs])
    r_star = rs[np.argmax(f)]
    assert r_star == pytest.approx(math.sqrt(5.0 / 3.0), rel=1e-3)
    assert f.max() == pytest.approx(0.743 * e0 / r0, rel=2e-3)


def _model(**fields) -> Model:
    """A model with no gravity, support or damping unless given."""
    base = dict(gravity=0.0, particle_mass=1.0, area=1.0, support_k=0.0, yield_force=1e9, gamma=0.0,
                bond_damping=0.0, e0_scale=300.0, lj_m=2, lj_n=4, bond_model=BOND_LENNARD_JONES,
                contact_modulus=0.0, blast_depth_attenuation=1.0, blast_load_cap=0.0,
                friction_slip_speed=0.05, resolution=1.0, bekker_n=1.0, cohesion=0.0, shear_modulus_k=0.0)
    return Model(**{**base, **fields})


def _particles(pos, vel, mass, free, home_xy, z_rest) -> Particles:
    n = len(mass)
    return Particles(pos, vel, mass, free, np.arange(n, dtype=np.int64), home_xy, z_rest, np.zeros(n, dtype=np.int64),
                     z_rest.copy(), np.zeros(n), np.zeros(n))


def _forces(model, particles, start, idx, force, damping, pairwise=True):
    """The force kernel on bonds given as CSR lists (start, idx), up to eight a particle; serial,
    as the simulator runs it below PARALLEL_MIN_PARTICLES (a threaded call for two particles
    waits for both cores, thousands of times a test where another process holds one), each bond
    once (pairwise) or from both sides as the threaded kernel evaluates them."""
    slots = np.full((len(start) - 1, 8), -1, dtype=np.int64)
    for i in range(len(start) - 1):
        bonded = idx[start[i]:start[i + 1]]
        slots[i, :len(bonded)] = bonded
    kernels.particle_forces_serial(model, particles, particles.pos, particles.vel, Bonds(slots), NO_BLAST,
                                   np.zeros(0), force, damping, np.zeros(len(force), dtype=np.bool_), pairwise)


def _pair_state(stretch):
    """Two free particles 1 m apart along x with no support, gravity or damping."""
    pos = np.array([[0.0, 0.0, 0.0], [1.0 + stretch, 0.0, 0.0]])
    home_xy = np.array([[0.0, 0.0], [1.0, 0.0]])
    return pos, home_xy


@pytest.mark.parametrize("model", [BOND_LENNARD_JONES, BOND_MASS_SPRING])
def test_undamped_pair_oscillates_at_predicted_frequency(model):
    e0_scale, m_part = 300.0, 1.0  # k = 2400 N/m at r0 = 1 m
    pos, home_xy = _pair_state(0.002)
    vel = np.zeros((2, 3))
    mass = np.full(2, m_part)
    free = np.ones(2, dtype=np.bool_)
    z_rest = np.zeros(2)
    start = np.array([0, 1, 2], dtype=np.int64)
    idx = np.array([1, 0], dtype=np.int64)
    force = np.zeros((2, 3))
    k = e0_scale * 2 * 4
    omega = math.sqrt(2 * k / m_part)  # reduced mass m/2
    h = 1e-4
    xs = []
    for _ in range(20000):
        _forces(_model(e0_scale=e0_scale, bond_model=model), _particles(pos, vel, mass, free, home_xy, z_rest),
                start, idx, force, np.zeros(2))
        vel += h * force / m_part
        pos += h * vel
        xs.append(pos[1, 0] - pos[0, 0] - 1.0)
    xs = np.array(xs)
    crossings = np.nonzero((xs[:-1] > 0) & (xs[1:] <= 0))[0]
    period = np.mean(np.diff(crossings)) * h
    assert 2 * math.pi / period == pytest.approx(omega, rel=0.01)
    # Symplectic Euler without damping keeps the amplitude.
    assert np.abs(xs[-3000:]).max() == pytest.approx(0.002, rel=0.05)


@pytest.mark.parametrize("pairwise", [True, False])
@pytest.mark.parametrize("m, n", [(2, 4), (3, 5), (6, 12)])
def test_kernel_matches_naive_numpy_twin(m, n, pairwise):
    """particle_forces against a direct NumPy evaluation of the same force law (even exponents
    take the kernel's square-root-free path, odd ones the general one), each bond evaluated once
    for both its particles or from each side."""
    rng = np.random.default_rng(3)
    count = 12
    home_xy = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), axis=-1).reshape(-1, 2)
    z_rest = rng.normal(0, 0.05, count)
    pos = np.column_stack([home_xy, z_rest]) + rng.normal(0, 0.08, (count, 3))
    vel = rng.normal(0, 0.5, (count, 3))
    mass = np.full(count, 2.0)
    free = rng.random(count) < 0.8
    # Bonds: the 8-neighbourhood on the 4 x 3 grid of homes.
    bonded = [[j for j in range(count) if j != i and np.abs(home_xy[i] - home_xy[j]).max() == 1.0]
              for i in range(count)]
    start = np.concatenate([[0], np.cumsum([len(b) for b in bonded])]).astype(np.int64)
    idx = np.array([j for b in bonded for j in b], dtype=np.int64)
    g, ks, fy, gamma, kd, e0s = 9.81, 500.0, 40.0, 3.0, 0.7, 300.0
    out = np.zeros((count, 3))
    damping = np.zeros(count)
    model = _model(gravity=g, support_k=ks, yield_force=fy, gamma=gamma, bond_damping=kd, e0_scale=e0s,
                   lj_m=m, lj_n=n)
    _forces(model, _particles(pos, vel, mass, free, home_xy, z_rest), start, idx, out, damping, pairwise)
    anchors = np.column_stack([home_xy, z_rest])
    expected = np.zeros((count, 3))
    for i in range(count):
        if not free[i]:
            continue
        f = np.array([0.0, 0.0, -mass[i] * g])
        f[2] += np.clip(mass[i] * g + ks * (z_rest[i] - pos[i, 2]), 0.0, fy)
        f[:2] -= ks * (pos[i, :2] - home_xy[i])  # the column holds the particle over its node
        for j in bonded[i]:
            d = pos[i] - pos[j]
            r = np.linalg.norm(d)
            r0 = np.linalg.norm(anchors[i] - anchors[j])
            x = r0 / r
            e0 = e0s * r0 ** 2
            dphi = e0 * m * n / ((m - n) * r) * (x ** n - x ** m)
            f += -dphi * d / r + kd * (vel[j] - vel[i])
        expected[i] = f
    np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-9)
    # Eq. 3's gamma is handed to the integrator (implicit in Euler steps), not added as a force.
    np.testing.assert_array_equal(damping, np.where(free, gamma, 0.0))


def test_damped_pair_comes_to_rest():
    """Eq. 2 (viscous) and eq. 3 (global) damping take the oscillation's energy out."""
    pos, home_xy = _pair_state(0.01)
    vel = np.zeros((2, 3))
    mass = np.full(2, 1.0)
    free = np.ones(2, dtype=np.bool_)
    start = np.array([0, 1, 2], dtype=np.int64)
    idx = np.array([1, 0], dtype=np.int64)
    force, damping = np.zeros((2, 3)), np.zeros(2)
    h = 1e-4
    for model in (BOND_LENNARD_JONES, BOND_MASS_SPRING):
        p, v = pos.copy(), vel.copy()
        for _ in range(20000):
            _forces(_model(gamma=2.0, bond_damping=3.0, e0_scale=300.0, bond_model=model),
                    _particles(p, v, mass, free, home_xy, np.zeros(2)), start, idx, force, damping)
            v = (v + h * force) / (1.0 + h * damping[:, None])
            p += h * v
        assert abs(p[1, 0] - p[0, 0] - 1.0) < 1e-5
        assert np.abs(v).max() < 1e-4
