"""A world larger than the grid (core.world): the window follows the bodies, the ground it leaves
is kept by tile and comes back as it was, untouched ground costs nothing, a wheel rolls on across
the window's moves as on one grid, an elevation model is read as the window moves."""
import contextlib
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.edits import EditOperation, EditShape, TerrainEdit
from terrain_deform.core.world import MAX_WORLD_NODES_PER_SIDE, ElevationBase, TiledWorld, WorldExtent

RADIUS, WIDTH, MASS, SPEED = 0.3, 0.2, 50.0, 1.0  # core.scenes' rig wheel


def _wheel(sim, x, y):
    """A rig wheel at (x, y), rolling along +x at SPEED without slip, set on the ground."""
    sim.add_body(RigidBody("wheel", RADIUS, MASS, mode="rig", shape="cylinder", width=WIDTH,
                           position=(x, y, RADIUS)))
    sim.place_body("wheel", (x, y, RADIUS), (SPEED, 0.0, 0.0), angular_velocity=(0.0, SPEED / RADIUS, 0.0))


def _world(size=MAX_WORLD_NODES_PER_SIDE, window=256, tile=64, centre=(20.0, 20.0), **options):
    return TiledWorld(WorldExtent(size, size, 0.02), material_preset("sand"), window_nodes=window, tile_nodes=tile,
                      centre=centre, **options)


def test_a_world_a_million_nodes_a_side_holds_its_window_and_the_tiles_a_wheel_touched():
    world = _world()  # 21 km square at 2 cm: 4 TB dense
    g = world.sim.geometry
    _wheel(world.sim, g.origin_x + 1.5, g.origin_y + 2.56)
    for _ in range(int(round(12.0 / SPEED / world.sim.dt))):  # 12 m: the 5.12 m window moves on
        report = world.step()
    assert world.moves >= 3
    x_wheel = float(world.sim.body_arrays.pos[0, 0])
    # Only the tiles along the rut are kept (1.28 m tiles; the rut is 0.2 m wide), 8 B a node.
    travelled_tiles = (x_wheel - (g.origin_x + 1.5)) / (64 * 0.02)
    assert 0 < len(world.store.tiles) <= 2 * (travelled_tiles + 2)
    assert world.store.nbytes == len(world.store.tiles) * 64 * 64 * 8
    assert world.memory_bytes < world.sim.memory_bytes + 2e6
    # Behind the window the rut is read from the store, as deep as the wheel sinks; far away the base.
    behind = g.origin_x + 3.0
    assert behind < world.sim.geometry.origin_x
    z, valid = world.heights_at([behind, behind, 1.0e4], [g.origin_y + 2.56, g.origin_y + 3.2, 1.0e4])
    assert valid.all()
    assert -z[0] == pytest.approx(report.bodies[0].sinkage, rel=0.25) and z[0] < -0.005
    assert z[1] == 0.0 and z[2] == 0.0
    assert not world.heights_at([-1.0, 1e9], [0.0, 0.0])[1].any()


def test_a_wheel_rolls_on_across_the_windows_moves_as_on_one_grid():
    """The same wheel over 8 m on a 5.12 m window that moves four times, and on one 10 m grid:
    its sinkage step by step (20 mm) and the rut it leaves agree to 1 mm (measured 0.4 mm; a grid
    of another shape alone, whose particles are summed in another order, differs by 0.2 mm)."""
    world = _world(size=4096, centre=(3.0, 3.0))
    g = world.sim.geometry
    start = (g.origin_x + 1.5, g.origin_y + 2.56)
    _wheel(world.sim, *start)
    dense = TerrainSimulator(GridGeometry(512, 256, 0.02, g.origin_x, g.origin_y), material_preset("sand"))
    _wheel(dense, *start)
    steps = int(round(8.0 / SPEED / dense.dt))
    sink_world, sink_dense = [], []
    for _ in range(steps):
        sink_world.append(world.step().bodies[0].sinkage)
        sink_dense.append(dense.step().bodies[0].sinkage)
    assert world.moves >= 4
    assert np.max(np.abs(np.array(sink_world) - np.array(sink_dense))) < 1e-3
    xs = np.linspace(start[0] + 0.5, start[0] + 6.0, 50)
    ys = np.full_like(xs, start[1])
    assert np.max(np.abs(world.heights_at(xs, ys)[0] - dense.heights_at(xs, ys)[0])) < 1e-3


def _dig(world, x, y, depth=0.1):
    return world.modify(TerrainEdit(EditOperation.DIG, EditShape.CIRCLE, (x, y), amount=depth, radius_x=0.3))


def test_ground_the_window_leaves_comes_back_as_it_was_and_ground_back_at_its_base_is_dropped():
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    x, y = g.origin_x + 2.0, g.origin_y + 2.0
    _dig(world, x, y)
    held = np.array(world.sim.heights, dtype=np.float32)
    assert world.move_to((x + 30.0, y))  # far off: the dig leaves the window
    assert 0 < len(world.store.tiles) <= 4
    z = world.heights_at([x, x + 0.2, x + 1.0], [y, y, y])[0]
    assert z[0] == pytest.approx(-0.1, abs=1e-6) and z[1] == pytest.approx(-0.1, abs=1e-6) and z[2] == 0.0
    assert world.move_to((x + 0.56, y + 0.56))  # back: the same window as before
    assert world.sim.geometry == g
    np.testing.assert_array_equal(np.array(world.sim.heights), held)
    # Filled back to the base, the tiles are dropped when the window leaves them.
    world.sim.modify(TerrainEdit(EditOperation.SET, EditShape.CIRCLE, (x, y), amount=0.0, radius_x=0.5))
    assert world.move_to((x + 30.0, y))
    assert world.store.tiles == {}


def test_reset_brings_the_whole_world_back_to_its_base():
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    _dig(world, g.origin_x + 2.0, g.origin_y + 2.0)
    world.move_to((g.origin_x + 30.0, g.origin_y + 2.0))
    _dig(world, world.sim.geometry.origin_x + 2.0, world.sim.geometry.origin_y + 2.0)
    world.reset()
    assert world.store.tiles == {}
    assert not np.any(world.sim.heights)
    assert world.heights_at([g.origin_x + 2.0], [g.origin_y + 2.0])[0][0] == 0.0


def test_the_window_waits_for_a_blast_to_settle_and_for_moving_soil_to_rest():
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    world.sim.explode((g.origin_x + 2.56, g.origin_y + 2.56, 0.0), 0.05)
    world.sim.step()
    assert world.sim.patches and not world.move_to((g.origin_x + 30.0, g.origin_y))
    while world.sim.patches:
        world.sim.step()
    crater = np.array(world.sim.heights, dtype=np.float32)
    assert crater.min() < -0.03
    assert world.move_to((g.origin_x + 30.0, g.origin_y))
    assert world.move_to((g.origin_x + 2.56, g.origin_y + 2.56))
    np.testing.assert_array_equal(np.array(world.sim.heights), crater)


def test_a_window_over_an_elevation_model_reads_it_as_it_moves(tmp_path):
    pytest.importorskip("rasterio")
    from elevation_cases import EAST, NORTH, plane, write_dem
    path = write_dem(tmp_path / "plane.tif", plane(120, 120))  # 120 m square at 1 m
    # The terrain frame's origin at the raster's south-west corner; 2 cm nodes, 10.24 m windows.
    world = TiledWorld(WorldExtent(5000, 5000, 0.02), material_preset("sand"),
                       base=ElevationBase(path, offset=(EAST, NORTH - 120.0)), window_nodes=512, tile_nodes=128,
                       centre=(20.0, 20.0))

    def expected(x, y):  # the plane at terrain (x, y): E' = x, N' = y from the south-west corner
        return 100.0 + 0.02 * x - 0.01 * y

    xs, ys = world.sim.soil.node_x, world.sim.soil.node_y
    inner = np.s_[60:-60, 60:-60]  # nodes more than half a raster cell in from the raster's edge
    np.testing.assert_allclose(np.array(world.sim.heights), expected(xs[None, :], ys[:, None]), atol=2e-3)
    assert world.move_to((60.0, 70.0))
    xs, ys = world.sim.soil.node_x, world.sim.soil.node_y
    np.testing.assert_allclose(np.array(world.sim.heights)[inner], expected(xs[None, :], ys[:, None])[inner],
                               atol=2e-3)
    z = world.heights_at([10.0, 100.0], [10.0, 30.0])[0]
    np.testing.assert_allclose(z, expected(np.array([10.0, 100.0]), np.array([10.0, 30.0])), atol=2e-3)


def test_a_world_on_an_elevation_model_refuses_a_start_over_its_nodata(tmp_path):
    pytest.importorskip("rasterio")
    from elevation_cases import EAST, NORTH, plane, write_dem

    from terrain_deform.core.elevation import ElevationError
    values = plane(120, 120)
    values[50:70, 50:70] = -9999.0  # a hole 20 m square in the middle
    path = write_dem(tmp_path / "hole.tif", values, nodata=-9999.0)
    for start, refused in (((60.0, 60.0), True), ((20.0, 20.0), False)):
        base = ElevationBase(path, offset=(EAST, NORTH - 120.0), keep_xy=[start])
        if refused:
            with pytest.raises(ElevationError, match="no data under the start"):
                TiledWorld(WorldExtent(5000, 5000, 0.02), material_preset("sand"), base=base, window_nodes=512,
                           tile_nodes=128, centre=start)
        else:
            world = TiledWorld(WorldExtent(5000, 5000, 0.02), material_preset("sand"), base=base, window_nodes=512,
                               tile_nodes=128, centre=start)
            assert np.all(np.isfinite(np.array(world.sim.heights)))


@pytest.mark.parametrize("bad", [dict(window=100), dict(window=128, tile=64 + 1), dict(window=64, tile=64),
                                 dict(size=200, window=256)])
def test_a_window_that_does_not_tile_or_fit_is_refused(bad):
    with pytest.raises(ValueError):
        _world(**bad)
    with pytest.raises(ValueError):
        WorldExtent(MAX_WORLD_NODES_PER_SIDE + 1, 10, 0.02)
    assert math.isfinite(MAX_WORLD_NODES_PER_SIDE)


def test_a_saved_world_loads_back_and_a_save_writes_only_what_changed_since_the_last(tmp_path):
    pytest.importorskip("zarr")
    from terrain_deform.core.world_maps import MAX_LAYERS, load_world, save_world
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    x, y = g.origin_x + 2.0, g.origin_y + 2.0
    _dig(world, x, y)
    world.move_to((x + 30.0, y))  # the dig in the store, the window elsewhere
    far = world.sim.geometry
    _dig(world, far.origin_x + 0.64, far.origin_y + 0.64, depth=0.05)  # inside one 1.28 m tile
    _, state = save_world(tmp_path / "w", world, "map", "sand", 1.5)
    first = state.layers[-1]
    assert len(first["tiles"]) == 2  # the dig's tile (kept) and the window's dug tile
    # Nothing changed: the next save writes no tile and adds no layer; a new dig: only its tile.
    _, state = save_world(tmp_path / "w", world, "map", "sand", 2.0, state)
    assert len(state.layers) == 1
    _dig(world, far.origin_x + 4.48, far.origin_y + 4.48, depth=0.02)
    _, state = save_world(tmp_path / "w", world, "map", "sand", 2.5, state)
    assert len(state.layers[-1]["tiles"]) == 1 and len(state.layers) == 2
    expected = {key: (h.copy(), d.copy()) for key, (h, d, base) in world.window_tiles().items()
                if not (np.array_equal(h, base) and not d.any())}
    expected.update({k: v for k, v in world.store.tiles.items() if k not in expected})
    # Into a fresh world of the same shape: the same tiles, and the window shows them.
    other = _world(size=8192, centre=(40.0, 40.0))
    loaded = load_world(tmp_path / "w", other)
    assert loaded.sim_time_s == 2.5 and set(loaded.tiles) == set(expected)
    for key, (h, d) in expected.items():
        np.testing.assert_array_equal(loaded.tiles[key][0], h)
        np.testing.assert_array_equal(loaded.tiles[key][1], d)
    other.replace_ground(loaded.tiles)
    assert other.heights_at([x], [y])[0][0] == pytest.approx(-0.1, abs=1e-6)
    other.move_to((x + 30.0, y))
    np.testing.assert_array_equal(np.array(other.sim.heights), np.array(world.sim.heights))
    # Past MAX_LAYERS a save writes every kept tile as one layer.
    for k in range(MAX_LAYERS):
        _dig(world, far.origin_x + 1.0 + 0.05 * (k % 40), far.origin_y + 2.5, depth=0.01)
        _, state = save_world(tmp_path / "w", world, "map", "sand", 3.0 + k, state)
    assert len(state.layers) < MAX_LAYERS
    assert len(list((tmp_path / "w" / "tiles.zarr").glob("layer-*"))) == sum(1 for a in state.layers if a["name"])
    assert set(map(tuple, (k for a in state.layers for k in a["tiles"]))) >= set(world.store.tiles)


def test_a_saved_world_that_does_not_fit_or_is_damaged_is_refused(tmp_path):
    pytest.importorskip("zarr")
    from terrain_deform.core.persistence import MapError
    from terrain_deform.core.world_maps import load_world, save_world
    world = _world(size=8192, centre=(40.0, 40.0))
    _dig(world, world.sim.geometry.origin_x + 2.0, world.sim.geometry.origin_y + 2.0)
    save_world(tmp_path / "w", world, "map", "sand", 1.0)
    with pytest.raises(MapError, match="world of"):
        load_world(tmp_path / "w", _world(size=4096, centre=(40.0, 40.0)))
    chunk = next(p for p in (tmp_path / "w" / "tiles.zarr").rglob("*") if p.is_file() and p.parent.name.isdigit())
    chunk.write_bytes(chunk.read_bytes()[:-3] + b"xyz")
    with pytest.raises(MapError):
        load_world(tmp_path / "w", world)
    (tmp_path / "w" / "world.json").write_text("{")
    with pytest.raises(MapError):
        load_world(tmp_path / "w", world)


def test_an_edit_works_anywhere_in_the_world_across_the_windows_edge_too():
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    far = (g.origin_x + 60.0, g.origin_y + 3.0)
    result = _dig(world, *far)  # far outside the window: on the tiles
    assert result.box is None and result.removed_m3 == pytest.approx(math.pi * 0.09 * 0.1, rel=0.05)
    assert world.heights_at([far[0]], [far[1]])[0][0] == pytest.approx(-0.1, abs=1e-6)
    assert np.all(np.array(world.sim.heights) == 0.0)
    # Across the window's edge: the part inside changes the window, the rest the tiles, as one dig.
    edge = (g.origin_x + g.extent_x, g.origin_y + 2.0)
    result = _dig(world, *edge)
    assert result.box is not None and result.removed_m3 == pytest.approx(math.pi * 0.09 * 0.1, rel=0.05)
    xs = np.array([edge[0] - 0.15, edge[0] + 0.15])
    np.testing.assert_allclose(world.heights_at(xs, np.full(2, edge[1]))[0], -0.1, atol=1e-6)
    # The dug far place comes into the window as it was.
    world.move_to(far)
    assert world.sim.heights_at(np.array([far[0]]), np.array([far[1]]))[0][0] == pytest.approx(-0.1, abs=1e-6)
    from terrain_deform.core.edits import EditError
    with pytest.raises(EditError):
        _dig(world, 1.0e7, 1.0e7)


def test_a_charge_anywhere_in_the_world_leaves_its_crater_there():
    world = _world(size=8192, centre=(40.0, 40.0))
    g = world.sim.geometry
    far = (g.origin_x + 60.0, g.origin_y + 3.0, 0.0)
    width, _ = world.explode(far, 0.2)
    assert len(world.sites) == 1 and not world.sim.patches  # beside the window, on a grid of its own
    assert world.move_to((far[0], far[1])) is False  # the window waits for the blast's ground
    while world.sites:
        world.step()
    assert world.heights_at([far[0]], [far[1]])[0][0] < -0.05  # the crater, kept in the store
    # The same charge in a window of its own: the same crater.
    alone = _world(size=8192, centre=(far[0], far[1]))
    alone.sim.explode(far, 0.2)
    while alone.sim.patches or alone.sim.queued or np.any(alone.sim.soil.particles.free):
        alone.sim.step()
    assert world.move_to((far[0], far[1]))
    np.testing.assert_allclose(np.array(world.sim.heights), np.array(alone.sim.heights), atol=1e-6)
    # A charge inside the window goes off there; one whose crater would straddle its edge is refused.
    world.explode((world.sim.geometry.origin_x + 2.56, world.sim.geometry.origin_y + 2.56, 0.0), 0.05)
    assert world.sim.queued and not world.sites
    edge = world.sim.geometry
    with pytest.raises(ValueError, match="straddle"):
        world.explode((edge.origin_x + edge.extent_x + 0.2, edge.origin_y + 2.56, 0.0), 0.2)


def test_bad_charges_and_too_many_blast_sites_are_refused_and_the_world_goes_on():
    from terrain_deform.core.world import MAX_BLAST_SITES
    world = _world(size=8192, centre=(40.0, 40.0))
    for position, kg in (((60.0, 60.0, 0.0), -1.0), ((60.0, 60.0, 0.0), math.nan), ((math.inf, 0.0, 0.0), 1.0),
                         ((1.0e9, 1.0e9, 0.0), 1.0)):
        with pytest.raises(ValueError):
            world.explode(position, kg)
    for k in range(MAX_BLAST_SITES):
        world.explode((60.0 + 5.0 * k, 100.0, 0.0), 0.05)
    with pytest.raises(ValueError, match="settling"):
        world.explode((60.0, 120.0, 0.0), 0.05)
    while world.sites:
        world.step()
    assert np.isfinite(np.array(world.sim.heights)).all() and len(world.store.tiles) >= MAX_BLAST_SITES


def test_edits_charges_and_queries_of_any_value_anywhere_are_refused_with_a_reason_or_applied():
    """Every operation and shape, and charges of five masses, at a grid of positions in and out of
    the window and the world (the edges, ±1e9, ±1e308, NaN, inf): an EditError or ValueError,
    or applied; the heights finite after."""
    import itertools

    from terrain_deform.core.edits import EditError
    world = _world(size=8192, window=256, tile=64, centre=(40.0, 40.0))
    values = [0.0, 1.0, -1.0, 40.0, 100.0, 1e9, -1e9, 1e308, -1e308, math.nan, math.inf, -math.inf, 163.8, 163.84]
    for x, y in itertools.product(values, values):
        z, valid = world.heights_at([x], [y])
        assert z.shape == (1,) and (np.isfinite(z[0]) if valid[0] else np.isnan(z[0]))
        for shape, operation in itertools.product(EditShape, EditOperation):
            polygon = np.array([[x, y], [x + 1.0, y], [x, y + 1.0]]) if shape == EditShape.POLYGON else None
            raster = np.full((3, 3), 0.01) if shape == EditShape.RASTER else None
            with contextlib.suppress(EditError):
                world.modify(TerrainEdit(operation, shape, (x, y), radius_x=0.3, radius_y=0.2, amount=0.05,
                                         polygon=polygon, raster=raster, raster_resolution=0.02))
        for kg in (0.01, 1.0, math.nan, -1.0, 1e12):
            with contextlib.suppress(ValueError):
                world.explode((x, y, 0.0), kg)
    for _ in range(5):
        world.step()
    assert np.isfinite(np.array(world.sim.heights)).all()
    assert all(np.isfinite(h).all() for h, _ in world.store.tiles.values())
