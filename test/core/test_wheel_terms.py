"""Per-wheel terramechanics the node reports (slip, slip angle, drawbar pull, rolling resistance)
and the contact-pressure map behind the sinkage_load layer (core only)."""
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.bodies import wheel_terms

RADIUS = 0.15


def yaw(angle):
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


@pytest.mark.parametrize("rim_over_ground, expected", [(1 / 0.7, 0.3), (0.7, -0.3), (1.0, 0.0), (0.0, -1.0)])
def test_slip_ratio_is_wongs_driving_and_braking_slip(rim_over_ground, expected):
    v = 0.5
    terms = wheel_terms(yaw(0.0), (v, 0, 0), (0, rim_over_ground * v / RADIUS, 0), np.zeros(3), np.zeros(3), RADIUS)
    assert terms.slip_ratio == pytest.approx(expected, abs=1e-12)
    assert terms.forward_speed == pytest.approx(v)


def test_the_heading_turns_with_the_wheel_and_spinning_in_place_is_full_slip():
    # Yawed 90 degrees: the axle points along -x, the wheel rolls along +y.
    q = yaw(math.pi / 2)
    terms = wheel_terms(q, (0, 0.4, 0), (-0.4 / RADIUS, 0, 0), (0.0, 30.0, 200.0), np.zeros(3), RADIUS)
    assert terms.slip_ratio == pytest.approx(0.0, abs=1e-12)
    assert terms.drawbar_pull == pytest.approx(30.0)
    spinning = wheel_terms(yaw(0.0), (0, 0, 0), (0, 3.0, 0), np.zeros(3), np.zeros(3), RADIUS)
    assert spinning.slip_ratio == pytest.approx(1.0)
    standing = wheel_terms(yaw(0.0), (0, 0, 0), (0, 0, 0), np.zeros(3), np.zeros(3), RADIUS)
    assert standing.slip_ratio == 0.0 and standing.slip_angle == 0.0


def test_slip_angle_sign_and_rolling_resistance_sign():
    terms = wheel_terms(yaw(0.0), (0.5, 0.1, 0), (0, 0.5 / RADIUS, 0), np.zeros(3), (0.0, -4.0, 0.0), RADIUS)
    assert terms.slip_angle == pytest.approx(math.atan2(0.1, 0.5))  # moving to its left: positive
    assert terms.rolling_resistance_torque == pytest.approx(4.0)  # the soil's torque opposes the spin
    reverse = wheel_terms(yaw(0.0), (-0.5, 0.1, 0), (0, -0.5 / RADIUS, 0), np.zeros(3), (0.0, 4.0, 0.0), RADIUS)
    assert reverse.slip_angle == pytest.approx(math.atan2(0.1, 0.5))
    assert reverse.rolling_resistance_torque == pytest.approx(4.0)


def driven_wheel(slip: float, steps: int = 90, speed: float = 0.5):
    """A kinematic wheel pressed 2 cm into sand, then driven along x at `speed` with its rim at
    speed / (1 - slip) (slip > 0) or speed (1 + slip) (slip < 0)."""
    g = GridGeometry(96, 40, 0.02)
    sim = TerrainSimulator(g, material_preset("sand"))
    sim.add_body(RigidBody("wheel", RADIUS, 10.0, mode="kinematic", shape="cylinder", width=0.1,
                           position=(0.4, 0.4, RADIUS)))
    rim = speed / (1.0 - slip) if slip >= 0 else speed * (1.0 + slip)
    omega = np.array([0.0, rim / RADIUS, 0.0])
    z = RADIUS - 0.02
    for k in range(20):  # press in
        sim.set_body_pose("wheel", (0.4, 0.4, RADIUS - 0.02 * (k + 1) / 20), yaw(0.0))
        sim.step()
    reports = []
    for k in range(steps):
        sim.set_body_pose("wheel", (0.4 + speed * sim.dt * (k + 1), 0.4, z), yaw(0.0), angular_velocity=omega)
        reports.append(sim.step().bodies[0])
    return sim, reports


def test_a_driven_wheel_pulls_and_a_braked_one_drags():
    pulls, loads = {}, {}
    for slip in (0.0, 0.3, -0.3):
        sim, reports = driven_wheel(slip)
        late = reports[-30:]
        assert all(r.wheel.slip_ratio == pytest.approx(slip, abs=1e-9) for r in late)
        pulls[slip] = np.mean([r.wheel.drawbar_pull for r in late])
        loads[slip] = np.mean([r.normal_load for r in late])
        assert loads[slip] > 20.0
        if slip > 0:  # the drive works against the soil: the torque it must supply is positive
            assert np.mean([r.wheel.rolling_resistance_torque for r in late]) > 0.0
    # Rolling freely the soil holds the wheel back (motion resistance); slip adds thrust.
    assert pulls[0.0] < 0.0
    assert pulls[0.3] > 0.0 > pulls[-0.3]
    assert pulls[0.3] - pulls[0.0] > 0.05 * loads[0.3], pulls
    assert pulls[0.0] - pulls[-0.3] > 0.05 * loads[-0.3], pulls


def test_contact_pressure_is_kept_where_the_wheel_pressed():
    sim, reports = driven_wheel(0.0, steps=60)
    pressure = sim.contact_pressure()
    g = sim.geometry
    assert pressure.shape == (g.size_y, g.size_x)
    loaded = pressure > 0.0
    rows, cols = np.nonzero(loaded)
    # Along the rut (x from the start to the end), a wheel's width across it.
    assert cols.min() * g.resolution < 0.45 and cols.max() * g.resolution > 0.8
    assert (rows.max() - rows.min() + 1) * g.resolution <= 0.1 + 2 * g.resolution
    # Mean pressure over the patch times its area is about the load it carries.
    last = reports[-1]
    patch = sim.contact_pressure(last_box(sim, last))
    assert 0.5 * last.normal_load < patch.sum() * g.resolution ** 2 < 2.0 * last.normal_load
    # A box read matches the full grid.
    np.testing.assert_array_equal(sim.contact_pressure((5, 7, 20, 30)), pressure[5:21, 7:31])


def last_box(sim, report):
    """Nodes within the wheel's footprint now."""
    g = sim.geometry
    x, y = report.position[:2]
    c0, c1 = int((x - RADIUS) / g.resolution), int((x + RADIUS) / g.resolution)
    r0, r1 = int((y - 0.05) / g.resolution), int((y + 0.05) / g.resolution)
    return r0, c0, r1, c1


def test_slip_beyond_one_only_when_rim_and_ground_move_opposite_ways():
    sliding_back = wheel_terms(yaw(0.0), (-0.2, 0, 0), (0, 0.2 / RADIUS, 0), np.zeros(3), np.zeros(3), RADIUS)
    assert sliding_back.slip_ratio == pytest.approx(2.0)  # Wong's 1 - v / (r w) = 1 - (-1)
    assert abs(wheel_terms(yaw(0.0), (0.3, 0, 0), (0, 2.0, 0), np.zeros(3), np.zeros(3), RADIUS).slip_ratio) <= 1.0
