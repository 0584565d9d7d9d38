"""Rigid spheres on the terrain: bearing equilibrium, settling, rolling and ruts by material."""
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset

RADIUS, MASS, G = 0.3, 45.0, 9.81
WEIGHT = MASS * G


def kinematic_press(material, speed, depth, cells=64):
    """Lower a kinematic sphere into flat ground at constant speed; (sinkage, Fz) per step."""
    sim = TerrainSimulator(GridGeometry(cells, cells, 0.02), material_preset(material))
    centre = cells * 0.02 / 2
    sim.add_body(RigidBody("probe", RADIUS, MASS, mode="kinematic", position=(centre, centre, RADIUS)))
    samples = []
    z = RADIUS
    while RADIUS - z < depth:
        z -= speed * sim.dt
        sim.set_body_pose("probe", (centre, centre, z))
        report = sim.step().bodies[0]
        samples.append((RADIUS - z, report.force[2], report))
    return sim, samples


@pytest.mark.parametrize("material", ["sand", "mud"])
def test_pressed_sphere_balances_its_weight_at_the_bekker_sinkage(material):
    """Bekker's pressure p = k z^n over the cap a sphere presses in, z = s - r^2 / 2R:
    W = 2 pi k R s^(n+1) / (n+1), with b = R in k = k_c / b + k_phi (a circular plate's)."""
    m = material_preset(material)
    k, n = m.bekker_modulus(RADIUS), m.bekker_n
    closed_form = (WEIGHT * (n + 1.0) / (2.0 * math.pi * k * RADIUS)) ** (1.0 / (n + 1.0))
    _, samples = kinematic_press(material, speed=0.3 * closed_form, depth=2.0 * closed_form)
    sinkage = np.array([s[0] for s in samples])
    force = np.array([s[1] for s in samples])
    assert np.all(force >= -1e-9)
    crossing = sinkage[np.argmax(force >= WEIGHT)]
    assert force.max() > WEIGHT
    assert crossing == pytest.approx(closed_form, rel=0.3)
    # Upward, through the bottom of the sphere, with no net torque about its centre.
    last = samples[-1][2]
    assert last.force[2] > 0.9 * np.linalg.norm(last.force)
    assert np.linalg.norm(last.torque) < 0.02 * RADIUS * last.force[2]
    bottom = last.position[2] - RADIUS
    assert bottom - 1e-3 <= last.contact_point[2] <= bottom + samples[-1][0]
    assert last.in_contact


def test_dropped_sphere_settles_with_contact_force_equal_to_weight():
    sim = TerrainSimulator(GridGeometry(64, 64, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("ball", RADIUS, MASS, position=(0.64, 0.64, RADIUS + 0.005)))
    forces = []
    for _ in range(240):
        report = sim.step().bodies[0]
        forces.append(report.force[2])
    assert np.mean(forces[-60:]) == pytest.approx(WEIGHT, rel=0.03)
    assert abs(report.velocity[2]) < 0.01
    assert 0.0 < report.sinkage < 0.05


def roll(material, seconds=1.0, speed=2.0):
    cells_x, cells_y, res = 180, 48, 0.02
    sim = TerrainSimulator(GridGeometry(cells_x, cells_y, res), material_preset(material))
    y = cells_y * res / 2
    sim.add_body(RigidBody("wheel", RADIUS, MASS, position=(0.4, y, RADIUS), velocity=(speed, 0.0, 0.0)))
    sim.body_arrays.omega[0] = (0.0, speed / RADIUS, 0.0)  # rolling without slip
    positions = []
    for _ in range(int(seconds / sim.dt)):
        positions.append(sim.step().bodies[0].position.copy())
    # Let the trail settle and return to the grid.
    sim.place_body("wheel", (10.0, 10.0, 5.0))
    for _ in range(120):
        sim.step()
    row = int(y / res)
    track = (sim.initial_heights - sim.surface)[row - 2:row + 3, 40:110]
    return sim, np.array(positions), float(track.max(axis=0).mean())


def test_rut_depth_is_ordered_mud_sand_asphalt_and_asphalt_is_imperceptible():
    ruts = {m: roll(m)[2] for m in ("mud", "sand", "asphalt")}
    assert ruts["mud"] > ruts["sand"] > ruts["asphalt"]
    assert ruts["asphalt"] < 0.01 * RADIUS
    assert ruts["sand"] > 0.002


def test_rolling_sphere_moves_and_leaves_a_lasting_rut():
    sim, positions, rut = roll("sand")
    assert positions[-1][0] - positions[0][0] > 0.8  # still rolling after a second
    assert abs(positions[-1][1] - positions[0][1]) < 0.05
    assert rut > 0.002
    assert not sim.particles.free.any() or sim.particles.free.sum() < 50  # the trail has gone back to the grid


def test_a_pose_jump_teleports_and_dents_like_a_press_in_place():
    """A first pose 14 m from the configured start, 5 cm into sand: no 850 m/s sweep through the
    ground, the dent is the one a press made in place leaves (within 20 %)."""
    def dent(start):
        sim = TerrainSimulator(GridGeometry(600, 600, 0.02), material_preset("sand"), max_body_speed=30.0)
        sim.add_body(RigidBody("probe", RADIUS, MASS, mode="kinematic", position=start))
        report = None
        for _ in range(30):
            sim.set_body_pose("probe", (2.0, 2.0, RADIUS - 0.05))
            report = report or sim.step()
            sim.step()
        return (sim.initial_heights - sim.surface).max(), report

    jumped, first = dent((10.0, 10.0, 1.0))
    in_place, _ = dent((2.0, 2.0, RADIUS - 0.05))
    assert first.teleported == ["probe"]
    assert jumped == pytest.approx(in_place, rel=0.2)
    assert in_place == pytest.approx(0.05, rel=0.2)


def test_quaternions_normalise_without_overflow_or_underflow_and_zero_is_refused():
    from terrain_deform.core.math3d import unit_quaternion
    np.testing.assert_allclose(unit_quaternion([1e200, 1e200, 0.0, 0.0]), [0.5 ** 0.5, 0.5 ** 0.5, 0.0, 0.0])
    np.testing.assert_allclose(unit_quaternion([1.7e308, 0.0, -1.7e308, 0.0]), [0.5 ** 0.5, 0.0, -(0.5 ** 0.5), 0.0])
    for bad in ([0.0, 0.0, 0.0, 0.0], [5e-324, 0.0, 0.0, 0.0], [np.nan, 1.0, 0.0, 0.0], [np.inf, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError):
            unit_quaternion(bad)


def test_a_kinematic_pose_with_a_huge_quaternion_steps_normally():
    # Found by the interface fuzzing: |q| overflowed to inf, q / |q| became the zero quaternion
    # and every later step divided by zero.
    sim = TerrainSimulator(GridGeometry(32, 32, 0.25), material_preset("sand"))
    sim.add_body(RigidBody(name="press", radius=0.5, mass=45.0, mode="kinematic", position=(4.0, 4.0, 3.0)))
    sim.set_body_pose("press", (4.0, 4.0, 3.0), (1e200, 1e200, 0.0, 0.0))
    for _ in range(3):
        sim.step()
    np.testing.assert_allclose(np.linalg.norm(sim.body_arrays.quat[0]), 1.0)


def test_world_half_extents_bound_each_shape_tightly():
    """The broad phase's box per body: brute force over points of each shape, turned."""
    from terrain_deform.core.shapes import BOX, CYLINDER, SPHERE, world_half_extents
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        angle = rng.uniform(0, 2 * np.pi, 4000)
        rim = np.stack([0.3 * np.cos(angle), rng.choice([-0.1, 0.1], 4000), 0.3 * np.sin(angle)], axis=1)
        corners = np.array([[sx * 0.2, sy * 0.1, sz * 0.05] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        shapes = np.array([SPHERE, CYLINDER, BOX])
        dims = np.array([[0.3, 0.0, 0.0], [0.3, 0.1, 0.0], [0.2, 0.1, 0.05]])
        ext = world_half_extents(shapes, dims, np.tile(q, (3, 1)))
        np.testing.assert_allclose(ext[0], 0.3)
        np.testing.assert_allclose(ext[1], np.abs(rim @ r.T).max(axis=0), atol=2e-3)  # sampled rim
        np.testing.assert_allclose(ext[2], np.abs(corners @ r.T).max(axis=0), atol=1e-12)
        assert np.all(ext[1] >= np.abs(rim @ r.T).max(axis=0) - 1e-12)
