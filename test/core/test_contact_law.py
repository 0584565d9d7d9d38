"""The contact law a client integrates its body with (core.contact_law): its algebra, and a
client that integrates a wheel's height from it with its report 0 to 3 steps late, against the
wheel the terrain integrates itself (at rest and driven) and against the obvious explicit bridge,
which flies off."""
import numpy as np
import pytest
from coupling_cases import GRAVITY, client_wheel
from terramechanics_cases import driven_wheel, wheel_at_rest

from terrain_deform.core.contact_law import ContactCoupling, ContactLaw, loading_exponent
from terrain_deform.core.materials import rigid_wheel_sinkage_closed_form
from terrain_deform.core.types import BodyShape

Z = np.array([0.0, 0.0, 1.0])


def _law(penetration=0.01, k_e=1e6, k_l=5e4, margin=20.0, damping=0.0, exponent=1.0):
    force = max(penetration, 0.0) * k_e * Z
    return ContactLaw(np.zeros(3), np.zeros(3), force, np.zeros(3), Z, penetration, k_e, damping,
                      -k_e * np.outer(Z, Z), -damping * np.outer(Z, Z), np.array([0.0, 0.0, -0.3]), k_l, margin,
                      exponent)


def test_normal_force_is_elastic_to_the_yield_then_follows_the_loading_slope():
    law = _law()
    f0 = 0.01 * 1e6
    q_y = 0.01 + 20.0 / 1e6
    assert law.normal_force(0.01, -np.inf) == pytest.approx(f0)
    assert law.normal_force(0.01 + 1e-5, -np.inf) == pytest.approx(f0 + 10.0)  # elastic
    assert law.normal_force(q_y + 1e-3, -np.inf) == pytest.approx(f0 + 20.0 + 50.0)  # yielding
    # Pressed to 2 mm beyond the yield point, it unloads along the elastic line from there.
    deep = q_y + 2e-3
    top = f0 + 20.0 + 100.0
    assert law.normal_force(deep - 1e-5, deep) == pytest.approx(top - 10.0)
    assert law.normal_force(0.0, deep) == 0.0 and law.normal_force(-1.0, deep) == 0.0
    # Out of contact, the clearance closes first; then fresh soil yields from its surface.
    away = _law(penetration=-0.005)
    assert away.force_at((0, 0, 0.0), (0, 0, 0)).tolist() == [0.0, 0.0, 0.0]
    assert away.force_at((0, 0, -0.006), (0, 0, 0))[2] == pytest.approx(5e4 * 0.001)


def test_beyond_the_yield_the_force_follows_the_shapes_bekker_curve():
    """A wheel's Bekker load goes as z^(n + 1/2): from the yield point (q_y, f_y) with slope
    k_l, f = f_y ((q - q_y + L) / L)^p, L = p f_y / k_l; below the deepest point it unloads
    along k_e from the curve's force there."""
    p = loading_exponent(BodyShape.CYLINDER, 1.1)
    assert p == pytest.approx(1.6)
    assert loading_exponent(BodyShape.SPHERE, 1.1) == pytest.approx(2.1)
    assert loading_exponent(BodyShape.BOX, 1.1) == pytest.approx(1.1)
    law = _law(exponent=p)
    q_y, f_y = 0.01 + 20.0 / 1e6, 0.01 * 1e6 + 20.0
    length = p * f_y / 5e4
    for dq in (1e-4, 5e-3, 2e-2):
        assert law.normal_force(q_y + dq, -np.inf) == pytest.approx(f_y * ((dq + length) / length) ** p)
    slope = (law.normal_force(q_y + 2e-7, -np.inf) - law.normal_force(q_y + 1e-7, -np.inf)) / 1e-7
    assert slope == pytest.approx(5e4, rel=1e-3)
    deep = q_y + 1e-2
    top = f_y * ((1e-2 + length) / length) ** p
    assert law.normal_force(deep - 1e-5, deep) == pytest.approx(top - 10.0)
    assert law.normal_force(deep + 1e-3, deep) == pytest.approx(f_y * ((1.1e-2 + length) / length) ** p)
    # A sender that sets no exponent (0 in a message) gets the line.
    assert _law(exponent=0.0).normal_force(q_y + 1e-3, -np.inf) == pytest.approx(f_y + 50.0)


@pytest.mark.parametrize("h", [1e-3, 1.0 / 60.0, 0.1])
def test_implicit_steps_press_a_body_along_the_curve_to_where_it_bears_its_weight(h):
    """Each step takes the curve along its tangent at the step's start: a body pressed slowly
    (overdamped) comes to rest where the curve bears its weight, without passing it, from a fine
    step to a coarse one."""
    law = _law(penetration=0.001, exponent=1.6, damping=5e4)  # overdamped: a slow press
    mass = 300.0  # its weight beyond the yield point's 1020 N
    coupling = ContactCoupling()
    coupling.update(law)
    x, v = np.zeros(3), np.zeros(3)
    path = []
    for _ in range(int(round(20.0 / h)) if h < 0.01 else 400):
        v = coupling.step(mass, x, v, h, external=(0.0, 0.0, -mass * GRAVITY), free=(False, False, True))
        x = x + h * v
        path.append(law.penetration_at(x))
    q_y, f_y = 0.001 + 20.0 / 1e6, 1000.0 + 20.0
    length = 1.6 * f_y / 5e4
    resting = q_y + length * ((mass * GRAVITY / f_y) ** (1.0 / 1.6) - 1.0)
    assert max(path) <= resting * (1.0 + 1e-6)
    assert path[-1] == pytest.approx(resting, rel=1e-3)
    assert abs(v[2]) < 1e-4


@pytest.mark.parametrize("h", [1e-3, 1.0 / 60.0, 0.1])
def test_implicit_velocity_holds_a_stiff_elastic_contact_at_any_step(h):
    # A 25 kg body on 1 MN/m, elastic both ways (margin beyond reach): explicit Euler is unstable
    # beyond h = 2 / omega = 0.01 s; implicit Euler comes to rest at m g / k for every h.
    mass, k = 25.0, 1e6
    law = _law(penetration=0.0, k_e=k, k_l=k, margin=1e9)
    law = law._replace(penetration=1e-12)
    x, v = np.zeros(3), np.zeros(3)
    for _ in range(int(round(2.0 / h))):
        v = law.implicit_velocity(mass, x, v, h, external=(0.0, 0.0, -mass * GRAVITY))
        x = x + h * v
    assert -x[2] == pytest.approx(mass * GRAVITY / k, rel=0.02)
    assert abs(v[2]) < 1e-3


def test_rig_axes_keep_their_velocity():
    law = _law()
    v = law.implicit_velocity(25.0, np.zeros(3), np.array([0.5, 0.0, 0.0]), 1.0 / 60.0,
                              external=(0.0, 0.0, -25.0 * GRAVITY), free=(False, False, True))
    assert v[0] == 0.5 and v[1] == 0.0


def test_coupling_remembers_the_deepest_point_between_laws():
    coupling = ContactCoupling()
    coupling.update(_law())
    x = np.zeros(3)
    v = np.array([0.0, 0.0, -0.3])  # pressed in, its load held by an external force
    v = coupling.step(25.0, x, v, 1.0 / 60.0, external=-coupling.law.force)
    assert coupling.deepest > 0.01 + 20.0 / 1e6
    # The same (stale) law again: the body's memory stays, so it unloads along the elastic line.
    coupling.update(_law())
    assert coupling.deepest > 0.01 + 20.0 / 1e6


@pytest.mark.parametrize("mass", [25.0, 100.0])
def test_a_client_integrating_the_wrench_explicitly_flies_off(mass):
    """The bridge written the obvious way: the latest wrench, one step late, explicit Euler."""
    run = client_wheel(mass, delay=1, seconds=2.0, law=False)
    assert np.abs(run.force_z).max() > 10.0 * mass * GRAVITY or np.abs(run.sinkage).max() > 0.3


@pytest.fixture(scope="module")
def own_sinkage():
    """The sinkage the terrain's own body reaches: the wheel released at the surface, only its
    height free (a rig's wheel), 4 s, in substeps short enough that it no longer depends on them
    (48 a step: within 1 % of what it tends to, 3.26 and 1.17 cm; 12 a step overshoot to 3.45 and
    1.21, a plastic soil keeping the depth its fall reaches)."""
    return {mass: wheel_at_rest(load=mass * GRAVITY, seconds=4.0, max_substep=1.0 / 60.0 / 48)[0]
            for mass in (25.0, 100.0)}


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
@pytest.mark.parametrize("mass", [25.0, 100.0])
def test_a_client_integrating_the_law_settles_where_the_terrain_does(mass, delay, own_sinkage):
    run = client_wheel(mass, delay=delay, seconds=6.0)
    own = own_sinkage[mass]
    assert np.all(np.isfinite(run.sinkage)) and np.abs(run.sinkage).max() < 0.2
    # Settled: the last half second moves by less than 1 % of the sinkage.
    assert np.ptp(run.sinkage[-30:]) < 0.01 * own
    assert run.overshoot <= 0.2 * run.settled
    # Measured: 25 kg +1.7, +1.3, +0.2, -0.1 %, 100 kg -2.8, +0.4, +0.3, -0.9 % at 0 to 3 steps.
    # Without delay the 60 Hz implicit step damps the 100 kg wheel's 8-step fall, and a plastic
    # soil keeps the depth a falling wheel reaches, so it stops short (docs/MODEL.md).
    assert run.settled == pytest.approx(own, rel=0.04)


@pytest.fixture(scope="module")
def rig_pull():
    return driven_wheel(0.2, load=500.0).drawbar_pull


@pytest.mark.parametrize("delay", [0, 3])
def test_a_client_driving_the_wheel_under_the_law_pulls_as_the_rig_does(delay, rig_pull):
    """Spun at slip 0.2 and 0.5 m/s, its height under the law: measured 61.4 and 64.8 N at 0 and
    3 steps' delay against the rig's 61.6 N."""
    start = rigid_wheel_sinkage_closed_form("sand", 500.0, 0.6, 0.2)
    run = client_wheel(500.0 / GRAVITY, delay, seconds=3.0, slip=0.2, start_sinkage=start)
    assert run.drawbar_pull == pytest.approx(rig_pull, rel=0.1)


def test_the_deepest_point_counts_only_positions_after_the_laws_state():
    coupling = ContactCoupling()
    coupling.update(_law())
    coupling.observe((0.0, 0.0, -0.002))  # pressed 2 mm in within the step, then back
    coupling.observe((0.0, 0.0, 0.0))  # the state the next law is about: the terrain saw the path
    coupling.update(_law())
    assert coupling.deepest <= 0.01
    coupling.observe((0.0, 0.0, -0.001))  # since that state, it counts
    assert coupling.deepest == pytest.approx(0.011)


def test_travel_along_the_motion_does_not_press_the_body_in():
    tilted = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)  # the contact faces forward
    law = _law()._replace(normal=tilted, velocity=np.array([0.5, 0.0, 0.0]))
    assert law.penetration_at((0.05, 0.0, 0.0)) == pytest.approx(0.01)
    assert law.penetration_at((0.05, 0.0, -0.001)) == pytest.approx(0.01 + 0.001 * tilted[2])
    standing = law._replace(velocity=np.zeros(3))
    assert standing.penetration_at((0.05, 0.0, 0.0)) == pytest.approx(0.01 + 0.05 * 0.3 / np.hypot(0.3, 1.0))
