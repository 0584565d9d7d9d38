"""The map topics' schedule (shell.schedule), without rclpy: what a latched consumer holds."""
from __future__ import annotations

import numpy as np

from terrain_deform.shell.schedule import MapSchedule

RATE_HZ, FULL_PERIOD_S = 5.0, 1.0


class LatchedConsumer:
    """Holds what a transient_local depth-1 subscriber of the full map holds, and applies the
    updates it receives to it, as a HeightMap consumer does; `full_only` is what a grid_map
    consumer of terrain/grid_map alone sees."""

    def __init__(self, terrain):
        self.full = terrain.copy()
        self.merged = terrain.copy()

    def receive(self, publication, terrain):
        if publication.full_heightmap:
            self.full = terrain.copy()
            self.merged = terrain.copy()
        if publication.heightmap_update is not None:
            r0, c0, r1, c1 = publication.heightmap_update
            self.merged[r0:r1 + 1, c0:c1 + 1] = terrain[r0:r1 + 1, c0:c1 + 1]


def run(schedule, terrain, consumer, changes, seconds, dt=1 / 60):
    """Step for `seconds`; changes(t) returns a box that changed at t (or None) and the terrain
    is written there."""
    t = 0.0
    rng = np.random.default_rng(0)
    while t < seconds:
        box = changes(t)
        if box is not None:
            r0, c0, r1, c1 = box
            terrain[r0:r1 + 1, c0:c1 + 1] += rng.normal(0.0, 0.01, (r1 - r0 + 1, c1 - c0 + 1))
        schedule.note_change(box)
        due = schedule.due(t, RATE_HZ, FULL_PERIOD_S)
        if due is not None:
            consumer.receive(due, terrain)
        t += dt


def test_a_change_that_ends_between_full_maps_reaches_the_latched_full_map():
    terrain = np.zeros((40, 40))
    schedule = MapSchedule()
    first = schedule.due(0.0, RATE_HZ, FULL_PERIOD_S, force=True)
    assert first is not None and first.full_heightmap and first.full_grid_map
    consumer = LatchedConsumer(terrain)
    # A crater forms from 1.0 s to 1.3 s: it ends well inside a full-map period.
    run(schedule, terrain, consumer, lambda t: (5, 5, 20, 20) if 1.0 <= t < 1.3 else None, seconds=8.0)
    assert np.array_equal(consumer.full, terrain), "the latched full map lags the terrain"
    assert np.array_equal(consumer.merged, terrain)


def test_full_maps_stay_at_most_one_a_period_and_updates_at_most_the_rate():
    schedule = MapSchedule()
    schedule.due(0.0, RATE_HZ, FULL_PERIOD_S, force=True)
    fulls, updates = [], []
    t = 0.0
    while t < 10.0:  # changing every step
        schedule.note_change((1, 1, 3, 3))
        due = schedule.due(t, RATE_HZ, FULL_PERIOD_S)
        if due is not None:
            if due.full_heightmap:
                fulls.append(t)
            if due.heightmap_update is not None:
                updates.append(t)
        t += 1 / 60
    assert np.all(np.diff(fulls) >= FULL_PERIOD_S - 1e-9) and len(fulls) >= 9
    # Updates keep the rate; a full map carries its update with it (the updates topic's own
    # consumers see every change), so only those come closer.
    between = [b for a, b in zip(updates, updates[1:]) if b - a < 1 / RATE_HZ - 1e-9]
    assert set(between) <= set(fulls) and len(updates) >= 45


def test_an_idle_terrain_publishes_nothing_after_the_last_full_map():
    schedule = MapSchedule()
    schedule.due(0.0, RATE_HZ, FULL_PERIOD_S, force=True)
    schedule.note_change((0, 0, 1, 1))
    published = [schedule.due(t, RATE_HZ, FULL_PERIOD_S) for t in np.arange(0.5, 20.0, 1 / 60)]
    published = [p for p in published if p is not None]
    assert len(published) == 2  # the update at once, the full map when the period has passed
    assert published[0].heightmap_update == (0, 0, 1, 1) and not published[0].full_heightmap
    assert published[1].full_heightmap and published[1].heightmap_update is None


def test_contact_loads_alone_refresh_the_grid_map_but_not_the_heightmap():
    schedule = MapSchedule()
    schedule.due(0.0, RATE_HZ, FULL_PERIOD_S, force=True)
    schedule.note_change(None, (2, 2, 4, 4))
    first = schedule.due(0.5, RATE_HZ, FULL_PERIOD_S)
    assert first is not None and first.grid_map_update == (2, 2, 4, 4) and first.heightmap_update is None
    later = schedule.due(1.5, RATE_HZ, FULL_PERIOD_S)
    assert later is not None and later.full_grid_map and not later.full_heightmap


def test_a_zero_rate_publishes_only_forced_and_newcomer_maps():
    schedule = MapSchedule()
    schedule.note_change((0, 0, 1, 1))
    assert schedule.due(5.0, 0.0, FULL_PERIOD_S) is None
    assert schedule.due(5.0, 0.0, FULL_PERIOD_S, newcomer=True).full_heightmap


def test_the_schedule_loads_neither_numba_nor_rclpy():
    import subprocess
    import sys
    code = ("import sys, terrain_deform.shell.schedule, terrain_deform.core.grid\n"
            "print(sorted(m for m in ('numba', 'rclpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
