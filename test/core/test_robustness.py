"""No input makes the heights or the bodies non-finite, and bad input is refused."""
import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.scenes import run_paper_scene


def test_thousands_of_random_poses_and_explosions_stay_finite():
    rng = np.random.default_rng(11)
    g = GridGeometry(40, 40, 0.05)
    sim = TerrainSimulator(g, material_preset("mud"))
    for k in range(3):
        sim.add_body(RigidBody(f"k{k}", 0.15, 20.0, mode="kinematic", position=(1.0, 1.0, 0.2)))
    sim.add_body(RigidBody("d", 0.1, 5.0, position=(1.0, 1.0, 0.5)))
    poses = 0
    for step in range(400):
        for k in range(3):
            # Anywhere from deep underground to far away, including wild jumps.
            p = rng.uniform([-1.0, -1.0, -1.0], [3.0, 3.0, 1.0]) * (10.0 if rng.random() < 0.05 else 1.0)
            sim.set_body_pose(f"k{k}", p)
            poses += 1
        if rng.random() < 0.1:
            sim.explode(rng.uniform([-0.5, -0.5, -0.3], [2.5, 2.5, 1.0]), float(10 ** rng.uniform(-3, 0.5)))
        report = sim.step()
        assert np.all(np.isfinite(sim.surface)), f"non-finite surface at step {step}"
        for body in report.bodies:
            assert np.all(np.isfinite(body.position)) and np.all(np.isfinite(body.force))
    assert poses >= 1000
    assert np.all(np.isfinite(sim.heights))


@pytest.mark.parametrize("bad", [
    dict(position=(np.nan, 0, 0), tnt_mass_kg=1.0), dict(position=(0, 0, 0), tnt_mass_kg=0.0),
    dict(position=(0, 0, 0), tnt_mass_kg=-1.0), dict(position=(0, 0, 0), tnt_mass_kg=np.inf),
    dict(position=(0, 0), tnt_mass_kg=1.0)])
def test_bad_explosions_are_refused(bad):
    sim = TerrainSimulator(GridGeometry(8, 8, 0.1), material_preset("sand"))
    with pytest.raises(ValueError):
        sim.explode(bad["position"], bad["tnt_mass_kg"])


def test_bad_bodies_and_poses_are_refused():
    with pytest.raises(ValueError):
        RigidBody("x", -1.0, 1.0)
    with pytest.raises(ValueError):
        RigidBody("x", 1.0, 1.0, mode="flying")
    with pytest.raises(ValueError):
        RigidBody("a/b", 1.0, 1.0)
    sim = TerrainSimulator(GridGeometry(8, 8, 0.1), material_preset("sand"))
    sim.add_body(RigidBody("k", 0.1, 1.0, mode="kinematic"))
    sim.add_body(RigidBody("d", 0.1, 1.0))
    with pytest.raises(ValueError):
        sim.set_body_pose("k", (np.inf, 0.0, 0.0))
    with pytest.raises(ValueError):
        sim.set_body_pose("d", (0.0, 0.0, 0.0))  # dynamic bodies are integrated
    with pytest.raises(KeyError):
        sim.set_body_pose("nobody", (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        sim.add_body(RigidBody("k", 0.1, 1.0))
    with pytest.raises(ValueError):
        TerrainSimulator(GridGeometry(8, 8, 0.1), material_preset("sand"), dt=1.0)
    with pytest.raises(ValueError):
        material_preset("cheese")
    with pytest.raises(ValueError):
        material_preset("sand", bearing_capacity=-5.0)


def test_paper_scene_crater_changes_the_spheres_heading():
    plain = run_paper_scene(8.0, with_bomb=False)
    bombed = run_paper_scene(8.0, with_bomb=True)
    assert bombed.detonated_at is not None and 2.0 < bombed.detonated_at < 5.0
    late = slice(300, 479)
    change = bombed.heading_deg(late.start, late.stop) - plain.heading_deg(late.start, late.stop)
    assert abs(change) > 10.0
    # Identical until the blast: the bomb alone does not touch the sphere.
    n = int(bombed.detonated_at / bombed.sim.dt) - 1
    np.testing.assert_allclose(bombed.sphere[n], plain.sphere[n], atol=1e-9)
    # The crater is the paper's 5000 t crater: about 122 m across on a 288 m x 312 m terrain.
    assert bombed.predicted_width == pytest.approx(121.96, rel=0.02)
    assert bombed.sim.geometry.triangle_count == 2808
    assert (bombed.sim.initial_heights - bombed.sim.surface).max() > 15.0


def test_a_charge_below_a_milligram_is_refused():
    from terrain_deform.shell.input_guard import InputGuard
    from terrain_deform.shell.settings import Limits
    g = GridGeometry(20, 20, 0.1)
    sim = TerrainSimulator(g, material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.2, 5.0, position=(1.0, 1.0, 0.2)))
    for mass in (5e-324, 1e-9):  # a denormal mass made eq. 13's radius a division by zero
        with pytest.raises(ValueError):
            sim.explode((1.0, 1.0, 0.0), mass)
        guard = InputGuard(g, "map", Limits())
        assert guard.check_explosion("map", (1.0, 1.0, 0.0), mass, 0.0) == "mass_below_limit"
    sim.explode((1.0, 1.0, 0.0), 1e-6)  # a milligram detonates
    assert np.isfinite(sim.step().time) and np.all(np.isfinite(sim.surface))
