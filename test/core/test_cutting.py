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
