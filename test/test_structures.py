"""Neighbour lists, the terrain BVH and the grid: exact against brute force, and the adaptive
(lazy) variants exact against rebuilding every step."""
import numpy as np
import pytest

from terrain_deform.core import GridGeometry, SphereBody, TerrainSimulator, material_preset
from terrain_deform.core.bvh import TerrainBVH
from terrain_deform.core.grid import bilinear_heights, hills_surface, load_surface, triangle_nodes
from terrain_deform.core.neighbors import NeighbourList, brute_force_pairs


def test_kdtree_pairs_equal_brute_force():
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 1, (300, 3)) * [1.0, 1.0, 0.2]
    nl = NeighbourList(cutoff=0.07, skin=0.03)
    nl.build(pos)
    listed = {(i, int(j)) for i in range(len(pos)) for j in nl.index[nl.start[i]:nl.start[i + 1]] if i < j}
    assert listed == brute_force_pairs(pos, 0.1)
    assert nl.pair_count() == len(listed)


def test_list_stays_exact_while_displacements_are_below_half_the_skin():
    """The documented rebuild bound: no pair can enter the cutoff unlisted."""
    rng = np.random.default_rng(1)
    cutoff, skin = 0.07, 0.03
    for trial in range(20):
        pos = rng.uniform(0, 1, (250, 3)) * [1.0, 1.0, 0.3]
        nl = NeighbourList(cutoff, skin)
        nl.build(pos)
        step = rng.normal(size=pos.shape)
        step *= (0.999 * skin / 2) / np.linalg.norm(step, axis=1, keepdims=True)
        moved = pos + step * rng.uniform(0, 1, (len(pos), 1))
        listed = {(i, int(j)) for i in range(len(pos)) for j in nl.index[nl.start[i]:nl.start[i + 1]] if i < j}
        assert brute_force_pairs(moved, cutoff) <= listed
    # And the bound is tight: moving two particles by more than skin/2 each can break it.
    pos = np.array([[0.0, 0, 0], [cutoff + skin + 1e-4, 0, 0]])
    nl = NeighbourList(cutoff, skin)
    nl.build(pos)
    moved = pos + np.array([[0.55 * skin, 0, 0], [-0.55 * skin, 0, 0]])
    assert brute_force_pairs(moved, cutoff) and nl.pair_count() == 0


def _run(optimise, steps=90, blast=True):
    sim = TerrainSimulator(GridGeometry(48, 48, 0.02), material_preset("sand"), optimise=optimise)
    sim.add_body(SphereBody("ball", 0.1, 8.0, position=(0.3, 0.48, 0.1), velocity=(1.5, 0.0, 0.0)))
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
    np.testing.assert_allclose(lazy.body_pos, eager.body_pos, atol=1e-9)
    assert lazy.bvh.refits < eager.bvh.refits
    assert lazy.timers.neighbour_builds < eager.timers.neighbour_builds
    if not blast:  # a rolling body: list and tree outlive several steps
        assert lazy.timers.neighbour_builds < eager.timers.neighbour_builds / 2
        assert lazy.bvh.refits < eager.bvh.refits / 3


def test_simulation_is_deterministic():
    a, b = _run(True, 40), _run(True, 40)
    assert np.array_equal(a.surface, b.surface)
    assert np.array_equal(a.body_pos, b.body_pos)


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
    surface = hills_surface(g, amplitude=2.0, seed=4)
    bvh = TerrainBVH(g, surface)
    rng = np.random.default_rng(5)
    for _ in range(40):
        centre = rng.uniform([-3, 2, -2], [20, 20, 2])
        half = rng.uniform(0.1, 4.0, 3)
        assert set(bvh.query_cells(centre - half, centre + half)) == _brute_cells(g, surface, centre - half, centre + half)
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
                            cwd=__import__("pathlib").Path(__file__).resolve().parents[1])
    assert result.returncode == 0, result.stdout + result.stderr


def test_closest_point_matches_dense_sampling_of_the_triangle():
    from terrain_deform.core.kernels import closest_point_triangle
    rng = np.random.default_rng(8)
    uv = rng.random((20000, 2))
    uv = np.where(uv.sum(axis=1, keepdims=True) > 1.0, 1.0 - uv, uv)
    for _ in range(30):
        a, b, c = rng.normal(size=(3, 3))
        p = rng.normal(size=3) * 2.0
        u, v, w, feature = closest_point_triangle(p, a, b, c)
        assert min(u, v, w) >= -1e-12 and abs(u + v + w - 1.0) < 1e-12
        q = u * a + v * b + w * c
        samples = a + uv[:, :1] * (b - a) + uv[:, 1:] * (c - a)
        best = np.min(np.linalg.norm(samples - p, axis=1))
        assert np.linalg.norm(q - p) <= best + 1e-12
        assert np.linalg.norm(q - p) == pytest.approx(best, abs=0.02)
        assert feature in (0, 1, 2)


def test_a_2048_grid_steps_locally():
    sim = TerrainSimulator(GridGeometry(2048, 2048, 0.02), material_preset("sand"))
    sim.add_body(SphereBody("ball", 0.3, 45.0, position=(20.0, 20.0, 0.3), velocity=(2.0, 0.0, 0.0)))
    for _ in range(5):
        report = sim.step()
    assert 0 < report.free_particles < 5000  # the work follows the body, not the grid
    assert report.bodies[0].in_contact
    assert np.all(np.isfinite(sim.surface[950:1050, 950:1050]))
