"""Saving and loading the terrain inside one directory, with a background autosave (ROS-free).

The node hands over the live surface; MapStore confines names to its directory, keeps the
snapshot buffers current from the changed boxes the simulator reports, and writes autosaves on
one worker thread, so a step only pays for copying what changed since the last snapshot.
"""
from __future__ import annotations

import logging
import pathlib
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from ..core.grid import GridGeometry
from ..core.persistence import MapError, SnapshotBuffers, TerrainMap, confined_path, load_map, save_map

log = logging.getLogger(__name__)


class MapStore:
    def __init__(self, directory: str, geometry: GridGeometry, frame_id: str, material: str,
                 surface: np.ndarray, autosave_name: str = "autosave"):
        self.directory = pathlib.Path(directory).expanduser()
        self.geometry = geometry
        self.frame_id = frame_id
        self.material = material
        self.autosave_name = autosave_name
        confined_path(self.directory, autosave_name)  # refuse a bad name at start, not at the first save
        self._snapshots = SnapshotBuffers(surface)
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="terrain_autosave")
        self._in_flight: Future | None = None
        self._lock = threading.Lock()
        self.autosaves = 0
        self.autosave_failures = 0
        self.autosaves_skipped = 0  # due while the previous one was still writing
        self.max_snapshot_ms = 0.0  # the longest a snapshot held the step
        self.last_autosave_wall: float | None = None
        self._world_saves: dict = {}  # map directory: core.world_maps.SaveState of its last save

    def path(self, name: str) -> pathlib.Path:
        """The map directory for name; PathError when the name would leave the directory."""
        self.directory.mkdir(parents=True, exist_ok=True)
        return confined_path(self.directory, name)

    def note_change(self, box) -> None:
        self._snapshots.note_change(box)

    def terrain_replaced(self, surface: np.ndarray) -> None:
        self.wait()  # the buffer being written must not be refreshed under the writer
        self._snapshots.reset(surface)

    def save(self, name: str, surface: np.ndarray, sim_time_s: float) -> pathlib.Path:
        """Synchronous save (the caller waits for the write)."""
        target = self.path(name)
        return save_map(target, surface, self.geometry, self.frame_id, self.material, sim_time_s)

    def load(self, name: str) -> TerrainMap:
        terrain = load_map(self.path(name))
        mismatch = terrain.matches(self.geometry)
        if mismatch:
            raise MapError(f"map {name!r} does not fit this grid: {mismatch}")
        return terrain

    # A world (core.world) is saved as its changed tiles (core.world_maps), each save into a
    # directory writing only what changed since the last one into it, in the caller's thread.
    def save_world(self, name: str, world, sim_time_s: float) -> pathlib.Path:
        from ..core.world_maps import save_world
        target = self.path(name)
        written, self._world_saves[target] = save_world(target, world, self.frame_id, self.material, sim_time_s,
                                                        self._world_saves.get(target))
        return written

    def load_world(self, name: str, world):
        from ..core.world_maps import load_world
        target = self.path(name)
        saved = load_world(target, world)
        self._world_saves[target] = saved.state
        return saved

    def autosave_world(self, world, sim_time_s: float) -> None:
        """A save into the autosave directory (MapError or OSError: the caller counts the failure)."""
        self.save_world(self.autosave_name, world, sim_time_s)
        self.autosaves += 1
        self.last_autosave_wall = time.time()

    def autosave(self, surface: np.ndarray, sim_time_s: float) -> bool:
        """Start a background save unless one is still writing; False when skipped."""
        if self._in_flight is not None and not self._in_flight.done():
            self.autosaves_skipped += 1
            return False
        target = self.path(self.autosave_name)
        t0 = time.perf_counter()
        snapshot = self._snapshots.take(surface)
        self.max_snapshot_ms = max(self.max_snapshot_ms, (time.perf_counter() - t0) * 1e3)
        self._in_flight = self._worker.submit(save_map, target, snapshot, self.geometry, self.frame_id,
                                              self.material, sim_time_s)
        self._in_flight.add_done_callback(self._autosave_done)
        return True

    def _autosave_done(self, future: Future) -> None:
        error = future.exception()
        with self._lock:
            if error is None:
                self.autosaves += 1
                self.last_autosave_wall = time.time()
            else:
                self.autosave_failures += 1
        if error is not None:
            log.error("autosave to %s failed: %s", self.directory / self.autosave_name, error)

    def wait(self, timeout_s: float = 60.0) -> None:
        if self._in_flight is not None:
            try:
                self._in_flight.result(timeout=timeout_s)
            except Exception:  # already counted and logged by _autosave_done
                pass

    def close(self) -> None:
        """Let a running save finish (it is the newest state on disk), then stop the worker."""
        self.wait()
        self._worker.shutdown(wait=True)
