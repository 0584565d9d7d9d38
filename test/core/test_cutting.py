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
