"""Craters that hold at every resolution and in every material (docs/MODEL.md, "Craters at any
resolution", "Craters by material", "Where the crater's soil goes")."""
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.measure import apparent_crater, crater_scene, reference_crater_width

pytestmark = pytest.mark.slow  # physics at the scales users run: make test, not make check

MATERIALS = ("mud", "sand", "wheat_field", "asphalt")
CHARGES_KG = (1.0, 1000.0, 1.0e5, 5.0e6)


def settle(tnt_kg, material, cells_across, max_steps=3000):
    """Detonate at the centre of a grid with `cells_across` cells over the reference width, and
    step until the blast has ended and its soil has settled."""
    sim, centre, width = crater_scene(tnt_kg, material, cells_across)
    for _ in range(max_steps):
        sim.step()
        if not sim.blasts:
            break
    assert not sim.blasts, "the blast never settled"
    return sim, centre, width


def crater_figures(sim, centre, width):
    g = sim.geometry
    change = sim.surface - sim.initial_heights
    size = apparent_crater(change, g.resolution, 0.01 * width)
    xs, ys = g.node_xy()
    gx, gy = np.meshgrid(xs, ys)
    r = np.hypot(gx - centre[0], gy - centre[1])
    slope = max(np.abs(np.diff(sim.surface, axis=0)).max(), np.abs(np.diff(sim.surface, axis=1)).max())
    return dict(width=size.width, depth=size.depth, deepest=(xs[size.col], ys[size.row]), change=change,
                r=r, rise=float(change.max()), slope_deg=math.degrees(math.atan(slope / g.resolution)))


def check_bands(figures, centre, width, material):
    assert figures["width"] == pytest.approx(width, rel=0.15)
    assert 0.15 <= figures["depth"] / figures["width"] <= 0.4
    assert math.dist(figures["deepest"], centre[:2]) <= 0.05 * width
    # Nothing rises above what the rim allows, and nothing changes far from the charge.
    assert figures["rise"] <= 0.35 * figures["depth"]
    far = figures["r"] > 0.75 * width
    assert np.abs(figures["change"][far]).max() <= 0.01 * width
    assert figures["slope_deg"] <= material_preset(material).angle_of_repose_deg + 0.5


@pytest.mark.parametrize("material", MATERIALS)
@pytest.mark.parametrize("tnt_kg", CHARGES_KG)
def test_crater_bands_at_coarse_and_robot_resolution(tnt_kg, material):
    """16 cells across W (the terrain's own particles) and 400 (a blast patch at W/48)."""
    sizes = []
    for cells in (16, 400):
        sim, centre, width = settle(tnt_kg, material, cells)
        figures = crater_figures(sim, centre, width)
        check_bands(figures, centre, width, material)
        sizes.append((figures["width"], figures["depth"]))
    (w16, d16), (w400, d400) = sizes
    assert w400 == pytest.approx(w16, rel=0.10)
    assert d400 == pytest.approx(d16, rel=0.10)


def test_crater_converges_with_resolution():
    """One charge at four resolutions: width and depth agree within 10 %."""
    figures = []
    for cells in (20, 48, 143, 356):  # 356: 1 t at 2 cm
        sim, centre, width = settle(1000.0, "sand", cells)
        figures.append(crater_figures(sim, centre, width))
        check_bands(figures[-1], centre, width, "sand")
    widths = np.array([f["width"] for f in figures])
    depths = np.array([f["depth"] for f in figures])
    assert widths.max() / widths.min() <= 1.10
    assert depths.max() / depths.min() <= 1.10


def test_materials_crater_as_the_tables_say():
    """1 t surface bursts: asphalt 0.35-0.7 of sand's width, mud 1.1-1.7, wheat field between."""
    widths = {}
    for material in MATERIALS:
        sim, centre, width = settle(1000.0, material, 40)
        widths[material] = crater_figures(sim, centre, width)["width"]
    assert 0.35 <= widths["asphalt"] / widths["sand"] <= 0.7
    assert 1.1 <= widths["mud"] / widths["sand"] <= 1.7
    assert widths["sand"] < widths["wheat_field"] < widths["mud"]


def test_the_craters_soil_becomes_rim_and_blanket_less_compaction():
    sim, centre, width = settle(1000.0, "sand", 64)
    patch_volumes = sim.last_crater_volumes
    crater, ejecta = patch_volumes
    compaction = material_preset("sand").compaction_fraction
    assert ejecta == pytest.approx((1.0 - compaction) * crater, rel=1e-9)
    figures = crater_figures(sim, centre, width)
    change, r, h = figures["change"], figures["r"], sim.geometry.resolution
    # Volume balance: the terrain lost the compacted share of the crater, no more, no less.
    assert change.sum() * h * h == pytest.approx(-compaction * crater, rel=0.01)
    # The rim crest: 10-35 % of the depth above the ground, 1.0-1.5 radii out; the blanket thins.
    radius = 0.5 * figures["width"]
    bins = np.arange(0.0, 2.0 * radius, h)
    profile = np.array([change[(r >= a) & (r < a + h)].mean() for a in bins])
    crest = int(np.argmax(profile))
    assert 0.10 <= profile[crest] / figures["depth"] <= 0.35
    assert 1.0 <= bins[crest] / radius <= 1.5
    outer = profile[crest:]
    assert np.all(np.diff(outer[outer > 1e-4 * width]) <= 1e-9)


def test_a_salvo_leaves_a_continuous_trench_as_deep_as_one_crater():
    """Ten 50 kg charges 1 m apart within 2 s: every charge acts and their fields superpose."""
    spacing = 0.05
    n_x, n_y = 400, 160
    line_y = n_y * spacing / 2
    single = TerrainSimulator(GridGeometry(n_y, n_y, spacing), material_preset("sand"))
    single.explode((n_y * spacing / 2, line_y, 0.0), 50.0)
    while True:
        single.step()
        if not single.blasts:
            break
    single_depth = -(single.surface - single.initial_heights).min()
    sim = TerrainSimulator(GridGeometry(n_x, n_y, spacing), material_preset("sand"))
    xs = 5.5 + np.arange(10) * 1.0
    for x in xs:
        sim.explode((x, line_y, 0.0), 50.0)
        for _ in range(12):  # 0.2 s apart
            sim.step()
    while sim.blasts:
        sim.step()
    change = sim.surface - sim.initial_heights
    row = int(line_y / spacing)
    cols = np.arange(int(xs[0] / spacing), int(xs[-1] / spacing) + 1)
    along = change[row, cols]
    assert np.all(along < -0.25 * single_depth)  # continuous: no sill between the charges
    middle = change[:, int(0.5 * (xs[4] + xs[5]) / spacing)]
    assert -middle.min() == pytest.approx(single_depth, rel=0.25)


def test_a_resting_body_falls_into_a_new_crater_and_rests_on_its_floor():
    spacing = 0.05
    sim = TerrainSimulator(GridGeometry(200, 200, spacing), material_preset("sand"))
    centre = np.array([5.0, 5.0, 0.0])
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(5.6, 5.0, 0.3), blast_exposure=0.0))
    for _ in range(30):
        sim.step()
    sim.explode(centre, 50.0)
    while sim.blasts:
        sim.step()
    for _ in range(600):  # it rolls to and fro in the bowl until rolling resistance stops it
        report = sim.step().bodies[0]
    floor, _ = sim.heights_at(np.array([report.position[0]]), np.array([report.position[1]]))
    assert report.position[2] - 0.3 < -0.3  # it went down into the crater
    assert abs(report.velocity).max() < 0.05  # and came to rest
    assert report.position[2] - 0.3 == pytest.approx(floor[0], abs=0.05)  # on the floor


def test_a_rut_crossing_a_crater_is_kept_outside_it():
    """The crater changes the terrain near the charge only: a rut made before it keeps its depth
    beyond the crater's reach, and the patch's change rides on the rut's own detail."""
    spacing = 0.02
    sim = TerrainSimulator(GridGeometry(400, 200, spacing), material_preset("sand"))
    sim.add_body(RigidBody("wheel", 0.3, 45.0, mode="kinematic", position=(0.5, 2.0, 0.31)))
    for k in range(1, 80):  # a kinematic wheel pressed 3 cm in, driven along y = 2 m
        sim.set_body_pose("wheel", (0.5 + 0.1 * k, 2.0, 0.27))
        sim.step()
    sim.set_body_pose("wheel", (7.5, 2.0, 3.0))
    for _ in range(60):
        sim.step()
    before = sim.surface.copy()
    centre = np.array([4.0, 2.0, 0.0])
    width = reference_crater_width(50.0, "sand")
    sim.explode(centre, 50.0)
    while sim.blasts:
        sim.step()
    xs, ys = sim.geometry.node_xy()
    gx, gy = np.meshgrid(xs, ys)
    far = np.hypot(gx - centre[0], gy - centre[1]) > 0.75 * width
    row = int(2.0 / spacing)
    rut = far[row] & (xs > 1.0) & (xs < 7.0)
    depth = (sim.initial_heights - before)[row, rut]
    assert np.median(depth) > 0.01 and np.all(depth > 0.0)  # the rut was there
    np.testing.assert_allclose(sim.surface[row, rut], before[row, rut], atol=0.01 * width)
    assert np.abs(sim.surface - before)[far].max() <= 0.01 * width
