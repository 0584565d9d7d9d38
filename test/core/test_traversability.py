"""The traversability cost map: the plane fit, step and roughness against their definitions,
costs on planes and steps, incremental updates equal to full ones, and a real crater and rut."""
import math

import numpy as np
import pytest

from terrain_deform.core import GridGeometry, RigidBody, TerrainSimulator, material_preset
from terrain_deform.core.grid import union_box
from terrain_deform.core.traversability import LETHAL, UNKNOWN, TraversabilityMap

SPACING = 0.02


def node_grid(geometry):
    xs, ys = geometry.node_xy()
    return np.meshgrid(xs, ys)


def reference_features(z, half, resolution):
    """Slope, step and roughness straight from the definitions, by lstsq over each window."""
    rows, cols = z.shape
    out = np.zeros((3, rows, cols))
    for r in range(rows):
        for c in range(cols):
            r0, r1, c0, c1 = max(0, r - half), min(rows - 1, r + half), max(0, c - half), min(cols - 1, c + half)
            window = z[r0:r1 + 1, c0:c1 + 1].astype(np.float64).ravel()
            y, x = np.mgrid[r0:r1 + 1, c0:c1 + 1] * resolution
            design = np.c_[x.ravel(), y.ravel(), np.ones(window.size)]
            plane = np.linalg.lstsq(design, window, rcond=None)[0]
            a, b = plane[:2]
            residual = window - design @ plane
            span = abs(a) * (c1 - c0) * resolution + abs(b) * (r1 - r0) * resolution
            out[0, r, c] = math.degrees(math.atan(math.hypot(a, b)))
            out[1, r, c] = max(0.0, window.max() - window.min() - span)
            out[2, r, c] = math.sqrt(np.mean(residual * residual))
    return out


def test_features_match_the_definitions_also_where_windows_are_clipped():
    g = GridGeometry(30, 22, 0.05, origin_x=-3.0, origin_y=7.0)
    rng = np.random.default_rng(3)
    x, y = node_grid(g)
    z = (0.2 * x - 0.1 * y + 0.3 * np.sin(3.0 * x) + rng.normal(0.0, 0.01, x.shape) + 250.0).astype(np.float32)
    costs = TraversabilityMap(g, footprint_radius_m=0.2)
    slope, step, roughness = costs.features(z)
    expected = reference_features(z, costs.window_half_width, g.resolution)
    np.testing.assert_allclose(slope, expected[0], atol=0.02)
    np.testing.assert_allclose(step, expected[1], atol=1e-4)
    np.testing.assert_allclose(roughness, expected[2], atol=1e-4)


@pytest.mark.parametrize("height", [0.0, 123.4])
def test_flat_ground_costs_nothing(height):
    g = GridGeometry(60, 40, SPACING)
    costs = TraversabilityMap(g)
    assert (costs.cost == UNKNOWN).all()  # nothing known before the first update
    assert costs.update(np.full((40, 60), height, dtype=np.float32)) == (0, 0, 39, 59)
    assert (costs.cost == 0).all()


@pytest.mark.parametrize("slope_deg, lethal", [(12.0, False), (24.0, False), (35.0, True)])
def test_uniform_plane_slope(slope_deg, lethal):
    g = GridGeometry(80, 70, SPACING)
    x, y = node_grid(g)
    heading = math.radians(35.0)
    gradient = math.tan(math.radians(slope_deg))
    z = (gradient * (math.cos(heading) * x + math.sin(heading) * y)).astype(np.float32)
    costs = TraversabilityMap(g)
    costs.update(z)
    slope, step, roughness = costs.features(z)
    assert np.abs(slope - math.degrees(math.atan(gradient))).max() < 0.5
    assert step.max() < 1e-3  # the plane explains the whole relief
    assert roughness.max() < 1e-3
    if lethal:
        assert (costs.cost == LETHAL).all()
    else:
        assert costs.cost.max() <= round(99 * slope_deg / 30.0 / 3.0) + 1
        assert costs.cost.min() >= 0


def step_surface(g, height):
    """Flat ground with a step of `height` along x = 0.8 m."""
    x, _ = node_grid(g)
    return np.where(x > 0.8, height, 0.0).astype(np.float32), np.abs(x - 0.8)


@pytest.mark.parametrize("height", [0.03, 0.15, 0.3])
def test_step_on_flat_ground(height):
    g = GridGeometry(80, 40, SPACING)
    z, distance = step_surface(g, height)
    costs = TraversabilityMap(g)  # 0.1 m step, 0.3 m footprint
    costs.update(z)
    _, step, _ = costs.features(z)
    near = distance < costs.footprint_radius_m
    # The plane across the edge explains part of the jump; next to the window's rim hardly any.
    assert step[near].max() == pytest.approx(height, rel=0.25)
    assert (step[~near] == 0).all()
    assert (costs.cost[~near] == 0).all()
    if height > 1.2 * costs.max_step_m:
        assert (costs.cost[near] == LETHAL).any()
    else:
        assert costs.cost.max() < 50


def test_incremental_updates_equal_a_full_recompute():
    g = GridGeometry(120, 90, SPACING, origin_x=4.0, origin_y=-2.0)
    rng = np.random.default_rng(7)
    x, y = node_grid(g)
    z = (0.15 * np.sin(2.0 * x) * np.cos(1.5 * y) + rng.normal(0.0, 0.003, x.shape)).astype(np.float32)
    costs = TraversabilityMap(g, max_step_m=0.05)
    costs.update(z)
    assert costs.update(z) is None  # no box after the first update: nothing changed
    half = costs.window_half_width
    boxes = [(40, 50, 60, 75), (0, 0, 5, 8), (85, 110, 89, 119), (0, 100, 89, 104), (30, 0, 33, 119), (44, 60, 44, 60)]
    for r0, c0, r1, c1 in boxes:
        z[r0:r1 + 1, c0:c1 + 1] += rng.normal(0.0, 0.04, (r1 - r0 + 1, c1 - c0 + 1)).astype(np.float32)
        before = costs.cost.copy()
        recomputed = costs.update(z, (r0, c0, r1, c1))
        assert recomputed == (max(r0 - half, 0), max(c0 - half, 0), min(r1 + half, 89), min(c1 + half, 119))
        outside = np.ones(z.shape, dtype=bool)
        outside[recomputed[0]:recomputed[2] + 1, recomputed[1]:recomputed[3] + 1] = False
        assert np.array_equal(costs.cost[outside], before[outside])
        full = TraversabilityMap(g, max_step_m=0.05)
        full.update(z)
        assert np.array_equal(costs.cost, full.cost)
    assert (costs.cost == LETHAL).any() and (costs.cost < LETHAL).any()
    assert costs.update(z, (200, 200, 210, 210)) is None  # off the grid


def test_set_limits_recomputes_everything_and_rejects_bad_limits():
    g = GridGeometry(80, 40, SPACING)
    z, _ = step_surface(g, 0.15)
    costs = TraversabilityMap(g)
    costs.update(z)
    assert (costs.cost == LETHAL).any()
    costs.set_limits(30.0, 0.5, 0.3)
    assert costs.max_roughness_m == pytest.approx(0.5 / 3.0)
    assert costs.update(z, (0, 0, 0, 0)) == (0, 0, 39, 79)
    assert not (costs.cost == LETHAL).any()
    for bad in [(0.0, 0.1, 0.3), (90.0, 0.1, 0.3), (30.0, -0.1, 0.3), (30.0, 0.1, 0.0), (30.0, math.nan, 0.3),
                (30.0, 0.1, math.inf)]:
        with pytest.raises(ValueError):
            costs.set_limits(*bad)
    with pytest.raises(ValueError):
        costs.set_limits(30.0, 0.1, 0.3, max_roughness_m=0.0)
    with pytest.raises(ValueError):
        costs.update(np.zeros((40, 79)))


def test_cost_at_and_unknown_cells():
    g = GridGeometry(60, 50, SPACING, origin_x=1.0, origin_y=2.0)
    rng = np.random.default_rng(11)
    z = rng.normal(0.0, 0.05, (50, 60)).astype(np.float32)
    costs = TraversabilityMap(g)
    costs.update(z)
    assert (costs.cost >= 0).all()  # finite heights: never unknown
    xs, ys = g.node_xy()
    for row, col in [(0, 0), (49, 59), (20, 33)]:
        assert costs.cost_at(xs[col] + 0.004, ys[row] - 0.004) == costs.cost[row, col]
    for x, y in [(0.99, 2.5), (1.5, 1.9), (1.0 + 60 * SPACING + 0.01, 2.5), (1.5, 3.01), (math.nan, 2.5)]:
        assert costs.cost_at(x, y) == UNKNOWN
    z[25, 30] = np.nan
    costs.update(z, (25, 30, 25, 30))
    half = costs.window_half_width
    unknown = np.zeros(z.shape, dtype=bool)
    unknown[25 - half:25 + half + 1, 30 - half:30 + half + 1] = True
    assert (costs.cost[unknown] == UNKNOWN).all()
    assert (costs.cost[~unknown] >= 0).all()
    assert costs.cost_at(xs[30], ys[25]) == UNKNOWN


def updated_after(sim, costs, steps, box=None):
    """Step sim until it settles (at most `steps`), then update costs with the boxes changed since
    the last update (box: those of earlier steps)."""
    for _ in range(steps):
        box = union_box(box, sim.step().changed_box)
        if sim.settled:
            break
    costs.update(sim.surface, box)
    return box


CRATER_CENTRE = (2.56, 2.56)


@pytest.fixture(scope="module")
def crater():
    """A 20 kg charge on sand at 2 cm: a crater about 2 m wide and 0.5 m deep."""
    g = GridGeometry(256, 256, SPACING)
    sim = TerrainSimulator(g, material_preset("sand"), dt=1.0 / 60.0)
    costs = TraversabilityMap(g)
    costs.update(sim.surface)
    sim.explode((*CRATER_CENTRE, 0.0), 20.0)
    box = updated_after(sim, costs, 120)
    assert sim.settled
    x, y = node_grid(g)
    return sim, costs, box, np.hypot(x - CRATER_CENTRE[0], y - CRATER_CENTRE[1])


@pytest.fixture(scope="module")
def rut():
    """A kinematic wheel (r 0.15 m, 0.1 m wide) pressed 2 cm into sand and dragged 1 m along x."""
    g = GridGeometry(96, 48, SPACING)
    sim = TerrainSimulator(g, material_preset("sand"), dt=1.0 / 60.0)
    radius, sinkage, y, x = 0.15, 0.02, 0.48, 0.3
    sim.add_body(RigidBody("wheel", radius, 120.0 / 9.81, mode="kinematic", shape="cylinder", width=0.1,
                           position=(x, y, radius + 0.01)))
    costs = TraversabilityMap(g)
    costs.update(sim.surface)
    box = None
    for k in range(15):  # pressed in over a quarter second
        sim.set_body_pose("wheel", (x, y, radius + 0.01 - (0.01 + sinkage) * (k + 1) / 15))
        box = union_box(box, sim.step().changed_box)
    for _ in range(120):  # dragged at 0.5 m/s
        x += 0.5 * sim.dt
        sim.set_body_pose("wheel", (x, y, radius - sinkage))
        box = union_box(box, sim.step().changed_box)
    sim.set_body_pose("wheel", (x, y, 0.5))  # lifted off
    updated_after(sim, costs, 20, box)
    return sim, costs


def test_crater_walls_are_lethal_its_floor_costly_and_far_ground_free(crater, rut):
    sim, costs, box, distance = crater
    full = TraversabilityMap(sim.geometry)
    full.update(sim.surface)
    assert np.array_equal(costs.cost, full.cost)  # the changed boxes held the whole crater
    slope, _, _ = costs.features(sim.surface)
    depth = sim.initial_heights - sim.surface
    assert depth.max() > 0.3
    # The walls, between the floor and the lip (~1 m out), stand at the relaxed angle of repose.
    wall = (distance > 0.55) & (distance < 0.85)
    assert np.mean(costs.cost[wall] == LETHAL) > 0.9
    assert slope[wall].mean() > 30.0
    x, y = node_grid(sim.geometry)
    bearing = np.arctan2(y - CRATER_CENTRE[1], x - CRATER_CENTRE[0])
    sector = ((bearing + np.pi) / (2 * np.pi) * 16).astype(int) % 16
    for k in range(16):  # a closed ring: no way in on any bearing
        assert (costs.cost[wall & (sector == k)] == LETHAL).mean() > 0.5
    floor = costs.cost[distance < 0.3]
    rut_sim, rut_costs = rut
    rutted = np.abs(rut_sim.surface - rut_sim.initial_heights) > 0.002
    assert floor.mean() > 30 and floor.mean() > 1.5 * rut_costs.cost[rutted].mean()
    assert (floor < LETHAL).all()  # a shallow bowl, slopes below the limit
    assert (costs.cost[distance > 2.0] == 0).all()


def test_a_shallow_rut_stays_cheap(rut):
    sim, costs = rut
    change = sim.surface - sim.initial_heights
    assert change.min() < -0.015  # the rut
    assert change.max() > 0.005  # and its berms
    touched = np.abs(change) > 0.002
    assert touched.sum() > 300
    assert costs.cost.min() >= 0
    assert costs.cost[touched].max() < 50
    assert costs.cost.max() < LETHAL
    full = TraversabilityMap(sim.geometry)
    full.update(sim.surface)
    assert np.array_equal(costs.cost, full.cost)


def test_changed_boxes_apart_stay_apart_and_overlapping_ones_merge():
    from terrain_deform.core.grid import MAX_SEPARATE_BOXES, add_box
    boxes = []
    for wheel in range(4):  # four wheels two metres apart at 2 cm
        boxes = add_box(boxes, (10, 100 * wheel, 20, 100 * wheel + 10), margin=15)
    assert len(boxes) == 4
    boxes = add_box(boxes, (15, 5, 25, 30), margin=15)  # the first wheel again, a little further
    assert len(boxes) == 4 and (10, 0, 25, 30) in boxes
    boxes = add_box(boxes, (0, 0, 30, 400), margin=0)  # a crater over all of them
    assert boxes == [(0, 0, 30, 400)]
    many = []
    for k in range(MAX_SEPARATE_BOXES + 1):
        many = add_box(many, (0, 100 * k, 1, 100 * k + 1))
    assert len(many) == 1 and many[0] == (0, 0, 1, 100 * MAX_SEPARATE_BOXES + 1)
