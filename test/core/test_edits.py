"""Terrain edits (core.edits, TerrainSimulator.modify): volumes against the shapes' closed forms
at several grids, cut and fill, refusals, and bodies and particles riding along."""
import math

import numpy as np
import pytest
from terramechanics_cases import wheel

from terrain_deform.core import GridGeometry, TerrainSimulator, material_preset
from terrain_deform.core.edits import MAX_EDIT_NODES, EditError, TerrainEdit
from terrain_deform.core.edits import EditOperation as Op
from terrain_deform.core.edits import EditShape as Shape


def _terrain(spacing, side_m=4.0):
    cells = int(round(side_m / spacing))
    return TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset("sand"))


def _volume(sim):
    area = sim.geometry.resolution ** 2
    return float(np.sum(sim.surface.astype(np.float64)) * area)


@pytest.mark.parametrize("spacing", [0.02, 0.05, 0.1])
def test_volumes_match_the_shapes_at_every_grid(spacing):
    """Dug and deposited volumes are the shapes' areas times the amount, to the grid's
    discretisation of the outline (a ring of about one node's width), and the reported volume
    is what the heights changed by."""
    cases = [
        (TerrainEdit(Op.DIG, Shape.CIRCLE, (2.0, 2.0), radius_x=0.8, amount=0.1), math.pi * 0.64 * 0.1),
        (TerrainEdit(Op.DEPOSIT, Shape.ELLIPSE, (1.5, 2.5), radius_x=0.9, radius_y=0.4, yaw=0.6, amount=0.2),
         math.pi * 0.36 * 0.2),
        (TerrainEdit(Op.DIG, Shape.POLYGON, polygon=np.array([[0.5, 0.5], [3.5, 0.5], [2.0, 1.7]]), amount=0.05),
         0.5 * 3.0 * 1.2 * 0.05),
    ]
    for edit, expected in cases:
        sim = _terrain(spacing)
        before = _volume(sim)
        result = sim.modify(edit)
        moved = result.added_m3 - result.removed_m3
        assert _volume(sim) - before == pytest.approx(moved, rel=1e-4)
        perimeter_share = 3.0 * spacing / math.sqrt(abs(expected) / edit.amount)
        assert abs(moved) == pytest.approx(expected, rel=max(0.03, perimeter_share))


def test_a_raster_sets_its_cells_and_flatten_cuts_and_fills():
    sim = _terrain(0.02)
    sim.modify(TerrainEdit(Op.DEPOSIT, Shape.CIRCLE, (1.0, 1.0), radius_x=0.5, amount=0.3))
    result = sim.modify(TerrainEdit(Op.FLATTEN, Shape.CIRCLE, (1.5, 1.0), radius_x=0.5, amount=0.1))
    assert result.removed_m3 > 0.0 and result.added_m3 > 0.0  # the pile cut, the flat ground filled
    x, y = sim.geometry.node_xy()
    inside = (x[None, :] - 1.5) ** 2 + (y[:, None] - 1.0) ** 2 <= 0.25
    np.testing.assert_allclose(sim.surface[inside], 0.1, atol=1e-6)
    design = np.linspace(-0.2, 0.2, 15)[None, :] * np.ones((10, 1))
    sim.modify(TerrainEdit(Op.SET, Shape.RASTER, (2.0, 3.0), raster=design, raster_resolution=0.1))
    row, col = int(round((3.0 + 0.5 * 0.1) / 0.02 - 0.5)), int(round((2.0 + 14 * 0.1) / 0.02 - 0.5))
    assert sim.surface[row, col] == pytest.approx(0.2, abs=1e-6)  # the raster's last column
    assert sim.surface[row, int(round(1.9 / 0.02))] == pytest.approx(0.0)  # beside it, untouched


@pytest.mark.parametrize("edit, reason", [
    (TerrainEdit(Op.DIG, Shape.CIRCLE, (1.0, 1.0), radius_x=math.nan, amount=0.1), "bad_value"),
    (TerrainEdit(Op.DIG, Shape.CIRCLE, (1.0, 1.0), radius_x=0.5, amount=-0.1), "bad_value"),
    (TerrainEdit(Op.DIG, Shape.CIRCLE, (1.0, 1.0), radius_x=1e6, amount=0.1), "bad_value"),
    (TerrainEdit(Op.FLATTEN, Shape.CIRCLE, (1.0, 1.0), radius_x=0.5, amount=math.inf), "bad_value"),
    (TerrainEdit(Op.DIG, Shape.CIRCLE, (50.0, 50.0), radius_x=0.5, amount=0.1), "off_grid"),
    (TerrainEdit(Op.DIG, Shape.POLYGON, polygon=np.array([[0.0, 0.0], [1.0, 1.0]]), amount=0.1), "bad_value"),
    (TerrainEdit(Op.SET, Shape.RASTER, (0.0, 0.0), raster=np.zeros((1, MAX_EDIT_NODES + 1), dtype=np.float32),
                 raster_resolution=0.02), "too_large"),
    (TerrainEdit(Op.SET, Shape.RASTER, (0.0, 0.0), raster=np.full((3, 3), np.nan), raster_resolution=0.02),
     "bad_value"),
])
def test_bad_edits_are_refused_and_change_nothing(edit, reason):
    sim = _terrain(0.05)
    before = sim.surface.copy()
    with pytest.raises(EditError) as refused:
        sim.modify(edit)
    assert refused.value.reason == reason
    np.testing.assert_array_equal(sim.surface, before)


def test_an_edit_waits_for_a_blast_to_settle():
    sim = _terrain(0.1, side_m=40.0)
    sim.explode((20.0, 20.0, 0.0), 1.0)
    with pytest.raises(EditError) as refused:
        sim.modify(TerrainEdit(Op.DIG, Shape.CIRCLE, (5.0, 5.0), radius_x=1.0, amount=0.1))
    assert refused.value.reason == "busy"


def test_a_wheel_standing_on_dug_ground_drops_with_it_and_its_rut_rides_along():
    """Dig 5 cm under a settled rig wheel: the static ground and the free particles of its rut
    drop alike (rest and undisturbed heights with them), the wheel falls onto the new ground and
    comes to rest 5 cm lower and a little deeper (it lands at 1 m/s), its load back to its weight."""
    sim = _terrain(0.02, side_m=1.6)
    sim.add_body(wheel(position=(0.8, 0.8, 0.3)))
    for _ in range(60):
        before = sim.step().bodies[0]
    p = sim.particles
    free = np.nonzero(p.free)[0]
    assert len(free) > 50
    state = [p.pos[free, 2].copy(), p.z_rest[free].copy(), p.z_virgin[free].copy()]
    surface = sim.surface.copy()
    sim.modify(TerrainEdit(Op.DIG, Shape.CIRCLE, (0.8, 0.8), radius_x=0.7, amount=0.05))
    p = sim.particles
    for was, now in zip(state, [p.pos[free, 2], p.z_rest[free], p.z_virgin[free]]):
        np.testing.assert_allclose(now, was - 0.05, atol=1e-6)
    np.testing.assert_allclose(sim.surface[30:50, 30:50], surface[30:50, 30:50] - 0.05, atol=1e-6)
    for _ in range(120):
        after = sim.step().bodies[0]
    drop = before.position[2] - after.position[2]
    assert 0.05 <= drop < 0.07
    assert np.all(np.isfinite(sim.surface)) and sim.surface.max() < 0.01
    assert after.force[2] == pytest.approx(before.force[2], rel=0.05)


def test_dig_and_deposit_of_the_same_volume_keep_the_soil():
    sim = _terrain(0.02)
    dug = sim.modify(TerrainEdit(Op.DIG, Shape.CIRCLE, (1.0, 1.0), radius_x=0.5, amount=0.1))
    before = _volume(sim)
    area = sim.geometry.resolution ** 2
    pile = np.full((10, 10), dug.removed_m3 / (100 * area))
    put = sim.modify(TerrainEdit(Op.DEPOSIT, Shape.RASTER, (3.01, 3.01), raster=pile, raster_resolution=0.02))
    assert put.added_m3 == pytest.approx(dug.removed_m3, rel=1e-5)
    assert _volume(sim) - before == pytest.approx(dug.removed_m3, rel=1e-4)


@pytest.mark.parametrize("shape", [Shape.CIRCLE, Shape.ELLIPSE, Shape.POLYGON, Shape.RASTER])
@pytest.mark.parametrize("far", [1e308, -1e308, 3.4e38])
def test_an_edit_placed_near_the_largest_float_is_refused_off_the_grid(shape, far):
    """Found by the node's fuzz: a centre of 1e308 m made the shape's bounds inf and their node
    index an OverflowError instead of a refusal."""
    sim = TerrainSimulator(GridGeometry(32, 32, 0.25), material_preset("sand"))
    polygon = np.array([[far, 1.0], [far, 2.0], [far * 0.5, 2.0]]) if shape == Shape.POLYGON else None
    edit = TerrainEdit(Op.DIG, shape, centre=(far, 4.0), radius_x=1.0, radius_y=0.5, amount=0.1,
                       polygon=polygon, raster=np.ones((3, 3)) if shape == Shape.RASTER else None,
                       raster_resolution=0.25)
    with pytest.raises(EditError) as refused:
        sim.modify(edit)
    assert refused.value.reason == "off_grid"
    assert np.array_equal(sim.surface, sim.initial_heights)
