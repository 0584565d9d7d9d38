"""Saved maps: round trip, crash safety, integrity, path confinement, snapshots (no ROS)."""
import os
import pathlib

import numpy as np
import pytest

from terrain_deform.core import persistence
from terrain_deform.core.grid import GridGeometry
from terrain_deform.core.persistence import (
    MapError,
    SnapshotBuffers,
    confined_path,
    load_initial_surface,
    load_map,
    save_map,
)

GEOMETRY = GridGeometry(40, 30, 0.05, origin_x=-1.0, origin_y=2.0)


def _heights(seed=0):
    return np.random.default_rng(seed).normal(0.0, 0.1, (30, 40))


def test_a_saved_map_loads_back_with_its_metadata(tmp_path):
    heights = _heights()
    meta = save_map(tmp_path / "m", heights, GEOMETRY, "map", "sand", 12.5)
    assert meta.name == "map.yaml"
    terrain = load_map(tmp_path / "m")
    assert terrain.heights.dtype == np.float32
    np.testing.assert_allclose(terrain.heights, heights, atol=1e-6)
    assert (terrain.resolution, terrain.origin, terrain.frame_id, terrain.material, terrain.sim_time_s) == \
        (0.05, (-1.0, 2.0), "map", "sand", 12.5)
    assert terrain.matches(GEOMETRY) is None
    assert "grid has" in terrain.matches(GridGeometry(41, 30, 0.05, -1.0, 2.0))
    assert "resolution" in terrain.matches(GridGeometry(40, 30, 0.1, -1.0, 2.0))
    # The node's grid.initial_surface reads it too, and refuses one that does not fit.
    np.testing.assert_allclose(load_initial_surface(GEOMETRY, str(tmp_path / "m")), heights, atol=1e-6)
    with pytest.raises(MapError, match="does not fit"):
        load_initial_surface(GridGeometry(40, 30, 0.1), str(tmp_path / "m" / "map.yaml"))


def test_a_second_save_replaces_the_first_and_leaves_one_height_file(tmp_path):
    save_map(tmp_path, _heights(0), GEOMETRY, "map", "sand", 1.0)
    save_map(tmp_path, _heights(1), GEOMETRY, "map", "sand", 2.0)
    assert len(list(tmp_path.glob("*.npy"))) == 1
    assert not list(tmp_path.glob(".tmp-*"))
    np.testing.assert_allclose(load_map(tmp_path).heights, _heights(1), atol=1e-6)


@pytest.mark.parametrize("failing", ["heights", "map.yaml"])
def test_a_crash_during_a_save_leaves_the_previous_map_loadable(tmp_path, monkeypatch, failing):
    save_map(tmp_path, _heights(0), GEOMETRY, "map", "sand", 1.0)
    real_replace = os.replace

    def crash(src, dst):
        if (failing == "map.yaml") == (pathlib.Path(dst).name == "map.yaml"):
            raise OSError("simulated crash before the rename")
        return real_replace(src, dst)

    monkeypatch.setattr(persistence.os, "replace", crash)
    with pytest.raises(OSError):
        save_map(tmp_path, _heights(1), GEOMETRY, "map", "sand", 2.0)
    monkeypatch.undo()
    terrain = load_map(tmp_path)
    np.testing.assert_allclose(terrain.heights, _heights(0), atol=1e-6)
    assert terrain.sim_time_s == 1.0


def test_a_damaged_height_file_is_refused(tmp_path):
    save_map(tmp_path, _heights(), GEOMETRY, "map", "sand", 0.0)
    (image,) = tmp_path.glob("*.npy")
    data = bytearray(image.read_bytes())
    data[-3] ^= 0xFF
    image.write_bytes(bytes(data))
    with pytest.raises(MapError, match="CRC"):
        load_map(tmp_path)
    (tmp_path / "map.yaml").write_text("format_version: 1\nimage: missing.npy\n")
    with pytest.raises(MapError, match="missing or malformed"):
        load_map(tmp_path)
    with pytest.raises(MapError):
        load_map(tmp_path / "nowhere")


def test_map_names_are_confined_to_the_persistence_directory(tmp_path):
    root = tmp_path / "maps"
    root.mkdir()
    assert confined_path(root, "autosave") == (root / "autosave").resolve()
    assert confined_path(root, "site/day1") == (root / "site" / "day1").resolve()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (root / "link").symlink_to(outside)
    for name in ["", "..", "../elsewhere", "a/../../elsewhere", str(outside), "/etc", "link", "link/x", ".", "n" * 256]:
        with pytest.raises(MapError):
            confined_path(root, name)


def test_snapshots_equal_the_live_grid_at_a_cost_of_what_changed():
    live = _heights()
    buffers = SnapshotBuffers(live)
    rng = np.random.default_rng(3)
    for _ in range(20):
        for _ in range(int(rng.integers(0, 3))):
            r0, c0 = int(rng.integers(0, 30)), int(rng.integers(0, 40))
            r1, c1 = min(29, r0 + int(rng.integers(0, 5))), min(39, c0 + int(rng.integers(0, 5)))
            live[r0:r1 + 1, c0:c1 + 1] += rng.normal(0.0, 0.01)
            buffers.note_change((r0, c0, r1, c1))
        snapshot = buffers.take(live)
        np.testing.assert_array_equal(snapshot, live.astype(np.float32))
    live[:] = 0.0
    buffers.reset(live)
    np.testing.assert_array_equal(buffers.take(live), 0.0)
