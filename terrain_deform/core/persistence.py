"""Saved terrain maps: a directory with map.yaml and a float32 .npy height file (ROS-free).

The layout follows map_server's spirit: map.yaml names the height file (`image:`) and carries
resolution, origin, frame, material, simulated time and shape. Writes are crash-safe:

1. the heights go to a new, uniquely named .npy through a temporary file, fsync, rename;
2. map.yaml is replaced the same way, and that rename is the commit: before it the previous
   map.yaml still names the previous, complete height file;
3. only then are height files that map.yaml no longer names removed.

A crash at any point leaves a loadable map (the previous one or the new one), never a torn one.
map.yaml records the height file's size and CRC-32, so a damaged file is refused on load.
"""
from __future__ import annotations

import datetime
import os
import pathlib
import uuid
import zlib
from dataclasses import dataclass

import numpy as np
import yaml

from .elevation import is_raster, read_elevation
from .grid import GridGeometry, load_surface, union_box

MAP_FILE = "map.yaml"
FORMAT_VERSION = 1
TEMP_PREFIX = ".tmp-"
MAX_NAME_BYTES = 1024


class MapError(ValueError):
    """A map that cannot be read, or a path that may not be used."""


class PathError(MapError):
    """A map name that would leave the persistence directory (or cannot name a directory)."""


@dataclass(frozen=True)
class TerrainMap:
    heights: np.ndarray  # (size_y, size_x) float32, row r along +y, as the grid
    resolution: float
    origin: tuple[float, float]  # corner of cell (0, 0), m
    frame_id: str
    material: str
    sim_time_s: float

    def matches(self, geometry: GridGeometry) -> str | None:
        """Why this map does not fit the grid, or None when it does."""
        want = (geometry.size_y, geometry.size_x)
        if self.heights.shape != want:
            return f"map has {self.heights.shape[1]} x {self.heights.shape[0]} nodes, grid has {want[1]} x {want[0]}"
        if not np.isclose(self.resolution, geometry.resolution, rtol=1e-9, atol=0.0):
            return f"map resolution {self.resolution} m, grid resolution {geometry.resolution} m"
        if not np.allclose(self.origin, (geometry.origin_x, geometry.origin_y), rtol=0.0, atol=1e-9):
            return f"map origin {self.origin}, grid origin {(geometry.origin_x, geometry.origin_y)}"
        return None


def confined_path(directory: str | os.PathLike, name: str) -> pathlib.Path:
    """The map directory `name` inside `directory`, or MapError when it would leave it.

    Refused: empty names, absolute paths, `..`, and anything whose resolved path (symlinks
    followed) is not inside the resolved directory."""
    if not name or "\x00" in name:
        raise PathError("map name is empty or contains NUL")
    if len(name.encode()) > MAX_NAME_BYTES or any(len(part.encode()) > 255 for part in name.split("/")):
        raise PathError(f"map name of {len(name.encode())} bytes is too long "
                       f"(255 per directory, {MAX_NAME_BYTES} in all)")
    relative = pathlib.PurePosixPath(name)
    if relative.is_absolute() or any(part == ".." for part in relative.parts):
        raise PathError(f"map name {name!r} must be relative to the persistence directory, without '..'")
    root = pathlib.Path(directory).expanduser().resolve()
    target = (root / relative).resolve()
    if target != root and root not in target.parents:
        raise PathError(f"map name {name!r} resolves outside the persistence directory")
    if target == root:
        raise PathError("map name must name a directory inside the persistence directory")
    return target


def _write_atomic(path: pathlib.Path, write) -> None:
    """write(file) into a temporary file beside path, fsync it, rename it over path, fsync the
    directory (so the rename itself survives a power cut)."""
    temp = path.with_name(f"{TEMP_PREFIX}{uuid.uuid4().hex}-{path.name}")
    try:
        with open(temp, "wb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temp, path)
    finally:
        if temp.exists():
            temp.unlink()
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_map(directory: pathlib.Path, heights: np.ndarray, geometry: GridGeometry, frame_id: str,
             material: str, sim_time_s: float) -> pathlib.Path:
    """Write heights (any float array of the grid's shape) as a map directory; returns map.yaml."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = np.ascontiguousarray(heights, dtype=np.float32)
    if data.shape != (geometry.size_y, geometry.size_x):
        raise MapError(f"heights of shape {data.shape} for a {geometry.size_x} x {geometry.size_y} grid")
    if not np.all(np.isfinite(data)):
        raise MapError("refusing to save non-finite heights")
    stamp = datetime.datetime.now(datetime.timezone.utc)
    image = f"heights-{stamp.strftime('%Y%m%dT%H%M%S%f')}-{uuid.uuid4().hex[:8]}.npy"
    checksum = _ChecksumWriter(None)

    def write_heights(file):
        checksum.file = file
        np.lib.format.write_array(checksum, data, allow_pickle=False)

    _write_atomic(directory / image, write_heights)
    meta = {
        "format_version": FORMAT_VERSION,
        "image": image,
        "image_bytes": checksum.size,
        "image_crc32": checksum.crc,
        "encoding": "float32 heights in metres, row r along +y, column c along +x (numpy .npy)",
        "resolution": float(geometry.resolution),
        "origin": [float(geometry.origin_x), float(geometry.origin_y), 0.0],
        "size": [int(geometry.size_x), int(geometry.size_y)],
        "frame_id": frame_id,
        "material": material,
        "sim_time_s": float(sim_time_s),
        "saved_at": stamp.isoformat(),
    }
    text = yaml.safe_dump(meta, sort_keys=False).encode()
    _write_atomic(directory / MAP_FILE, lambda file: file.write(text))
    for old in directory.glob("heights-*.npy"):
        if old.name != image:
            old.unlink(missing_ok=True)
    for stale in directory.glob(f"{TEMP_PREFIX}*"):  # left by a crash mid-write
        stale.unlink(missing_ok=True)
    return directory / MAP_FILE


class _ChecksumWriter:
    """A file wrapper that keeps the CRC-32 and size of what passes through it."""

    def __init__(self, file):
        self.file, self.crc, self.size = file, 0, 0

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        self.crc = zlib.crc32(view, self.crc)
        self.size += len(view)
        return self.file.write(view)


def _crc32(file, size: int) -> int:
    crc, left = 0, size
    while left > 0:
        chunk = file.read(min(left, 1 << 22))
        if not chunk:
            break
        crc = zlib.crc32(chunk, crc)
        left -= len(chunk)
    return crc


def is_map(path: str | os.PathLike) -> bool:
    p = pathlib.Path(path)
    return (p.is_dir() and (p / MAP_FILE).is_file()) or (p.is_file() and p.suffix in (".yaml", ".yml"))


def load_map(path: str | os.PathLike) -> TerrainMap:
    """Read a map directory (or its map.yaml); MapError with the reason when it is unusable."""
    p = pathlib.Path(path)
    meta_path = p / MAP_FILE if p.is_dir() else p
    try:
        meta = yaml.safe_load(meta_path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise MapError(f"cannot read {meta_path}: {error}") from error
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        raise MapError(f"{meta_path} is not a terrain map (format_version {FORMAT_VERSION})")
    try:
        image = meta_path.parent / pathlib.PurePosixPath(str(meta["image"])).name
        size_x, size_y = (int(v) for v in meta["size"])
        origin = (float(meta["origin"][0]), float(meta["origin"][1]))
        resolution = float(meta["resolution"])
        expected_bytes, expected_crc = int(meta["image_bytes"]), int(meta["image_crc32"])
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise MapError(f"{meta_path}: missing or malformed field ({error})") from error
    try:
        with open(image, "rb") as file:
            actual_bytes = os.fstat(file.fileno()).st_size
            crc = _crc32(file, actual_bytes)
            file.seek(0)
            heights = np.lib.format.read_array(file, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise MapError(f"cannot read height file {image}: {error}") from error
    if actual_bytes != expected_bytes or crc != expected_crc:
        raise MapError(f"height file {image} does not match its map.yaml (size or CRC-32)")
    if heights.shape != (size_y, size_x) or heights.dtype != np.float32 or not np.all(np.isfinite(heights)):
        raise MapError(f"height file {image}: expected finite float32 of shape {(size_y, size_x)}")
    return TerrainMap(heights, resolution, origin, str(meta.get("frame_id", "")),
                      str(meta.get("material", "")), float(meta.get("sim_time_s", 0.0)))


class SnapshotBuffers:
    """Consistent float32 copies of a live height grid for a background writer, at a cost per
    snapshot proportional to what changed since that buffer's last snapshot, not to the grid.

    Two buffers alternate: the writer reads one while the other is refreshed. Each buffer keeps
    the union box of the changes it has not seen yet."""

    def __init__(self, heights: np.ndarray):
        self._buffers = [heights.astype(np.float32), heights.astype(np.float32)]
        self._missed: list = [None, None]
        self._next = 0

    def note_change(self, box) -> None:
        """box = (row0, col0, row1, col1), inclusive, as the simulator reports it."""
        if box is not None:
            self._missed = [union_box(m, box) for m in self._missed]

    def take(self, heights: np.ndarray) -> np.ndarray:
        """A snapshot of heights now. It stays valid until the next-but-one take."""
        i = self._next
        self._next = 1 - i
        box = self._missed[i]
        if box is not None:
            r0, c0, r1, c1 = box
            self._buffers[i][r0:r1 + 1, c0:c1 + 1] = heights[r0:r1 + 1, c0:c1 + 1]
            self._missed[i] = None
        return self._buffers[i]

    def reset(self, heights: np.ndarray) -> None:
        full = (0, 0, heights.shape[0] - 1, heights.shape[1] - 1)
        self._missed = [full, full]


def load_initial_surface(geometry: GridGeometry, spec: str, height_scale: float = 1.0,
                         hills_amplitude: float = 1.0, crs_offset=(0.0, 0.0), keep_xy=(),
                         report=None) -> np.ndarray:
    """grid.initial_surface: a saved map (directory or map.yaml) that fits the grid, an elevation
    model (GeoTIFF; core.elevation: the terrain frame is its CRS less crs_offset, and keep_xy
    must not fall on its nodata), or what grid.load_surface reads ('flat', 'hills', .npy, 16-bit
    .png). report(str) hears what an elevation model gave."""
    if is_raster(spec):
        dem = read_elevation(spec, geometry, crs_offset, height_scale, keep_xy)
        if report is not None:
            report(f"initial surface {spec}: {dem.crs}, {dem.raster_resolution[0]:g} x {dem.raster_resolution[1]:g} m "
                   f"cells resampled bilinearly to {geometry.resolution:g} m in {dem.windows_read} windows, "
                   f"{int(dem.holes.sum())} nodes without data filled from the nearest")
        return dem.heights
    if spec not in ("flat", "hills") and is_map(spec):
        terrain = load_map(spec)
        mismatch = terrain.matches(geometry)
        if mismatch:
            raise MapError(f"initial surface {spec!r} does not fit the grid: {mismatch}")
        return terrain.heights.astype(np.float64)
    return load_surface(geometry, spec, height_scale, hills_amplitude)
