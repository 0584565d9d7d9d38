"""The terrain as a regular height grid and its triangle-mesh view.

Heights live at grid nodes. Node (row, col) sits at
    x = origin_x + (col + 0.5) * resolution,  y = origin_y + (row + 0.5) * resolution
so that a node is the centre of the matching HeightMap cell and (origin_x, origin_y) is the
corner of cell (0, 0), as in nav_msgs/OccupancyGrid. Frame: ENU, metres.

Each quad between four neighbouring nodes is split into two triangles along the same diagonal
everywhere: (r, c), (r, c+1), (r+1, c+1) and (r, c), (r+1, c+1), (r+1, c). With that split an
interior node belongs to six triangles and an interior edge to two.
"""
from __future__ import annotations

import pathlib
import struct
import zlib
from dataclasses import dataclass

import numpy as np

MAX_CELLS_PER_SIDE = 8192


@dataclass(frozen=True)
class GridGeometry:
    size_x: int  # columns (nodes along +x)
    size_y: int  # rows (nodes along +y)
    resolution: float  # metres between nodes
    origin_x: float = 0.0  # corner of cell (0, 0), metres
    origin_y: float = 0.0

    def __post_init__(self):
        for name in ("size_x", "size_y"):
            value = getattr(self, name)
            if not (2 <= int(value) <= MAX_CELLS_PER_SIDE):
                raise ValueError(f"{name} must be in [2, {MAX_CELLS_PER_SIDE}], got {value}")
        if not (np.isfinite(self.resolution) and 1e-4 <= self.resolution <= 1e3):
            raise ValueError(f"resolution must be in [1e-4, 1e3] m, got {self.resolution}")
        if not (np.isfinite(self.origin_x) and np.isfinite(self.origin_y)):
            raise ValueError("origin must be finite")

    @property
    def node_count(self) -> int:
        return self.size_x * self.size_y

    @property
    def triangle_count(self) -> int:
        return 2 * (self.size_x - 1) * (self.size_y - 1)

    @property
    def extent_x(self) -> float:
        return self.size_x * self.resolution

    @property
    def extent_y(self) -> float:
        return self.size_y * self.resolution

    def node_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """x (cols) and y (rows) coordinates of the nodes, as 1-D arrays."""
        xs = self.origin_x + (np.arange(self.size_x) + 0.5) * self.resolution
        ys = self.origin_y + (np.arange(self.size_y) + 0.5) * self.resolution
        return xs, ys

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        return (
            self.origin_x - margin <= x <= self.origin_x + self.extent_x + margin
            and self.origin_y - margin <= y <= self.origin_y + self.extent_y + margin
        )


def flat_surface(geometry: GridGeometry, height: float = 0.0) -> np.ndarray:
    return np.full((geometry.size_y, geometry.size_x), float(height))


def hills_surface(geometry: GridGeometry, amplitude: float = 1.0, wavelength: float | None = None,
                  seed: int = 0) -> np.ndarray:
    """Smooth procedural hills: a sum of a few random low-frequency sinusoids (deterministic)."""
    rng = np.random.default_rng(seed)
    xs, ys = geometry.node_xy()
    gx, gy = np.meshgrid(xs, ys)
    if wavelength is None:
        wavelength = 0.5 * max(geometry.extent_x, geometry.extent_y)
    heights = np.zeros_like(gx)
    for _ in range(4):
        angle = rng.uniform(0.0, np.pi)
        k = 2.0 * np.pi / (wavelength * rng.uniform(0.6, 1.4))
        phase = rng.uniform(0.0, 2.0 * np.pi)
        heights += np.sin(k * (np.cos(angle) * gx + np.sin(angle) * gy) + phase)
    return amplitude * heights / 4.0


def _read_png16(path: pathlib.Path) -> np.ndarray:
    """Minimal reader for 8/16-bit greyscale, non-interlaced PNG (what height tools export)."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path} is not a PNG file")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    if header is None:
        raise ValueError(f"{path}: no IHDR chunk")
    width, height, depth, colour, _, _, interlace = header
    if colour != 0 or depth not in (8, 16) or interlace != 0:
        raise ValueError(f"{path}: only non-interlaced greyscale 8/16-bit PNG is supported")
    bpp = depth // 8
    stride = width * bpp
    raw = zlib.decompress(idat)
    rows = np.zeros((height, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.int32)
    for r in range(height):
        start = r * (stride + 1)
        filt = raw[start]
        line = np.frombuffer(raw[start + 1:start + 1 + stride], dtype=np.uint8).astype(np.int32)
        out = np.zeros(stride, dtype=np.int32)
        for i in range(stride):
            a = out[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if filt == 0:
                pred = 0
            elif filt == 1:
                pred = a
            elif filt == 2:
                pred = b
            elif filt == 3:
                pred = (a + b) // 2
            else:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            out[i] = (line[i] + pred) & 0xFF
        rows[r] = out
        prev = out
    if bpp == 2:
        pairs = rows.reshape(height, width, 2).astype(np.uint16)
        values = (pairs[:, :, 0] << 8) | pairs[:, :, 1]
    else:
        values = rows
    # PNG rows run top to bottom; grid rows run along +y.
    return values[::-1].astype(np.float64)


def load_surface(geometry: GridGeometry, spec: str, height_scale: float = 1.0,
                 hills_amplitude: float = 1.0) -> np.ndarray:
    """Initial heights from a spec: 'flat', 'hills', or a path to .npy or 16-bit PNG."""
    if spec == "flat":
        return flat_surface(geometry)
    if spec == "hills":
        return hills_surface(geometry, amplitude=hills_amplitude)
    path = pathlib.Path(spec)
    if not path.is_file():
        raise ValueError(f"initial surface {spec!r} is neither 'flat', 'hills' nor a readable file")
    if path.suffix == ".npy":
        heights = np.load(path).astype(np.float64) * height_scale
    elif path.suffix == ".png":
        heights = _read_png16(path) * height_scale
    else:
        raise ValueError(f"initial surface file {spec!r}: expected .npy or .png")
    expected = (geometry.size_y, geometry.size_x)
    if heights.shape != expected:
        raise ValueError(f"initial surface {spec!r} has shape {heights.shape}, grid needs {expected}")
    if not np.all(np.isfinite(heights)):
        raise ValueError(f"initial surface {spec!r} contains NaN or inf")
    return heights


def triangle_nodes(geometry: GridGeometry) -> np.ndarray:
    """(T, 3) flat node indices of every triangle, counter-clockwise seen from +z."""
    nx, ny = geometry.size_x, geometry.size_y
    r, c = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    n00 = (r * nx + c).ravel()
    n01 = n00 + 1
    n11 = n00 + nx + 1
    n10 = n00 + nx
    lower = np.stack([n00, n01, n11], axis=1)
    upper = np.stack([n00, n11, n10], axis=1)
    tris = np.empty((2 * len(n00), 3), dtype=np.int64)
    tris[0::2] = lower
    tris[1::2] = upper
    return tris


def bilinear_heights(geometry: GridGeometry, heights: np.ndarray, x: np.ndarray,
                     y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heights at query points (bilinear between nodes). Returns (z, valid)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):  # huge or non-finite queries: invalid below
        fx = (x - geometry.origin_x) / geometry.resolution - 0.5
        fy = (y - geometry.origin_y) / geometry.resolution - 0.5
    valid = np.isfinite(fx) & np.isfinite(fy)
    valid &= (fx >= -0.5) & (fx <= geometry.size_x - 0.5) & (fy >= -0.5) & (fy <= geometry.size_y - 0.5)
    fxc = np.minimum(np.maximum(np.where(valid, fx, 0.0), 0.0), geometry.size_x - 1.0)
    fyc = np.minimum(np.maximum(np.where(valid, fy, 0.0), 0.0), geometry.size_y - 1.0)
    c0 = np.minimum(fxc.astype(np.int64), geometry.size_x - 2)
    r0 = np.minimum(fyc.astype(np.int64), geometry.size_y - 2)
    tx = fxc - c0
    ty = fyc - r0
    h00 = heights[r0, c0]
    h01 = heights[r0, c0 + 1]
    h10 = heights[r0 + 1, c0]
    h11 = heights[r0 + 1, c0 + 1]
    z = (1 - ty) * ((1 - tx) * h00 + tx * h01) + ty * ((1 - tx) * h10 + tx * h11)
    return np.where(valid, z, np.nan), valid


def union_box(a, b):
    """Smallest (row0, col0, row1, col1) box holding both (either may be None)."""
    if a is None:
        return b
    if b is None:
        return a
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


MAX_SEPARATE_BOXES = 16


def add_box(boxes: list, box, margin: int = 0) -> list:
    """Boxes that hold `box` too: merged into one it overlaps (within margin nodes) or kept apart,
    so that four wheels metres apart stay four small boxes rather than one that spans them.
    Past MAX_SEPARATE_BOXES they merge into one."""
    if box is None:
        return boxes
    merged = box
    kept = []
    for other in boxes:
        if (other[0] - margin <= merged[2] and merged[0] - margin <= other[2]
                and other[1] - margin <= merged[3] and merged[1] - margin <= other[3]):
            merged = union_box(merged, other)
        else:
            kept.append(other)
    kept.append(merged)
    if len(kept) > MAX_SEPARATE_BOXES:
        whole = kept[0]
        for other in kept[1:]:
            whole = union_box(whole, other)
        return [whole]
    return kept
