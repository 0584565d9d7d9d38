"""A blade that cuts (core.cutting): the depth it cuts, the pile it pushes, the draught against the
earthmoving equation (core.earthmoving, McKyes' factors), the soil kept, the pile at the angle of
repose."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from terrain_deform.core import RigidBody, material_preset
from terrain_deform.core.earthmoving import blade_force
from terrain_deform.core.state import read_box

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
from blade_report import SPACING, WIDTH, blade_run  # noqa: E402


def _two_dimensional_pile_surcharge(material, depth, distance, rake):
    """The most the pile can put on the failure wedge: all the soil cut, d x distance a metre of
    width, standing against the face at the angle of repose as one triangle (none spilt past the
    blade's ends); its mean height over the wedge, times rho g."""
    m = material_preset(material)
    tan_repose = math.tan(math.radians(m.angle_of_repose_deg))
    height = math.sqrt(2.0 * depth * distance * tan_repose)
    beta = blade_force(WIDTH, depth, m.bulk_density, m.cohesion_pa, m.friction_angle_deg,
                       rake_angle_deg=rake).failure_angle_deg
    wedge = depth * (1.0 / math.tan(math.radians(rake)) + 1.0 / math.tan(math.radians(beta)))
    return m.bulk_density * 9.81 * max(height - 0.5 * min(wedge, height / tan_repose) * tan_repose, 0.0)


@pytest.mark.parametrize("rake", [90.0, 60.0])
@pytest.mark.parametrize("depth", [0.05, 0.1, 0.2])
@pytest.mark.parametrize("material", ["sand", "wheat_field"])
def test_the_draught_is_the_earthmoving_equations_for_the_depth_cut_and_the_pile_pushed(material, depth, rake):
    distance, draught, surcharge, sim = blade_run(material, depth, rake, seconds=2.5)
    m = material_preset(material)
    assert np.all(np.isfinite(draught)) and np.isfinite(sim.soil.surface).all()
    bare = blade_force(WIDTH, depth, m.bulk_density, m.cohesion_pa, m.friction_angle_deg, rake_angle_deg=rake)
    early, late = (float(np.median(draught[np.abs(distance - d) <= 0.05])) for d in (0.1, 0.45))
    # The pile grows as the blade goes on, and the draught with it, above the bare equation's.
    assert bare.horizontal < early < late
    q = float(surcharge[-1])
    assert 0.0 < q <= _two_dimensional_pile_surcharge(material, depth, float(distance[-1]), rake)
    with_pile = blade_force(WIDTH, depth, m.bulk_density, m.cohesion_pa, m.friction_angle_deg, rake_angle_deg=rake,
                            surcharge=q)
    assert float(draught[-1]) == pytest.approx(with_pile.horizontal, rel=0.25)


def test_the_blade_cuts_to_its_edge_and_every_bit_of_soil_it_cuts_is_put_down_again():
    depth = 0.1
    distance, _, _, sim = blade_run("sand", depth, 90.0, seconds=2.5)
    change = sim.soil.surface.astype(np.float64) - sim.initial_heights.astype(np.float64)
    cut = WIDTH * depth * float(distance[-1])  # a 0.5 m x 0.1 m trench the blade's travel long
    assert abs(float(np.sum(change)) * SPACING ** 2) <= 0.005 * cut  # mass kept within 0.5 %
    x, y, z = sim.body_arrays.pos[0]
    sim.set_body_pose("blade", (x + 0.2 * sim.dt, y, z), orientation=tuple(sim.body_arrays.quat[0]))
    report = sim.step().bodies[0]
    assert report.cut is not None and report.cut.depth == pytest.approx(depth, rel=0.05)
    assert -report.force[0] == pytest.approx(report.cut.draught, rel=0.05)  # the draught is most of it
    # Standing, it cuts nothing.
    assert sim.step().bodies[0].cut is None
    # The trench behind the blade is at its edge's depth (and the floor's clearance, 1 mm) along
    # its middle; towards its walls the pile spilt past the blade's ends runs back in at repose.
    behind = sim.heights_at(np.full(5, x - 0.3), np.linspace(y - 0.05, y + 0.05, 5))[0]
    assert np.allclose(behind, -depth - 1e-3, atol=2e-3)


def test_at_coarse_grids_the_soil_is_kept_and_the_draught_is_the_fine_grids():
    """A 5 cm blade on 5 and 10 cm grids (a cell as thick as the blade, or twice): sampled at its
    nodes, it presses no uncut corner, so the soil is kept, and its draught after 0.45 m of cut is
    within 25 % of the 2 cm grid's (measured +6.9 % and +19.7 %: the face and the pile are
    resolved to a cell)."""
    draughts = {}
    for spacing in (0.02, 0.05, 0.1):
        distance, draught, _, sim = blade_run("sand", 0.1, 90.0, seconds=2.5, spacing=spacing)
        change = sim.soil.surface.astype(np.float64) - sim.initial_heights.astype(np.float64)
        cut = WIDTH * 0.1 * float(distance[-1])
        assert abs(float(np.sum(change)) * spacing ** 2) <= 0.005 * cut, spacing
        draughts[spacing] = float(np.median(draught[np.abs(distance - 0.45) <= 0.05]))
    for spacing in (0.05, 0.1):
        assert draughts[spacing] == pytest.approx(draughts[0.02], rel=0.25)


def test_the_pile_stands_at_the_angle_of_repose_and_spills_past_the_blades_ends():
    _, _, _, sim = blade_run("sand", 0.1, 90.0, seconds=2.5)
    h = SPACING
    loose = np.zeros(sim.soil.surface.shape)
    rows, cols = loose.shape
    read_box(sim.loose.index, 0, 0, loose)
    z = sim.soil.surface.astype(np.float64)
    tan_repose = math.tan(math.radians(sim.material.angle_of_repose_deg))
    x_blade, y_blade = sim.body_arrays.pos[0, :2]
    xs = (np.arange(cols) + 0.5) * h
    ys = (np.arange(rows) + 0.5) * h
    # Pairs of nodes both under loose soil, away from the blade (its face holds its side of the pile).
    free = (loose > 1e-4) & np.broadcast_to(np.abs(xs[None, :] - x_blade) > 0.05 + h, z.shape)
    steepest = max(float((np.abs(np.diff(z, axis=0)) / h)[free[1:, :] & free[:-1, :]].max()),
                   float((np.abs(np.diff(z, axis=1)) / h)[free[:, 1:] & free[:, :-1]].max()))
    assert steepest <= tan_repose * 1.05
    beside = (np.abs(ys[:, None] - y_blade) > 0.5 * WIDTH + h) & (loose > 1e-3)
    assert beside.any()  # soil spilt past the blade's ends


@pytest.mark.parametrize("bad", [dict(shape="sphere"), dict(mode="dynamic")])
def test_only_a_kinematic_box_cuts(bad):
    args = dict(name="blade", radius=0.25, mass=50.0, mode="kinematic", shape="box", size=(0.05, 0.5, 0.4),
                cutting=True) | bad
    with pytest.raises(ValueError, match="cuts"):
        RigidBody(**args)


def _bucket_sim(cells_x=150, cells_y=80, spacing=0.02):
    from terrain_deform.core import GridGeometry, TerrainSimulator
    sim = TerrainSimulator(GridGeometry(cells_x, cells_y, spacing), material_preset("sand"))
    # 0.4 m deep (its mouth along x), 0.5 m wide, 0.3 m high: 0.06 m^3 struck.
    sim.add_body(RigidBody("bucket", 0.3, 80.0, mode="kinematic", shape="bucket", size=(0.4, 0.5, 0.3),
                           position=(0.5, 0.8, 1.0)))
    return sim


def _tilt(angle_deg):
    """The mouth turned down by angle_deg (about +y)."""
    half = math.radians(angle_deg) / 2.0
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def _move(sim, start, end, seconds, tilt_deg=0.0):
    """The bucket driven in a straight line over `seconds`; the last report."""
    steps = max(1, int(round(seconds / sim.dt)))
    for k in range(1, steps + 1):
        p = np.asarray(start) + (np.asarray(end) - np.asarray(start)) * k / steps
        sim.set_body_pose("bucket", tuple(p), orientation=_tilt(tilt_deg))
        report = sim.step().bodies[0]
    return report


def _soil_m3(sim):
    change = sim.soil.surface.astype(np.float64) - sim.initial_heights.astype(np.float64)
    return float(np.sum(change)) * sim.geometry.resolution ** 2


def _dig_carry_dump(sim, x_dig, x_dump, depth=0.05):
    z_cut = -depth + 0.15  # its floor (0.15 m below its origin) that deep
    _move(sim, (x_dig, 0.8, 1.0), (x_dig, 0.8, 0.16), 0.5)  # down to just above the ground
    # Into the soil moving on, as a bucket digs (lowered flat, its floor would press the soil and
    # compact it), then along at that depth, 0.3 m/s, mouth first.
    _move(sim, (x_dig, 0.8, 0.16), (x_dig + 0.15, 0.8, z_cut), 0.5)
    dug = _move(sim, (x_dig + 0.15, 0.8, z_cut), (x_dig + 0.45, 0.8, z_cut), 1.0)
    lifted = _move(sim, (x_dig + 0.45, 0.8, z_cut), (x_dig + 0.45, 0.8, 0.6), 1.0)
    carried = _move(sim, (x_dig + 0.45, 0.8, 0.6), (x_dump, 0.8, 0.6), 1.0)
    tipped = _move(sim, (x_dump, 0.8, 0.6), (x_dump, 0.8, 0.6), 2.0, tilt_deg=70.0)
    _move(sim, (x_dump, 0.8, 0.6), (x_dump, 0.8, 1.0), 0.3)
    return dug, lifted, carried, tipped


def test_a_bucket_holds_what_it_cuts_carries_its_weight_and_pours_it_out_once_tipped():
    sim = _bucket_sim()
    dug, lifted, carried, tipped = _dig_carry_dump(sim, 0.6, 2.2)
    density = sim.material.bulk_density
    # It held what it cut: the soil it took out of the ground is its load (none piled ahead).
    assert dug.cut.load_m3 > 0.5 * 0.05 * 0.4
    assert carried.cut.load_m3 == pytest.approx(lifted.cut.load_m3)
    assert carried.cut.load_kg == pytest.approx(density * carried.cut.load_m3)
    # Out of the soil, its wrench is its load's weight.
    assert carried.force[2] == pytest.approx(-density * 9.81 * carried.cut.load_m3, rel=1e-6)
    assert abs(carried.force[0]) < 1e-9 and not carried.in_contact
    # Tipped 70 deg (past sand's 34), it poured everything out, onto the ground under its lip.
    assert tipped.cut.load_m3 == pytest.approx(0.0, abs=1e-9)
    lip_x = 2.2 + 0.2 * math.cos(math.radians(70.0)) - 0.15 * math.sin(math.radians(70.0))
    h = sim.geometry.resolution
    change = sim.soil.surface.astype(np.float64) - sim.initial_heights.astype(np.float64)
    around_lip = change[:, int((lip_x - 0.6) / h):int((lip_x + 0.6) / h)]
    assert float(np.sum(np.maximum(around_lip, 0.0))) * h * h >= 0.9 * carried.cut.load_m3
    assert abs(_soil_m3(sim)) <= 0.005 * carried.cut.load_m3  # all of it back in the ground


def test_ten_digs_carries_and_dumps_keep_the_soil():
    """The soil in the ground and in the bucket stays what it was, within 0.5 % of what was moved."""
    sim = _bucket_sim(cells_x=220)
    moved = 0.0
    for cycle in range(10):
        _, lifted, _, _ = _dig_carry_dump(sim, 0.3 + 0.25 * cycle, 3.6)  # each dig mostly fresh ground
        moved += lifted.cut.load_m3
        held = sim.loads.get(0, 0.0)
        assert abs(_soil_m3(sim) + held) <= 0.005 * moved
    assert moved > 0.05
    # The dump is a pile at the angle of repose.
    z = sim.soil.surface.astype(np.float64)
    h = sim.geometry.resolution
    pile = z[:, int(3.3 / h):] > 0.01
    tan_repose = math.tan(math.radians(sim.material.angle_of_repose_deg))
    slope = np.abs(np.diff(z[:, int(3.3 / h):], axis=1)) / h
    assert slope[pile[:, 1:] & pile[:, :-1]].max() <= tan_repose * 1.05


def _mouth_up():
    """A bucket turned mouth up (-90 deg about +y): a hopper open to the sky."""
    half = math.radians(-90.0) / 2.0
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def test_soil_poured_over_another_buckets_mouth_falls_in_and_is_its_load():
    sim = _bucket_sim(cells_x=200)
    # A second bucket stands mouth up clear of the ground (0.4 m tall that way, its floor 5 cm
    # up): its mouth, 0.3 m x 0.5 m, is 0.45 m up, under where the first one's lip will be.
    tip_x = 2.6
    lip_x = tip_x + 0.2 * math.cos(math.radians(70.0)) - 0.15 * math.sin(math.radians(70.0))
    sim.add_body(RigidBody("hopper", 0.3, 80.0, mode="kinematic", shape="bucket", size=(0.4, 0.5, 0.3),
                           position=(lip_x, 0.8, 0.25)))
    sim.set_body_pose("hopper", (lip_x, 0.8, 0.25), orientation=_mouth_up())
    z_cut = -0.05 + 0.15
    _move(sim, (0.6, 0.8, 1.0), (0.6, 0.8, 0.16), 0.5)
    _move(sim, (0.6, 0.8, 0.16), (0.75, 0.8, z_cut), 0.5)
    _move(sim, (0.75, 0.8, z_cut), (1.05, 0.8, z_cut), 1.0)
    lifted = _move(sim, (1.05, 0.8, z_cut), (1.05, 0.8, 0.9), 1.0)
    _move(sim, (1.05, 0.8, 0.9), (tip_x, 0.8, 0.9), 1.0)
    ground_before = _soil_m3(sim)
    held = lifted.cut.load_m3
    assert held > 0.005
    steps = int(round(2.0 / sim.dt))
    for _ in range(steps):  # tipped 70 deg above the hopper's mouth: it pours everything out
        sim.set_body_pose("bucket", (tip_x, 0.8, 0.9), orientation=_tilt(70.0))
        reports = sim.step().bodies
    bucket, hopper = reports
    assert bucket.cut.load_m3 == pytest.approx(0.0, abs=1e-12)
    # All of it in the hopper, none on the ground; the hopper's wrench is its load's weight.
    assert hopper.cut.load_m3 == pytest.approx(held, rel=1e-9)
    assert _soil_m3(sim) == pytest.approx(ground_before, abs=1e-9)
    density = sim.material.bulk_density
    assert hopper.force[2] == pytest.approx(-density * 9.81 * held, rel=1e-6) and not hopper.in_contact
    # Poured beside the hopper's mouth, it goes to the ground.
    sim.set_body_pose("hopper", (lip_x + 1.0, 0.8, 0.25), orientation=_mouth_up())
    sim.loads[0] = 0.01
    for _ in range(steps):
        sim.set_body_pose("bucket", (tip_x, 0.8, 0.9), orientation=_tilt(70.0))
        reports = sim.step().bodies
    assert reports[1].cut.load_m3 == pytest.approx(held, rel=1e-9)
    assert _soil_m3(sim) == pytest.approx(ground_before + 0.01, rel=1e-3)


def test_a_load_dumped_into_a_crater_fills_it():
    sim = _bucket_sim(cells_x=200)
    crater_x = 2.6
    sim.explode((crater_x, 0.8, 0.0), 0.2)  # 9 l, 10 cm deep in sand
    for _ in range(600):
        sim.step()
        if not sim.patches and not sim.blasts:
            break
    assert not sim.patches
    h = sim.geometry.resolution
    x = sim.geometry.origin_x + (np.arange(sim.geometry.size_x) + 0.5) * h
    y = sim.geometry.origin_y + (np.arange(sim.geometry.size_y) + 0.5) * h
    around = np.hypot(x[None, :] - crater_x, y[:, None] - 0.8) <= 0.45

    def deficit():  # the crater's volume below the level ground, m^3
        return float(np.sum(np.maximum(-sim.soil.surface.astype(np.float64), 0.0)[around])) * h * h

    def soil():
        return float(np.sum(sim.soil.surface.astype(np.float64))) * h * h + sim.loads.get(0, 0.0)

    empty, deepest, before = deficit(), -float(sim.soil.surface[around].min()), soil()
    assert empty > 0.005 and deepest > 0.05
    tip_x = crater_x - 0.2 * math.cos(math.radians(70.0)) + 0.15 * math.sin(math.radians(70.0))
    _, lifted, _, _ = _dig_carry_dump(sim, 0.3, tip_x)
    load = lifted.cut.load_m3
    assert load > 0.005 and sim.loads[0] == pytest.approx(0.0, abs=1e-12)
    # The soil is kept through the dig and the dump, and the crater holds most of the load.
    assert soil() == pytest.approx(before, abs=0.005 * load)
    assert empty - deficit() >= 0.8 * min(load, empty)
    assert -float(sim.soil.surface[around].min()) < deepest - 0.02


def test_the_floor_a_bucket_cut_is_left_pinned_and_one_pressed_straight_down_still_bears():
    sim = _bucket_sim()
    z_cut = -0.05 + 0.15
    _move(sim, (0.6, 0.8, 1.0), (0.6, 0.8, 0.16), 0.5)
    _move(sim, (0.6, 0.8, 0.16), (0.75, 0.8, z_cut), 0.5)
    dug = _move(sim, (0.75, 0.8, z_cut), (1.05, 0.8, z_cut), 1.0)
    assert dug.cut.depth == pytest.approx(0.05, rel=0.05)
    # The floor under the bucket, more than a cell in from its sides and face (the cells there
    # reach the uncut ground), is 1 mm below it: it touches nothing, and its particles stay pinned.
    h = sim.geometry.resolution
    p = sim.soil.particles
    rows, cols = np.divmod(p.home[p.free], sim.geometry.size_x)
    x, y = (cols + 0.5) * h, (rows + 0.5) * h
    under = (np.abs(x - 1.05) < 0.2 - 1.5 * h) & (np.abs(y - 0.8) < 0.25 - 1.5 * h)
    assert not under.any()
    # Lowered flat onto fresh ground without moving on, the bucket's floor presses it as a box's does.
    for k in range(1, 31):
        sim.set_body_pose("bucket", (2.2, 0.8, 0.16 - 0.03 * k / 30), orientation=_tilt(0.0))
        report = sim.step().bodies[0]
    assert report.in_contact and report.force[2] > 100.0
