"""The wheel's terramechanics against Bekker, Wong and Janosi: plate sinkage, unloading, a
rigid wheel at rest, drawbar pull against slip, berms, multiple passes, and the shapes."""
import math

import numpy as np
import pytest
from terramechanics_cases import (
    bekker_pressure,
    driven_wheel,
    plate_test,
    rigid_wheel_closed_form,
    rigid_wheel_sinkage_closed_form,
    wheel,
    wheel_at_rest,
)

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.shapes import BOX, CYLINDER, SPHERE, lowest_point, rotation, vertical_ray


@pytest.mark.slow
@pytest.mark.parametrize("spacing", [0.01, 0.02])
@pytest.mark.parametrize("width", [0.1, 0.25, 0.5])
def test_plate_follows_bekker_from_1_to_20_cm(spacing, width):
    if spacing == 0.01 and width == 0.5:
        pytest.skip("2500 columns under the plate for a minute of test time: tools/terramechanics_report.py")
    depths = [0.01, 0.03, 0.1, 0.2]
    _, _, held = plate_test("sand", width, spacing, depths)
    expected = bekker_pressure("sand", width, np.array(depths))
    np.testing.assert_allclose(held, expected, rtol=0.15)


@pytest.mark.parametrize("spacing, width", [(0.01, 0.25), (0.02, 0.5)])
def test_a_pressed_plate_keeps_its_load_through_the_berm_updates(spacing, width):
    """Soil a wide plate displaces that cannot reach a berm stays in its column's rest height:
    the plate holds the particles at its face, so the pressure rises without a dip while it
    presses on and stays while it is held (returned into the particles, it stood inside the
    plate, and the plate lost up to 12 % of its load at every berm update)."""
    _, pressure, _ = plate_test("sand", width, spacing, [0.03])
    hold_steps = int(0.3 / (1.0 / 60.0))
    pressing = pressure[5:len(pressure) - hold_steps]
    assert (pressing[1:] / pressing[:-1]).min() > 0.99
    held = pressure[-hold_steps + 3:]
    assert held.min() > 0.97 * held.max()


def test_unloading_is_elastic_and_reloading_returns_to_the_curve():
    """From 10 cm the plate is lifted off and pressed again: the soil springs back by p / k_u
    (the unloading modulus, docs/MODEL.md) and takes the load again along that line, then
    follows the Bekker curve on."""
    width, spacing = 0.25, 0.02
    sinkage, pressure, held = plate_test("sand", width, spacing, [0.1, 0.0, 0.13])
    p_max = held[0]
    top = int(np.argmax(sinkage >= 0.1))
    off = top + int(np.argmax((pressure[top:] <= 0.01 * p_max) & (sinkage[top:] < 0.1)))
    rebound = 0.1 - sinkage[off]
    expected = p_max / material_preset("sand").support_modulus
    assert 0.5 * expected < rebound < 2.0 * expected
    assert rebound < 0.15 * 0.1  # a small part of the sinkage
    back = off + int(np.argmax(sinkage[off:] > 0.1 - 0.5 * rebound))  # halfway back, pressing
    assert pressure[back] == pytest.approx(0.5 * p_max, rel=0.4)
    assert held[2] == pytest.approx(float(bekker_pressure("sand", width, 0.13)), rel=0.15)


@pytest.mark.parametrize("spacing", [0.01, 0.02])
def test_rigid_wheel_at_rest_sinks_to_bekkers_closed_form(spacing):
    sinkage, _ = wheel_at_rest("sand", spacing)
    expected = rigid_wheel_sinkage_closed_form("sand", 500.0, 0.6, 0.2, at_rest=True)
    assert sinkage == pytest.approx(expected, rel=0.25)


def test_drawbar_pull_follows_wongs_rigid_wheel_against_slip():
    """A rig drives the wheel at slips 0.1, 0.3, 0.6 (and rolls it at 0): its drawbar pull is
    thrust less resistance, each within 25 % of Wong's closed form; at no slip it rolls on its
    Bekker sinkage against the compaction resistance. The normal pressure on a cylinder passes
    through its axle, so the soil's torque is the shear's: about none when rolling, against the
    drive, and growing with it, when driven."""
    runs = {s: driven_wheel(s) for s in (0.0, 0.1, 0.3, 0.6)}
    rolling = runs[0.0]
    closed = {s: rigid_wheel_closed_form(s) for s in runs}
    # Rolling, the front half of the contact carries the wheel (deeper than at rest), the rear a
    # little by its elastic spring-back (not as deep as Bekker's z0, which gives it none).
    at_rest = rigid_wheel_sinkage_closed_form("sand", 500.0, 0.6, 0.2, at_rest=True)
    assert at_rest < rolling.sinkage <= 1.05 * closed[0.0].sinkage
    assert -rolling.drawbar_pull == pytest.approx(closed[0.0].resistance, rel=0.25)
    assert abs(rolling.torque) < 0.2 * 0.3 * closed[0.0].resistance
    for s in (0.1, 0.3, 0.6):
        thrust = runs[s].drawbar_pull - rolling.drawbar_pull
        assert thrust == pytest.approx(closed[s].thrust, rel=0.25), s
        assert runs[s].torque == pytest.approx(-0.3 * thrust, rel=0.2)  # the shear resists the drive
    for s in (0.3, 0.6):
        assert runs[s].drawbar_pull == pytest.approx(closed[s].drawbar_pull, rel=0.25), s
    assert runs[0.1].drawbar_pull < runs[0.3].drawbar_pull < runs[0.6].drawbar_pull


def _drive(material, starts, seconds=2.4, spacing=0.02, speed=1.0):
    """Rig wheels (500 N, 0.3 m, 0.2 m wide) rolling without slip along y = 0.6 m from the given
    x; each one's sinkage over the last second."""
    sim = TerrainSimulator(GridGeometry(int(4.0 / spacing), int(1.2 / spacing), spacing), material_preset(material))
    for k, x in enumerate(starts):
        sim.add_body(wheel(f"wheel{k}", load=500.0, position=(x, 0.6, 0.3)))
        sim.place_body(f"wheel{k}", (x, 0.6, 0.3), (speed, 0.0, 0.0), angular_velocity=(0.0, speed / 0.3, 0.0))
    steps = int(seconds / sim.dt)
    sinkages = []
    for k in range(steps):
        report = sim.step()
        if k >= steps - int(1.0 / sim.dt):
            sinkages.append([b.sinkage for b in report.bodies])
    return sim, np.median(sinkages, axis=0)


def test_berms_hold_the_uncompacted_share_of_the_rut():
    """Of the rut's volume the compacted share is gone; the rest stands in berms beside the rut
    (1 - compaction by construction, more as the rut springs back, a few per cent less where the
    wheel's edge runs over soil it pushed aside and compacts it again)."""
    sim, _ = _drive("sand", [0.4])
    change = sim.surface - sim.initial_heights
    rut = -change[change < 0].sum()
    berm = change[change > 0].sum()
    compaction = material_preset("sand").compaction_fraction
    assert rut > 0.0
    assert 0.9 * (1.0 - compaction) <= berm / rut <= 1.0
    row = int(0.6 / 0.02)  # the rut is 0.2 m (10 rows) wide; berms stand in the next five on each side
    beside = change[row + 5:row + 10, int(1.0 / 0.02):int(2.0 / 0.02)]
    assert beside.mean() > 0.003  # berms along the rut, in the heightmap


def test_a_second_wheel_in_the_rut_sinks_less_than_the_first():
    """The rear wheel runs in the front wheel's rut: the soil there has hardened."""
    _, (front, rear) = _drive("sand", [1.5, 0.4])
    assert rear < 0.5 * front


def test_mud_ruts_deeper_than_sand_and_asphalt_stays_flat():
    depth = {}
    for material in ("mud", "sand", "asphalt"):
        sinkage, _ = wheel_at_rest(material, 0.02, seconds=1.5)
        depth[material] = sinkage
    assert depth["mud"] > depth["sand"]
    assert depth["asphalt"] < 0.01 * 0.3


def _inside(kind, dims, r, centre, points):
    """Whether each of the (n, 3) points lies in the body (its axes: the columns of r)."""
    b = (np.atleast_2d(points) - centre) @ r
    if kind == SPHERE:
        return np.einsum("ij,ij->i", b, b) <= dims[0] ** 2
    if kind == BOX:
        return np.all(np.abs(b) <= dims, axis=1)
    return (b[:, 0] ** 2 + b[:, 2] ** 2 <= dims[0] ** 2) & (np.abs(b[:, 1]) <= dims[1])


@pytest.mark.parametrize("kind", [SPHERE, CYLINDER, BOX])
def test_vertical_rays_against_brute_force(kind):
    """Entry and exit heights of a vertical line through a rotated body, and its outward normal,
    against dense sampling of the line."""
    rng = np.random.default_rng(kind)
    dims = np.array([0.3, 0.15, 0.1]) if kind == BOX else np.array([0.3, 0.1, 0.0])
    hits = 0
    for _ in range(300):
        q = rng.normal(size=4)
        r = rotation(q / np.linalg.norm(q))
        c = rng.normal(size=3) * 0.2
        qx, qy = c[0] + rng.uniform(-0.4, 0.4), c[1] + rng.uniform(-0.4, 0.4)
        z_in, z_out, nx, ny, nz = vertical_ray(kind, dims, r, c[0], c[1], c[2], qx, qy)
        ts = np.linspace(c[2] - 0.6, c[2] + 0.6, 6001)
        inside = _inside(kind, dims, r, c, np.column_stack([np.full_like(ts, qx), np.full_like(ts, qy), ts]))
        if not inside.any():
            assert z_in > z_out
            continue
        hits += 1
        assert ts[inside][0] == pytest.approx(z_in, abs=3e-4)
        assert ts[inside][-1] == pytest.approx(z_out, abs=3e-4)
        n = np.array([nx, ny, nz])
        p = np.array([qx, qy, z_in])
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert _inside(kind, dims, r, c, p - 1e-5 * n)[0] and not _inside(kind, dims, r, c, p + 1e-5 * n)[0]
        assert lowest_point(kind, dims, r, c[2]) <= z_in + 1e-9
    assert hits > 50


@pytest.mark.slow
@pytest.mark.parametrize("optimise", [True, False])
@pytest.mark.parametrize("shape", ["sphere", "cylinder", "box"])
def test_every_shape_stays_finite_under_random_poses(shape, optimise):
    rng = np.random.default_rng(7)
    sim = TerrainSimulator(GridGeometry(80, 80, 0.02), material_preset("sand"), optimise=optimise)
    sim.add_body(RigidBody("b", 0.2, 30.0, mode="kinematic", shape=shape, width=0.15, size=(0.3, 0.2, 0.1),
                           position=(0.8, 0.8, 0.2)))
    for _ in range(60):
        q = rng.normal(size=4)
        sim.set_body_pose("b", (0.8 + rng.uniform(-0.2, 0.2), 0.8 + rng.uniform(-0.2, 0.2), rng.uniform(-0.05, 0.25)),
                          q)
        report = sim.step()
        assert np.all(np.isfinite(report.bodies[0].force)) and np.all(np.isfinite(report.bodies[0].torque))
        assert np.all(np.isfinite(sim.surface))
    assert np.abs(sim.surface).max() < 0.5


def test_a_rolling_wheel_carries_its_load_against_rolling_resistance():
    rolling = driven_wheel(0.0, seconds=2.0)
    assert rolling.drawbar_pull < 0.0
    assert rolling.load == pytest.approx(500.0, rel=0.05)
    assert math.isfinite(rolling.sinkage)
