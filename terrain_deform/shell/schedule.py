"""When the map topics publish: incremental updates at a bounded rate, latched full maps at a
bounded period, and never a latched full map that is older than the terrain.

A latched topic's last message is all a late or a full-map-only consumer (grid_map's
`fromMessage`, nav2's static layer) ever sees, so a change that ends between two full
publications must still reach the full topic once the period has passed: the schedule keeps a
"full map stale" flag per topic until a full map carries the change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.grid import union_box  # numpy only: core.grid loads no kernel

Box = tuple[int, int, int, int]  # (row0, col0, row1, col1), inclusive node indices


@dataclass(frozen=True)
class MapPublication:
    """What to publish now: the full HeightMap, the full GridMap, and the update boxes."""

    full_heightmap: bool
    full_grid_map: bool
    heightmap_update: Box | None  # heights changed since the last publication
    grid_map_update: Box | None  # GridMap layers (heights or contact loads) changed


class MapSchedule:
    """The heightmap and GridMap schedule. note_change() after each step; due(now, ...) on each
    tick returns what to publish (None: nothing) and counts it as published."""

    def __init__(self) -> None:
        self.height_box: Box | None = None
        self.layer_box: Box | None = None
        # The latched full maps lag the terrain (a change they do not carry yet).
        self.heightmap_stale = False
        self.grid_map_stale = False
        self.last_publication = -math.inf
        self.last_full = -math.inf

    def note_change(self, height_box: Box | None, load_box: Box | None = None) -> None:
        """Heights changed over height_box, contact loads over load_box (either None)."""
        if height_box is not None:
            self.height_box = union_box(self.height_box, height_box)
            self.heightmap_stale = True
        if height_box is not None or load_box is not None:
            self.layer_box = union_box(union_box(self.layer_box, height_box), load_box)
            self.grid_map_stale = True

    def replaced(self, whole: Box) -> None:
        """The whole terrain changed (reset, load)."""
        self.note_change(whole, whole)

    def due(self, now: float, rate_hz: float, full_period_s: float, force: bool = False,
            newcomer: bool = False) -> MapPublication | None:
        """force: publish the full maps now (start, reset); newcomer: a new subscriber came (its
        latched sample is already current, but the middleware's is republished for it)."""
        changed = self.height_box is not None or self.layer_box is not None
        stale = self.heightmap_stale or self.grid_map_stale
        rate_open = rate_hz > 0.0 and now - self.last_publication >= 1.0 / rate_hz
        full_open = rate_hz > 0.0 and now - self.last_full >= full_period_s
        full = force or newcomer or (stale and full_open)
        if not full and not (changed and rate_open):
            return None
        publication = MapPublication(
            full_heightmap=force or newcomer or (full and self.heightmap_stale),
            full_grid_map=full,
            heightmap_update=self.height_box if rate_open or full else None,
            grid_map_update=self.layer_box if rate_open or full else None)
        if publication.heightmap_update is not None or publication.grid_map_update is not None or full:
            self.height_box = None
            self.layer_box = None
            self.last_publication = now
        if full:
            self.heightmap_stale = self.grid_map_stale = False
            self.last_full = now
        return publication
