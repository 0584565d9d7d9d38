"""Many bodies at once: every shape and mode, overlapping, at the grid's edges and corners and off
it, on grids whose tiles, particle store and bond slots must grow while the bodies are placed.
Nothing raises, every value stays finite, and once the bodies have left no particle is free.

`make test` runs this module (with the other core tests) a second time under NUMBA_BOUNDSCHECK=1,
in a cache directory of its own, so that an index read past an array that has since grown is an
IndexError instead of a read of someone else's memory. Hypothesis runs derandomised with a fixed
example count (TERRAIN_MANY_BODIES_EXAMPLES for a longer search).
"""
from __future__ import annotations

import math
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.types import BodyMode

EXAMPLES = int(os.environ.get("TERRAIN_MANY_BODIES_EXAMPLES", "12"))
SHAPES = ("sphere", "cylinder", "box")
MODES = ("kinematic", "dynamic", "rig")
STEPS_WITH_BODIES = 12
STEPS_TO_SETTLE = 240  # four simulated seconds for the freed particles to come to rest


def body(name, shape, mode, x, y, size, sink, heading):
    radius = size
    kwargs = {}
    if shape == "cylinder":
        kwargs["width"] = 0.7 * size
    elif shape == "box":
        kwargs["size"] = (1.6 * size, 1.0 * size, 0.6 * size)
        radius = float(np.linalg.norm(kwargs["size"])) / 2.0
    z = (0.3 * size if shape == "box" else size) - sink
    v = 0.8
    velocity = (v * math.cos(heading), v * math.sin(heading), 0.0)
    return RigidBody(name, radius, 20.0 * size, mode=mode, shape=shape, position=(x, y, z), velocity=velocity,
                     **kwargs)


@st.composite
def scenes(draw):
    spacing = draw(st.sampled_from((0.02, 0.05, 0.1)))
    cells = draw(st.sampled_from((40, 70, 129, 200)))
    extent = cells * spacing
    count = draw(st.sampled_from((1, 2, 6, 12, 16, 33, 64, 128)))
    clustered = draw(st.booleans())  # all of them overlapping in one corner
    bodies = []
    for k in range(count):
        where = draw(st.sampled_from(("inside", "edge", "corner", "off")))
        if clustered:
            x, y = draw(st.floats(-0.2, 0.4)), draw(st.floats(-0.2, 0.4))
        elif where == "inside":
            x, y = draw(st.floats(0.0, extent)), draw(st.floats(0.0, extent))
        elif where == "edge":
            x, y = draw(st.sampled_from((0.0, extent))), draw(st.floats(0.0, extent))
        elif where == "corner":
            x, y = draw(st.sampled_from((0.0, extent))), draw(st.sampled_from((0.0, extent)))
        else:
            x, y = draw(st.sampled_from((-1.0, extent + 1.0))), draw(st.floats(-1.0, extent + 1.0))
        size = draw(st.floats(max(1.5 * spacing, 0.05), 0.35))
        bodies.append(body(f"b{k}", draw(st.sampled_from(SHAPES)), draw(st.sampled_from(MODES)), x, y, size,
                           draw(st.floats(0.0, 0.5)) * size, draw(st.floats(0.0, 2 * math.pi))))
    return spacing, cells, bodies


def run_and_leave(spacing, cells, bodies, material="sand"):
    sim = TerrainSimulator(GridGeometry(cells, cells, spacing), material_preset(material))
    for b in bodies:
        sim.add_body(b)
        if b.mode == BodyMode.RIG:
            sim.place_body(b.name, b.position, b.velocity, angular_velocity=(0.0, 0.0, 0.0))
    reports = []
    for k in range(STEPS_WITH_BODIES):
        for b in bodies:
            if b.mode == BodyMode.KINEMATIC:
                p = np.asarray(b.position) + (k + 1) * sim.dt * np.asarray(b.velocity)
                sim.set_body_pose(b.name, p)
        reports.append(sim.step())
    # The bodies leave: lifted far above the ground (the dynamic ones fall back long after).
    for b in bodies:
        if b.mode == BodyMode.KINEMATIC:
            sim.set_body_pose(b.name, (b.position[0], b.position[1], 500.0))
        else:
            sim.place_body(b.name, (b.position[0], b.position[1], 5000.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for _ in range(STEPS_TO_SETTLE):
        reports.append(sim.step())
        if reports[-1].free_particles == 0:
            break
    return sim, reports


def check(sim, reports):
    for report in reports:
        for b in report.bodies:
            assert np.all(np.isfinite(b.force)) and np.all(np.isfinite(b.torque)), b.name
    assert np.all(np.isfinite(sim.surface))
    p = sim.soil.store.live
    assert np.all(np.isfinite(p.pos)) and np.all(np.isfinite(p.vel))
    assert reports[-1].free_particles == 0, f"{reports[-1].free_particles} particles still free"


@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scenes())
def test_many_bodies_stay_in_bounds_and_leave_the_terrain_at_rest(scene):
    check(*run_and_leave(*scene))


def wheels_in_a_square(count, spacing_m=2.5, cells=512, resolution=0.02):
    """Rig cylinder wheels (r 0.3, b 0.2, 50 kg, 1 m/s) 2.5 m apart: the scene whose broad phase
    read the node index after it had grown, from six wheels on."""
    side = math.ceil(math.sqrt(count))
    wheels = [RigidBody(f"w{k}", 0.3, 50.0, mode="rig", shape="cylinder", width=0.2,
                        position=(1.0 + spacing_m * (k % side), 1.0 + spacing_m * (k // side), 0.29),
                        velocity=(1.0, 0.0, 0.0)) for k in range(count)]
    return resolution, cells, wheels


def test_twelve_rolling_wheels_on_a_growing_grid():
    resolution, cells, wheels = wheels_in_a_square(12, spacing_m=2.5, cells=512)
    sim, reports = run_and_leave(resolution, cells, wheels)
    check(sim, reports)
    assert all(b.in_contact for b in reports[STEPS_WITH_BODIES - 1].bodies)


def every_kind(count, x, y, spread, size=0.2):
    """count bodies cycling through every shape and mode, within spread of (x, y)."""
    rng = np.random.default_rng(count)
    return [body(f"b{k}", SHAPES[k % 3], MODES[(k // 3) % 3], x + rng.uniform(-spread, spread),
                 y + rng.uniform(-spread, spread), size, 0.3 * size, rng.uniform(0, 2 * math.pi))
            for k in range(count)]


def test_128_overlapping_bodies_in_a_corner():
    check(*run_and_leave(0.05, 70, every_kind(128, 0.1, 0.1, 0.4)))


def test_64_bodies_spread_over_a_grid_and_off_it():
    check(*run_and_leave(0.02, 200, every_kind(64, 2.0, 2.0, 3.0, size=0.15)))



def test_bodies_that_share_no_soil_run_their_contacts_apart_and_give_the_serial_loops_result():
    """The contact loop runs groups of bodies on threads: bodies whose samples name a common
    particle are one group (they read and write its load, shear and modulus). Two wheels in
    tandem with a foot between them are one group, two distant wheels one each; the threaded
    loop's loads, particle loads, shear and laws equal the serial loop's bit for bit."""
    from terrain_deform.core.kernels import bearing_at, contact_groups, grouped_body_contacts
    from terrain_deform.core.state import step_loads

    sim = TerrainSimulator(GridGeometry(256, 256, 0.02), material_preset("sand"))
    for k, (x, y) in enumerate([(1.0, 1.0), (1.45, 1.0), (1.0, 3.5), (3.5, 3.5)]):
        sim.add_body(RigidBody(f"wheel{k}", 0.3, 50.0, mode="rig", shape="cylinder", width=0.2, position=(x, y, 0.29)))
        sim.place_body(f"wheel{k}", (x, y, 0.29), (1.0, 0.0, 0.0), angular_velocity=(0.0, 1.0 / 0.3, 0.0))
    sim.add_body(RigidBody("foot", 0.1, 20.0, mode="kinematic", shape="box", size=(0.25, 0.15, 0.05),
                           position=(1.3, 1.2, 0.02)))
    for _ in range(10):
        sim.step()
    sampling, _ = sim._broad_phase()
    sim.soil.bond_new_particles()
    samples = sim._contact_samples_of(sampling)
    particles, bodies = sim.soil.particles, sim.body_arrays
    n, n_bodies = len(particles.pos), len(sim.bodies)
    groups = contact_groups(samples, n, n_bodies)
    order, starts = groups[0], groups[1]
    assert [sorted(order[starts[g]:starts[g + 1]]) for g in range(len(starts) - 1)] == [[0, 1, 4], [2], [3]]
    one_group = (np.arange(n_bodies), np.array([0, n_bodies]), groups[2], groups[3])

    def run(which):
        p = particles._replace(bekker_k=particles.bekker_k.copy(), shear=particles.shear.copy())
        loads = step_loads(n_bodies, n)
        contact = np.zeros((n, 3))
        bearing = np.zeros(n)
        bearing_at(sim.model, p, bearing)
        grouped_body_contacts(sim.model, p, samples, bodies, contact, bearing, loads, sim.dt / 12, sim.dt, which,
                              True)
        return [contact, bearing, p.bekker_k, p.shear, *loads]

    for threaded, serial in zip(run(groups), run(one_group)):
        assert np.array_equal(threaded, serial)
    assert np.count_nonzero(run(groups)[0][:, 2]) > 100  # the bodies press on the soil


def test_samples_out_of_reach_of_a_step_touch_nothing_in_it():
    """The substeps before a step's last (the one that computes the contact laws) take only the
    samples in reach of their body over the step (kernels.samples_in_reach). Along the step's
    substeps, each with every sample, the samples left out write nothing: not for a sphere
    falling fast, rolling rig wheels, a foot pressed down at speed, a tumbling box, a sphere that
    settles. Some are left out, or the test would hold for any rule."""
    from terrain_deform.core.kernels import (
        _groups_for,
        bearing_at,
        grouped_body_contacts,
        run_substeps,
        samples_in_reach,
    )
    from terrain_deform.core.state import NO_BLAST, ContactSamples, step_loads

    sim = TerrainSimulator(GridGeometry(256, 256, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.2, 30.0, position=(1.0, 1.0, 0.35), velocity=(0.0, 0.0, -3.0)))
    sim.add_body(RigidBody("stone", 0.3, 45.0, position=(2.2, 2.2, 0.29)))  # settles
    for k, (x, y) in enumerate([(1.0, 2.5), (1.0, 3.5)]):
        sim.add_body(RigidBody(f"wheel{k}", 0.3, 50.0, mode="rig", shape="cylinder", width=0.2, position=(x, y, 0.29)))
        sim.place_body(f"wheel{k}", (x, y, 0.29), (2.0, 0.0, 0.0), angular_velocity=(0.0, 2.0 / 0.3, 0.0))
    sim.add_body(RigidBody("foot", 0.1, 20.0, mode="kinematic", shape="box", size=(0.25, 0.15, 0.05),
                           position=(3.5, 1.0, 0.05)))
    sim.add_body(RigidBody("crate", 0.1, 20.0, shape="box", size=(0.3, 0.2, 0.15), position=(3.5, 3.5, 0.25),
                           velocity=(1.0, 0.5, -1.0)))
    sim.place_body("crate", (3.5, 3.5, 0.25), (1.0, 0.5, -1.0), angular_velocity=(4.0, -3.0, 2.0))
    left_out = total = 0
    for step in range(36):
        sim.set_body_pose("foot", (3.5 + 0.01 * step, 1.0, 0.05 - 0.003 * step))
        if step % 3 == 2:
            # The broad phase of the step to come; its substeps on copies of the state.
            sim._plan_paths()
            sampling, _ = sim._broad_phase()
            sim.soil.bond_new_particles()
            samples = sim._contact_samples_of(sampling)
            particles, bodies = (state._replace(**{f: getattr(state, f).copy() for f in state._fields})
                                 for state in (sim.soil.particles, sim.body_arrays))
            n, n_bodies = len(particles.pos), len(bodies.pos)
            n_sub = int(math.ceil(sim.dt / sim._substep_length(True)))
            h = sim.dt / n_sub
            near = samples_in_reach(sim.model, particles, samples, bodies, sim.dt)
            kept = set(map(tuple, np.column_stack([near.body, near.particle])))
            out = np.array([(b, *p) not in kept for b, p in zip(samples.body, samples.particle)])
            far = ContactSamples(*(a[out] for a in samples))
            left_out += int(out.sum())
            total += len(out)
            for _ in range(n_sub):
                loads = step_loads(n_bodies, n)
                contact = np.zeros((n, 3))
                bearing = np.zeros(n)
                bearing_at(sim.model, particles, bearing)
                probe = particles._replace(bekker_k=particles.bekker_k.copy(), shear=particles.shear.copy())
                grouped_body_contacts(sim.model, probe, far, bodies, contact, bearing, loads, h, 0.0,
                                      _groups_for(far, n, n_bodies, False), False)
                assert not contact.any() and not loads.force.any() and not loads.touched.any()
                assert np.array_equal(probe.shear, particles.shear)
                run_substeps(1, h, sim.model, particles, sim.soil.neighbours.bonds, NO_BLAST, samples, bodies,
                             step_loads(n_bodies, n))
        sim.step()
    assert left_out > 0.05 * total  # 7.5 % when written, most of them the settled sphere's
