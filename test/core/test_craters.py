"""Craters emerge from the particle dynamics: eq. 10's width, a soil-like depth, material and
height-of-burst dependence, and bodies pushed away."""
import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.explosion import crater_width
from terrain_deform.core.measure import apparent_crater

CELLS = 64


def settle_crater(tnt_kg, material="sand", height=0.0, cells=CELLS, spacing=None, max_steps=400):
    width_eq10 = crater_width(tnt_kg / 1000.0)
    if spacing is None:
        spacing = 2.0 * width_eq10 / cells  # the crater spans half the grid
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material))
    centre = np.array([cells * spacing / 2, cells * spacing / 2, height])
    predicted = sim.explode(centre, tnt_kg)
    for _ in range(max_steps):
        sim.step()
        if not sim.blasts:
            break
    for _ in range(30):  # a little settling after the pressure is gone
        sim.step()
    return sim, centre, predicted


def apparent_size(sim, tolerance):
    """(apparent diameter, depth, (row, col) of the deepest point) of the crater in sim."""
    size = apparent_crater(sim.surface - sim.initial_heights, sim.geometry.resolution, tolerance)
    return size.width, size.depth, (size.row, size.col)


@pytest.mark.parametrize("tnt_kg", [1.0, 1000.0, 5.0e6])
def test_crater_width_follows_eq10_within_15_percent(tnt_kg):
    sim, centre, _ = settle_crater(tnt_kg)
    w_eq10 = crater_width(tnt_kg / 1000.0)
    width, depth, (r, c) = apparent_size(sim, 0.01 * w_eq10)
    assert width == pytest.approx(w_eq10, rel=0.15)
    # Soil craters are about a quarter as deep as they are wide.
    assert 0.15 <= depth / width <= 0.4
    # The deepest point lies under the charge.
    xs, ys = sim.geometry.node_xy()
    assert abs(xs[c] - centre[0]) <= 2 * sim.geometry.resolution
    assert abs(ys[r] - centre[1]) <= 2 * sim.geometry.resolution
    assert np.all(np.isfinite(sim.surface))


def test_crater_stays_after_the_particles_settle():
    sim, _, _ = settle_crater(1000.0, max_steps=400)
    for _ in range(600):
        sim.step()
        if not sim.particles.free.any():
            break
    assert not sim.particles.free.any()  # the damped system has come to rest and returned to the grid
    width, depth, _ = apparent_size(sim, 0.0713)
    assert width > 6.0 and depth > 1.0
    # What the grid holds after write-back is the crater, not a spring-back.
    assert (sim.initial_heights - sim.heights).max() > 1.0


def test_crater_depends_on_material():
    spacing = 2.0 * crater_width(1.0) / CELLS * 1.6  # room for the wider mud crater
    sizes = {}
    for material in ("mud", "sand", "asphalt"):
        sim, _, _ = settle_crater(1000.0, material, spacing=spacing)
        sizes[material] = apparent_size(sim, 0.05)
    assert sizes["mud"][0] > 1.2 * sizes["sand"][0]
    assert sizes["mud"][1] > sizes["sand"][1]
    assert sizes["asphalt"][0] < 0.5 * sizes["sand"][0]


def test_charge_high_above_ground_makes_smaller_crater_or_none():
    w_surface = apparent_size(settle_crater(1000.0)[0], 0.07)[0]
    w_low = apparent_size(settle_crater(1000.0, height=1.0)[0], 0.07)[0]
    sim_high, _, predicted = settle_crater(1000.0, height=4.0)
    assert w_low < w_surface
    assert predicted == (0.0, 0.0)
    assert np.abs(sim_high.surface - sim_high.initial_heights).max() < 0.07


def test_blast_pushes_nearby_bodies_away():
    sim = TerrainSimulator(GridGeometry(64, 64, 0.25), material_preset("sand"))
    sim.add_body(RigidBody("near", 0.3, 45.0, position=(12.0, 8.0, 0.3)))
    sim.add_body(RigidBody("shielded", 0.3, 45.0, position=(4.0, 8.0, 0.3), blast_exposure=0.0))
    sim.explode((8.0, 8.0, 0.0), 1000.0)
    report = sim.step()
    near, shielded = report.bodies
    assert near.velocity[0] > 1.0  # away from the charge, along +x
    assert near.blast_impulse[0] > 0.0
    assert abs(shielded.velocity[0]) < 0.1


def test_two_equal_charges_far_apart_both_end_without_a_failed_step():
    # Found by the interface fuzzing: ending one of two blasts of the same mass compared their
    # records field by field, position arrays included, and every later step raised.
    from terrain_deform.core import GridGeometry, TerrainSimulator, material_preset
    sim = TerrainSimulator(GridGeometry(64, 64, 0.25), material_preset("sand"))
    sim.explode((3.0, 3.0, 0.0), 1.0)
    sim.explode((13.0, 13.0, -0.5), 1.0)  # buried: its patch ends first
    for _ in range(600):
        sim.step()
        if sim.settled:
            break
    assert sim.settled and not sim.blasts


def test_a_charge_too_far_off_the_terrain_to_reach_it_leaves_nothing_in_progress():
    """A charge whose blast cannot reach the grid has no patch, and nothing waits on it: the
    terrain settles and takes edits (it used to stay in progress for ever)."""
    from terrain_deform.core.edits import EditOperation, EditShape, TerrainEdit
    sim = TerrainSimulator(GridGeometry(32, 32, 0.25), material_preset("sand"))
    sim.explode((5000.0, 5000.0, 0.0), 1.0)
    for _ in range(3):
        report = sim.step()
    assert report.changed_box is None and not sim.blasts and sim.settled
    sim.modify(TerrainEdit(EditOperation.DIG, EditShape.CIRCLE, centre=(4.0, 4.0), radius_x=1.0, amount=0.1))
