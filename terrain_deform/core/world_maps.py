"""Saved worlds (core.world): the tiles whose ground differs from the base, in a Zarr store.

A world's map directory holds world.json and tiles.zarr. Each save adds a layer to the store:
two world-sized Zarr arrays (static heights, disturbance; float32, one chunk a tile, zstd with a
CRC-32C) holding only the tiles changed since the last save into that directory, and the tiles
that went back to their base listed in world.json. Loading reads the layers in order, a later
tile over an earlier one. So a save costs what changed since the last one, never the world.

Writes are crash-safe as core.persistence's maps are: a layer is written under a new name and
fsynced, then world.json, which lists the layers, is replaced atomically (the commit); layers it
no longer lists are removed after. A crash at any point leaves the previous save loadable. After
MAX_LAYERS layers a save writes every kept tile as one layer instead (so a load reads a bounded
number of layers).
"""
from __future__ import annotations

import datetime
import json
import os
import pathlib
import shutil
import uuid
from dataclasses import dataclass, field

import numpy as np

from .persistence import MapError, _write_atomic
from .world import ElevationBase, FlatBase, TiledWorld

WORLD_FILE = "world.json"
TILES_DIR = "tiles.zarr"
FORMAT_VERSION = 1
MAX_LAYERS = 32


@dataclass
class SaveState:
    """What the last save into one directory wrote, so the next writes only what changed: the
    store's put number and generation then, and each window tile's content."""
    puts: int = -1
    generation: int = -1
    window: dict = field(default_factory=dict)  # key: bytes of (surface, disturbance) as saved
    layers: list = field(default_factory=list)  # world.json's layers after that save


@dataclass(frozen=True)
class SavedWorld:
    tiles: dict  # (tile row, tile column): (heights, disturbance), float32
    sim_time_s: float
    state: SaveState


def _zarr():
    try:
        import zarr
        from zarr.codecs import Crc32cCodec, ZstdCodec
    except ImportError as error:  # pragma: no cover - make setup installs it
        raise MapError("saving and loading a world needs zarr (pip install terrain_deform[world])") from error
    return zarr, [ZstdCodec(level=1), Crc32cCodec()]


def describe(world: TiledWorld) -> dict:
    """What a saved world must match to load into this one."""
    e = world.extent
    base = world.base
    if isinstance(base, ElevationBase):
        base_spec = {"kind": "elevation", "path": base.path, "offset": list(base.offset),
                     "height_scale": base.height_scale}
    elif isinstance(base, FlatBase):
        base_spec = {"kind": "flat", "height": base.height}
    else:
        base_spec = {"kind": type(base).__name__}
    return {"size": [e.size_x, e.size_y], "resolution": e.resolution, "origin": [e.origin_x, e.origin_y],
            "tile_nodes": world.tile_nodes, "base": base_spec}


def save_world(directory: pathlib.Path, world: TiledWorld, frame_id: str, material: str, sim_time_s: float,
               state: SaveState | None = None) -> tuple[pathlib.Path, SaveState]:
    """Save the world's changed tiles into directory (the window's as it looks now); with the
    state of the last save into it, only what changed since. Returns world.json and the new state."""
    zarr, codecs = _zarr()
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    meta_path = directory / WORLD_FILE
    previous = _read_meta(meta_path) if meta_path.exists() else None
    store = world.store
    incremental = (state is not None and previous is not None and previous.get("layers") == state.layers
                   and state.generation == store.generation and len(state.layers) < MAX_LAYERS
                   and previous.get("world") == describe(world))
    window = world.window_tiles()
    in_window = set(window)
    contents = {key: _content(h, d) for key, (h, d, _) in window.items()}
    # Each tile to write: (heights, disturbance), or None where it is the base again.
    changes: dict = {}
    if incremental:
        assert state is not None
        for key in store.put_since(state.puts):
            if key not in in_window:
                changes[key] = store.tiles.get(key)
        for key, (h, d, base) in window.items():
            if state.window.get(key) != contents[key]:
                changes[key] = None if _is_base(h, d, base) else (h, d)
        layers = list(state.layers)
    else:
        for key, ground in store.tiles.items():
            if key not in in_window:
                changes[key] = ground
        for key, (h, d, base) in window.items():
            if not _is_base(h, d, base):
                changes[key] = (h, d)
        layers = []
    for key, (h, _, _) in window.items():
        if not np.all(np.isfinite(h)):
            raise MapError(f"refusing to save non-finite heights (tile {key})")
    name = f"layer-{len(layers):06d}-{uuid.uuid4().hex[:8]}"
    written = [key for key, ground in changes.items() if ground is not None]
    dropped = [key for key, ground in changes.items() if ground is None]
    if written:
        _write_layer(zarr, codecs, directory / TILES_DIR, name, world, {key: changes[key] for key in written})
    if written or dropped or not layers:  # nothing changed: no layer, only the time saved
        layers.append({"name": name if written else None, "tiles": [list(k) for k in written],
                       "dropped": [list(k) for k in dropped]})
    meta = {"format_version": FORMAT_VERSION, "kind": "terrain_deform world", "world": describe(world),
            "frame_id": frame_id, "material": material, "sim_time_s": float(sim_time_s),
            "saved_at": datetime.datetime.now(datetime.timezone.utc).isoformat(), "layers": layers}
    text = json.dumps(meta).encode()
    _write_atomic(meta_path, lambda file: file.write(text))
    _remove_unlisted(directory / TILES_DIR, {layer["name"] for layer in layers if layer["name"]})
    return meta_path, SaveState(store.puts, store.generation, contents, layers)


def load_world(directory: pathlib.Path, world: TiledWorld) -> SavedWorld:
    """The tiles of a saved world that fits this one; MapError with the reason otherwise."""
    zarr, _ = _zarr()
    directory = pathlib.Path(directory)
    meta_path = directory / WORLD_FILE
    meta = _read_meta(meta_path)
    if meta.get("world") != describe(world):
        raise MapError(f"{meta_path}: a world of {meta.get('world')}, this one is {describe(world)}")
    t = world.tile_nodes
    tiles: dict = {}
    try:
        for layer in meta["layers"]:
            for key in layer["dropped"]:
                tiles.pop(tuple(key), None)
            if not layer["name"]:
                continue
            heights = zarr.open_array(str(directory / TILES_DIR), path=f"{layer['name']}/heights", mode="r")
            disturbance = zarr.open_array(str(directory / TILES_DIR), path=f"{layer['name']}/disturbance", mode="r")
            for tr, tc in layer["tiles"]:
                box = np.s_[tr * t:(tr + 1) * t, tc * t:(tc + 1) * t]
                h = np.asarray(heights[box], dtype=np.float32)
                if h.shape != (t, t) or not np.all(np.isfinite(h)):
                    raise MapError(f"{meta_path}: tile ({tr}, {tc}) of {layer['name']} is missing or damaged")
                tiles[(tr, tc)] = (h, np.asarray(disturbance[box], dtype=np.float32))
    except (KeyError, TypeError, ValueError, OSError) as error:
        if isinstance(error, MapError):
            raise
        raise MapError(f"{meta_path}: cannot read its tiles ({type(error).__name__}: {error})") from error
    return SavedWorld(tiles, float(meta.get("sim_time_s", 0.0)),
                      SaveState(-1, -1, {}, meta["layers"]))


def is_world_map(path) -> bool:
    return (pathlib.Path(path) / WORLD_FILE).is_file()


def _read_meta(path: pathlib.Path) -> dict:
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise MapError(f"cannot read {path}: {error}") from error
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION or "layers" not in meta:
        raise MapError(f"{path} is not a saved world (format_version {FORMAT_VERSION})")
    return meta


def _content(heights: np.ndarray, disturbance: np.ndarray) -> bytes:
    return np.ascontiguousarray(heights, dtype=np.float32).tobytes() + np.ascontiguousarray(
        disturbance, dtype=np.float32).tobytes()


def _is_base(heights, disturbance, base) -> bool:
    return bool(np.array_equal(heights, base) and not np.any(disturbance))


def _write_layer(zarr, codecs, root: pathlib.Path, name: str, world: TiledWorld, tiles: dict) -> None:
    """Both arrays of a layer with these tiles, every file fsynced before world.json names it."""
    e, t = world.extent, world.tile_nodes
    arrays = [zarr.create_array(store=str(root), name=f"{name}/{part}", shape=(e.size_y, e.size_x), chunks=(t, t),
                                dtype="float32", fill_value=fill, compressors=codecs)
              for part, fill in (("heights", np.nan), ("disturbance", 0.0))]
    for (tr, tc), ground in tiles.items():
        box = np.s_[tr * t:(tr + 1) * t, tc * t:(tc + 1) * t]
        for array, values in zip(arrays, ground):
            array[box] = values
    for folder, _, files in os.walk(root / name):
        for file in files:
            _fsync(os.path.join(folder, file))
    for path in (root / name, root):
        _fsync(path)


def _fsync(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove_unlisted(root: pathlib.Path, listed: set) -> None:
    """Layers world.json does not name (replaced by a compaction, or left by a crash)."""
    if not root.is_dir():
        return
    for entry in root.iterdir():
        if entry.is_dir() and entry.name.startswith("layer-") and entry.name not in listed:
            shutil.rmtree(entry, ignore_errors=True)
