"""Neighbour lists, the terrain BVH and the grid: exact against brute force, and the adaptive
(lazy) variants exact against rebuilding every step."""
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.bvh import TerrainBVH
from terrain_deform.core.grid import bilinear_heights, hills_surface, load_surface, triangle_nodes
from terrain_deform.core.neighbors import brute_force_pairs
from terrain_deform.core.state import HEIGHT_DTYPE


def _bonded_sim(cells=12, h=0.05):
    sim = TerrainSimulator(GridGeometry(cells, cells + 3, h), material_preset("sand"))
    sim.soil.free_nodes(np.arange(sim.geometry.node_count))
    sim.soil.rebuild_bonds()
    return sim


def test_stencil_bonds_equal_the_kdtree_neighbourhood_at_rest():
    """At rest the grid stencil finds what the paper's kd-tree search finds within 1.75 h."""
    sim = _bonded_sim()
    assert sim.soil.neighbours.pairs() == brute_force_pairs(sim.particles.pos, 1.75 * sim.geometry.resolution)
    interior = (sim.geometry.size_x - 2) * (sim.geometry.size_y - 2)
    assert sum(sim.soil.neighbours.counts() == 8) == interior


def test_bonds_grown_with_the_particle_set_equal_a_full_rebuild():
    """Particles freed a few at a time (with their pinned halo) get the bonds a rebuild gives."""
    sim = TerrainSimulator(GridGeometry(40, 30, 0.05), material_preset("sand"))
    rng = np.random.default_rng(4)
    for _ in range(6):
        sim.soil.free_nodes(rng.choice(sim.geometry.node_count, 25, replace=False))
        sim.step()
    grown = sim.soil.neighbours.pairs()
    assert len(grown) > 500
    sim.soil.rebuild_bonds(full=True)
    assert sim.soil.neighbours.pairs() == grown
    np.testing.assert_array_equal(sim.soil.neighbours.counts()[:5], [
        sum(1 for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr or dc) and 0 <= r + dr < 30 and 0 <= c + dc < 40
            and sim.soil.nodes.lookup(np.array([(r + dr) * 40 + c + dc]))[0] >= 0)
        for r, c in (divmod(int(h), 40) for h in sim.particles.home[:5])])


def test_bonds_follow_the_surface_topology_under_any_displacement():
    """Moving particles by many cells changes no bond: the kd-tree would drop and invent them."""
    sim = _bonded_sim()
    before = sim.soil.neighbours.pairs()
    rng = np.random.default_rng(1)
    sim.particles.pos[:] += rng.normal(0.0, 4 * sim.geometry.resolution, sim.particles.pos.shape)
    sim.soil.rebuild_bonds()
    assert sim.soil.neighbours.pairs() == before
    rows, cols = np.divmod(sim.particles.home, sim.geometry.size_x)
    adjacent = {(i, j) for i in range(len(rows)) for j in range(i + 1, len(rows))
                if max(abs(rows[i] - rows[j]), abs(cols[i] - cols[j])) == 1}
    assert before == adjacent
    assert brute_force_pairs(sim.particles.pos, 1.75 * sim.geometry.resolution) != before


def _run(optimise, steps=90, blast=True):
    sim = TerrainSimulator(GridGeometry(48, 48, 0.02), material_preset("sand"), optimise=optimise)
    sim.add_body(RigidBody("ball", 0.1, 8.0, position=(0.3, 0.48, 0.1), velocity=(1.5, 0.0, 0.0)))
    if blast:
        sim.explode((0.7, 0.6, 0.0), 0.2)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.mark.parametrize("blast", [False, True])
def test_adaptive_rebuilds_give_the_same_result_as_rebuilding_every_step(blast):
    lazy = _run(True, blast=blast)
    eager = _run(False, blast=blast)
    np.testing.assert_allclose(lazy.surface, eager.surface, atol=1e-9)
    np.testing.assert_allclose(lazy.body_positions, eager.body_positions, atol=1e-9)
    assert lazy.soil.bvh.refits < eager.soil.bvh.refits
    assert lazy.timers.neighbour_builds < eager.timers.neighbour_builds
    if not blast:  # a rolling body: the tree outlives several steps
        assert lazy.soil.bvh.refits < eager.soil.bvh.refits / 3


def test_simulation_is_deterministic():
    a, b = _run(True, 40), _run(True, 40)
    assert np.array_equal(a.surface, b.surface)
    assert np.array_equal(a.body_positions, b.body_positions)


def _brute_cells(geometry, surface, lo, hi):
    g = geometry
    x0 = g.origin_x + 0.5 * g.resolution
    y0 = g.origin_y + 0.5 * g.resolution
    out = []
    for r in range(g.size_y - 1):
        for c in range(g.size_x - 1):
            zs = surface[r:r + 2, c:c + 2]
            cx, cy = x0 + c * g.resolution, y0 + r * g.resolution
            if (cx <= hi[0] and cx + g.resolution >= lo[0] and cy <= hi[1] and cy + g.resolution >= lo[1]
                    and zs.min() <= hi[2] and zs.max() >= lo[2]):
                out.append(r * (g.size_x - 1) + c)
    return set(out)


def test_bvh_query_equals_brute_force_and_refits_lazily():
    g = GridGeometry(45, 37, 0.5, origin_x=-3.0, origin_y=2.0)
    surface = hills_surface(g, amplitude=2.0, seed=4).astype(HEIGHT_DTYPE)  # the simulator's heights
    bvh = TerrainBVH(g, surface)
    rng = np.random.default_rng(5)
    for _ in range(40):
        centre = rng.uniform([-3, 2, -2], [20, 20, 2])
        half = rng.uniform(0.1, 4.0, 3)
        lo, hi = centre - half, centre + half
        assert set(bvh.query_cells(lo, hi)) == _brute_cells(g, surface, lo, hi)
    # Dig a hole: the stale tree misses it until the leaf is marked; then it is found.
    refits = bvh.refits
    surface[10:13, 20:23] = -50.0
    bvh.mark_dirty_nodes(np.array([10, 12]), np.array([20, 22]))
    lo, hi = np.array([5.0, 6.0, -51.0]), np.array([9.0, 9.0, -49.0])
    assert set(bvh.query_cells(lo, hi)) == _brute_cells(g, surface, lo, hi) != set()
    assert 0 < bvh.refits - refits <= 4  # only the touched leaves


def test_grid_layout_and_paper_triangle_count():
    g = GridGeometry(37, 40, 8.0)
    assert g.triangle_count == 2808
    tris = triangle_nodes(g)
    assert tris.shape == (2808, 3) and tris.max() == g.node_count - 1
    xs, ys = g.node_xy()
    assert xs[0] == 4.0 and ys[0] == 4.0  # nodes are cell centres


def test_bilinear_heights_are_exact_on_planes_and_invalid_outside():
    g = GridGeometry(10, 8, 0.5, origin_x=1.0, origin_y=-2.0)
    xs, ys = g.node_xy()
    gx, gy = np.meshgrid(xs, ys)
    heights = 0.3 * gx - 0.2 * gy + 1.0
    qx = np.array([2.0, 3.3, 0.0, np.nan])
    qy = np.array([-1.0, 0.1, 0.0, 0.0])
    z, valid = bilinear_heights(g, heights, qx, qy)
    assert list(valid) == [True, True, False, False]
    np.testing.assert_allclose(z[:2], 0.3 * qx[:2] - 0.2 * qy[:2] + 1.0)
    assert np.isnan(z[2:]).all()


def _write_png16(path, values):
    import struct
    import zlib
    h, w = values.shape
    raw = b"".join(b"\x00" + values[r].astype(">u2").tobytes() for r in range(h))

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
    data += chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    path.write_bytes(data)


def test_initial_surface_from_files(tmp_path):
    g = GridGeometry(6, 4, 1.0)
    heights = np.arange(24, dtype=np.float64).reshape(4, 6)
    np.save(tmp_path / "h.npy", heights)
    np.testing.assert_array_equal(load_surface(g, str(tmp_path / "h.npy")), heights)
    _write_png16(tmp_path / "h.png", (heights * 1000).astype(np.uint16)[::-1])
    np.testing.assert_allclose(load_surface(g, str(tmp_path / "h.png"), height_scale=1e-3), heights)
    with pytest.raises(ValueError):
        load_surface(GridGeometry(5, 4, 1.0), str(tmp_path / "h.npy"))
    with pytest.raises(ValueError):
        load_surface(g, str(tmp_path / "missing.npy"))
    assert load_surface(g, "flat").sum() == 0.0


def test_core_imports_no_ros():
    import subprocess
    import sys
    code = ("import sys, terrain_deform.core, terrain_deform.core.scenes, terrain_deform.core.warmup; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'std_msgs')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=__import__("pathlib").Path(__file__).resolve().parents[2])
    assert result.returncode == 0, result.stdout + result.stderr


def test_column_contact_matches_a_numpy_twin():
    """Sphere against soil columns: vertical ray per node, penalty along the sphere's normal."""
    from terrain_deform.core.kernels import body_contacts
    from terrain_deform.core.model import build_model
    from terrain_deform.core.shapes import SPHERE
    from terrain_deform.core.state import MODE_DYNAMIC, Bodies, ContactSamples, Particles, StepLoads, step_loads
    rng = np.random.default_rng(8)
    n = 400
    pos = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.4, 0.1, n)])
    vel = rng.normal(0, 0.2, (n, 3))
    mass = np.full(n, 0.1)
    centre, radius, k, mu, slip = np.array([0.1, -0.2, 0.15]), 0.5, 1e4, 0.6, 0.05
    body_vel = np.array([[1.0, 0.0, -0.2]])
    omega = np.array([[0.0, 2.0, 0.5]])
    part_force = np.zeros((n, 3))
    force, torque, patch = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 5))
    touched = np.zeros(n, dtype=np.bool_)
    # Node samples: each its own particle, at the particle's plan position.
    weight = np.zeros((n, 4))
    weight[:, 0] = 1.0
    capacity = 200.0  # some samples reach it
    samples = ContactSamples(pos[:, :2].copy(), np.repeat(np.arange(n)[:, None], 4, axis=1), weight,
                             np.full(n, k), np.full(n, 1.0), np.full(n, 4e-4), np.zeros(n, dtype=np.int64))
    # Coulomb friction (no cohesion, full strength at once) and a column bearing `capacity`.
    model = build_model(GridGeometry(4, 4, 0.1), material_preset("sand"))._replace(
        friction_slip_speed=slip, cohesion=0.0, shear_modulus_k=0.0, yield_force=capacity)
    # Arrays laid out as the simulator's (and law_horizon given), so that the kernel compiled by
    # the warm-up is the one tested, and nothing compiles here.
    particles = Particles(pos, vel, mass, np.ones(n, dtype=np.bool_), np.arange(n, dtype=np.int64),
                          np.ascontiguousarray(pos[:, :2]), pos[:, 2].copy(), np.zeros(n, dtype=np.int64),
                          pos[:, 2].copy(), np.zeros(n), np.zeros(n))
    bodies = Bodies(centre[None], body_vel, np.array([[1.0, 0, 0, 0]]), omega, np.zeros((1, 3)), np.zeros((1, 3)),
                    np.array([SPHERE]), np.array([[radius, 0.0, 0.0]]), np.array([radius]), np.array([45.0]),
                    np.ones((1, 3)), np.array([MODE_DYNAMIC]), np.array([0.3]), np.array([mu]), np.zeros(1))
    loads = StepLoads(force, torque, patch, touched, np.zeros(n), step_loads(1, n).law)
    body_contacts(model, particles, samples, bodies, part_force, loads, 1e-3, 0.0)
    f_sum, t_sum = np.zeros(3), np.zeros(3)
    expected_particles = np.zeros((n, 3))
    for i in range(n):
        e = pos[i, :2] - centre[:2]
        if e @ e >= radius ** 2:
            continue
        half = np.sqrt(radius ** 2 - e @ e)
        if not (centre[2] - half < pos[i, 2] < centre[2] + half):
            continue
        q = np.array([pos[i, 0], pos[i, 1], centre[2] - half])
        normal = (centre - q) / radius
        r = q - centre
        v_rel = body_vel[0] + np.cross(omega[0], r) - vel[i]
        vn = v_rel @ normal
        m_eff = 45.0 * 0.1 / 45.1
        fn = min(k * (pos[i, 2] - q[2]) * half / radius - 2 * 0.3 * np.sqrt(k * m_eff) * vn, capacity)
        if fn <= 0:
            continue
        vt = v_rel - vn * normal
        f = fn * normal - mu * fn * min(np.linalg.norm(vt) / slip, 1.0) * vt / np.linalg.norm(vt)
        f_sum += f
        t_sum += np.cross(r, f)
        expected_particles[i, 2] = -max(f[2], 0.0)
    assert touched.sum() > 20
    np.testing.assert_allclose(force[0], f_sum, rtol=1e-10)
    np.testing.assert_allclose(torque[0], t_sum, rtol=1e-10)
    np.testing.assert_allclose(part_force, expected_particles, rtol=1e-10, atol=1e-12)


def test_a_2048_grid_steps_locally():
    sim = TerrainSimulator(GridGeometry(2048, 2048, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(20.0, 20.0, 0.3), velocity=(2.0, 0.0, 0.0)))
    for _ in range(5):
        report = sim.step()
    assert 0 < report.free_particles < 5000  # the work follows the body, not the grid
    assert report.bodies[0].in_contact
    assert np.all(np.isfinite(sim.surface[950:1050, 950:1050]))


def test_a_4096_grid_holds_its_terrain_in_16_bytes_a_node_and_steps_far_from_the_origin():
    """float32 heights and a tiled node index: no per-node int64, blocks only where bodies were."""
    g = GridGeometry(4096, 4096, 0.02)
    sim = TerrainSimulator(g, material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(80.0, 75.0, 0.3), velocity=(2.0, 0.0, 0.0)))
    for _ in range(10):
        report = sim.step()
    assert report.bodies[0].in_contact and 0 < report.free_particles < 5000
    assert sim.memory_bytes / g.node_count <= 16.0
    assert sim.soil.nodes.blocks_used <= 16  # the tiles under one body, not the map's 16 384
    # Every particle is found at its home node, and nodes without one say so.
    p = sim.particles
    np.testing.assert_array_equal(sim.soil.nodes.lookup(p.home), np.arange(len(p.home)))
    others = np.setdiff1d(np.arange(4000 * 4096 + 3700, 4000 * 4096 + 3800), p.home)
    assert np.all(sim.soil.nodes.lookup(others) == -1)


def test_compaction_keeps_the_node_index_in_step_with_the_particles():
    sim = TerrainSimulator(GridGeometry(200, 200, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(1.0, 2.0, 0.3), velocity=(2.0, 0.0, 0.0)))
    counts = []
    for _ in range(60):
        counts.append(sim.step().total_particles)
        p = sim.particles
        np.testing.assert_array_equal(sim.soil.nodes.lookup(p.home), np.arange(len(p.home)))
    assert min(counts[20:]) < max(counts[20:])  # particles were dropped as well as added


def test_callers_see_read_only_surfaces_and_copies_of_body_state():
    sim = TerrainSimulator(GridGeometry(32, 32, 0.05), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.2, 10.0, position=(0.8, 0.8, 0.5)))
    for view in (sim.surface, sim.heights, sim.initial_heights, sim.body_positions):
        with pytest.raises(ValueError):
            view[0] = 1.0
    state = sim.body_state("ball")
    state.position[2] = -5.0
    assert sim.body_state("ball").position[2] == 0.5
    sim.place_body("ball", (0.8, 0.8, 0.5), angular_velocity=(0.0, 3.0, 0.0))
    np.testing.assert_array_equal(sim.body_state("ball").angular_velocity, [0.0, 3.0, 0.0])


def test_a_body_of_its_own_friction_slides_further_than_one_of_the_soils():
    """RigidBody.friction overrides the material's for that body only."""
    distances = {}
    for friction in (None, 0.05):
        sim = TerrainSimulator(GridGeometry(200, 60, 0.02), material_preset("asphalt"))
        sim.add_body(RigidBody("puck", 0.1, 5.0, position=(0.5, 0.6, 0.1), friction=friction,
                                inertia=1e3))  # too heavy to spin up: it slides
        sim.place_body("puck", (0.5, 0.6, 0.1), (1.5, 0.0, 0.0))
        for _ in range(40):
            sim.step()
        distances[friction] = sim.body_state("puck").position[0] - 0.5
    assert distances[0.05] > 1.3 * distances[None]


def test_warm_up_compiles_every_kernel_a_step_takes():
    """After warm_up() no step compiles: the node's first callbacks do not stall."""
    import importlib
    import pkgutil

    import numba

    import terrain_deform.core as core
    from terrain_deform.core.warmup import warm_up
    modules = [importlib.import_module(f"terrain_deform.core.{m.name}") for m in pkgutil.iter_modules(core.__path__)]

    def signatures():
        return {f"{m.__name__}.{k}": len(v.signatures) for m in modules for k, v in vars(m).items()
                if isinstance(v, numba.core.registry.CPUDispatcher)}

    warm_up()
    before = signatures()
    for spacing, radius in ((0.02, 0.3), (0.25, 0.5)):  # node samples, cell samples
        sim = TerrainSimulator(GridGeometry(64, 64, spacing), material_preset("sand"))
        sim.add_body(RigidBody("ball", radius, 45.0, position=(32 * spacing, 32 * spacing, radius),
                                velocity=(1.0, 0.0, 0.0)))
        sim.explode((10 * spacing, 10 * spacing, 0.0), 0.05)
        for _ in range(40):
            sim.step()
    grown = {k: n for k, n in signatures().items() if n != before.get(k)}
    assert not grown, f"compiled after warm-up: {grown}"


def test_the_reports_ground_under_each_body_is_the_bilinear_height_of_the_grid():
    """shapes.lowest_points_over reads the ground under every body in one compiled call: the
    same numbers as grid.bilinear_heights, at edges, off the grid and at non-finite points."""
    from terrain_deform.core.grid import bilinear_heights
    from terrain_deform.core.shapes import SPHERE, lowest_points_over
    g = GridGeometry(37, 23, 0.05, origin_x=-0.3, origin_y=0.2)
    rng = np.random.default_rng(1)
    heights = rng.normal(0.0, 0.1, (23, 37)).astype(np.float32)
    x = np.concatenate([rng.uniform(-0.5, 2.2, 500), [np.nan, np.inf, 1e308, -0.3, -0.3 + 36.5 * 0.05]])
    y = np.concatenate([rng.uniform(0.0, 1.6, 500), [0.5, 0.5, 0.5, 0.2, 0.2 + 22.5 * 0.05]])
    n = len(x)
    lowest, ground = lowest_points_over(np.full(n, SPHERE), np.full((n, 3), 0.1), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                                        np.column_stack([x, y, np.ones(n)]), heights, g.origin_x, g.origin_y,
                                        g.resolution)
    expected, on_grid = bilinear_heights(g, heights, x, y)
    assert 200 < on_grid.sum() < n - 200  # points on and off the grid
    np.testing.assert_array_equal(ground, expected)  # NaN where off the grid, as there
    np.testing.assert_array_equal(lowest, 0.9)


def test_the_damped_substep_bound_is_where_symplectic_euler_stops_being_stable():
    """surface.damped_euler_bound against the eigenvalues of the update it bounds, the column's:
    v' = (v + h (-w2 x - c v)) / (1 + h g), x' = x + h v', with the damping c explicit and g
    implicit: stable just below the bound of (w2, c - g), unstable just above, for an undamped,
    a damped and an implicitly over-damped column (c < g)."""
    from terrain_deform.core.surface import damped_euler_bound

    def spectral_radius(h, omega2, explicit, implicit):
        relax = 1.0 / (1.0 + h * implicit)
        v_row = relax * np.array([-h * omega2, 1.0 - h * explicit])
        update = np.array([[1.0, 0.0], [0.0, 0.0]]) + np.outer([h, 1.0], v_row)
        return np.abs(np.linalg.eigvals(update)).max()

    for omega2, explicit, implicit in [(483750.0, 0.0, 0.0), (390000.0, 646.0, 0.0), (483750.0, 646.0, 429.0),
                                       (108750.0, 208.0, 429.0)]:
        h = damped_euler_bound(omega2, explicit - implicit)
        assert spectral_radius(0.999 * h, omega2, explicit, implicit) <= 1.0 + 1e-12
        assert spectral_radius(1.001 * h, omega2, explicit, implicit) > 1.0
    assert damped_euler_bound(4.0, 0.0) == pytest.approx(1.0)  # 2 / omega without damping


@pytest.mark.parametrize("restitution, substeps", [(0.3, 10), (0.05, 13), (1.0, 8)])
def test_a_bodys_penalty_damper_sets_the_substeps(restitution, substeps):
    """Sand at 2 cm: 0.9 of the damped bound of a column under a body (docs/MODEL.md,
    *Stepping*); a lower restitution's stiffer damper takes more substeps, none takes fewer than
    the soil and the body's own limit allow."""
    sim = TerrainSimulator(GridGeometry(64, 64, 0.02), material_preset("sand"))
    sim.add_body(RigidBody("ball", 0.3, 45.0, position=(0.6, 0.6, 0.3), restitution=restitution))
    assert math.ceil(sim.dt / sim._substep_length(True)) == substeps
