"""Initial heights from an elevation model (GeoTIFF and the other rasters GDAL reads, via rasterio).

The terrain frame is the raster's projected CRS shifted by an offset: a node at terrain (x, y)
takes the raster's height at (x + offset_x, y + offset_y) in the CRS. Each node's height is the
bilinear blend of the four raster cells whose centres surround it, so a 1 m DEM becomes a 2 cm
grid without steps (a plane stays a plane). The raster is read window by window, one strip of
grid rows at a time, so memory follows the grid and never the raster. Nodes whose blend touches
nodata, or that fall outside the raster, are holes: a hole under a body's start is refused, the
others take the nearest valid node's height (reported).

rasterio is an optional dependency (pip install terrain_deform[dem]; make setup installs it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .grid import GridGeometry

STRIP_ROWS = 256  # grid rows per window read
RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".img")


class ElevationError(ValueError):
    """A raster that cannot serve as the initial surface (the message says why)."""


@dataclass(frozen=True)
class ElevationSurface:
    heights: np.ndarray  # (size_y, size_x) float64, m
    holes: np.ndarray  # (size_y, size_x) bool: filled from the nearest valid node
    crs: str
    raster_resolution: tuple  # (x, y) m per raster cell
    windows_read: int
    largest_window_cells: int


def is_raster(spec: str) -> bool:
    return spec.lower().endswith(RASTER_SUFFIXES)


def read_elevation(path: str, geometry: GridGeometry, offset=(0.0, 0.0), height_scale: float = 1.0,
                   keep_xy=(), strip_rows: int = STRIP_ROWS) -> ElevationSurface:
    """The grid's heights from the raster at path; keep_xy: (x, y) terrain points that must not
    fall on a hole (the bodies' starts)."""
    try:
        import rasterio
        from rasterio.windows import Window
    except ImportError as error:  # pragma: no cover - make setup installs it
        raise ElevationError(f"initial surface {path!r}: reading elevation models needs rasterio "
                             f"(pip install terrain_deform[dem])") from error
    try:
        dataset = rasterio.open(path)
    except (rasterio.errors.RasterioIOError, OSError) as error:
        raise ElevationError(f"initial surface {path!r} does not open as a raster: {error}") from error
    with dataset:
        crs = dataset.crs
        if crs is None:
            raise ElevationError(f"initial surface {path!r} has no CRS: a projected CRS in metres is needed")
        if crs.is_geographic or not crs.is_projected:
            raise ElevationError(f"initial surface {path!r} is in a geographic CRS ({crs.to_string()}, degrees): "
                                 f"reproject it to a projected CRS in metres (e.g. its UTM zone) first")
        units = (crs.linear_units or "").lower()
        if units not in ("metre", "meter", "m", "metres", "meters"):
            raise ElevationError(f"initial surface {path!r}: its CRS's units are {crs.linear_units!r}, not metres")
        to_pixel = ~dataset.transform
        nodata = dataset.nodata
        xs, ys = geometry.node_xy()
        heights = np.full((geometry.size_y, geometry.size_x), np.nan)
        windows, largest = 0, 0
        for r0 in range(0, geometry.size_y, strip_rows):
            r1 = min(r0 + strip_rows, geometry.size_y)
            e, n = np.meshgrid(xs + offset[0], ys[r0:r1] + offset[1])
            # Continuous pixel coordinates, cell centres at integers.
            col = to_pixel.a * e + to_pixel.b * n + to_pixel.c - 0.5
            row = to_pixel.d * e + to_pixel.e * n + to_pixel.f - 0.5
            c0 = max(int(math.floor(col.min())), 0)
            q0 = max(int(math.floor(row.min())), 0)
            c1 = min(int(math.floor(col.max())) + 2, dataset.width)
            q1 = min(int(math.floor(row.max())) + 2, dataset.height)
            if c1 <= c0 or q1 <= q0:
                continue  # this strip lies beside the raster
            block = dataset.read(1, window=Window(c0, q0, c1 - c0, q1 - q0)).astype(np.float64)
            windows += 1
            largest = max(largest, block.size)
            valid = np.isfinite(block)
            if nodata is not None and not math.isnan(nodata):
                valid &= block != nodata
            on_raster = (col >= -0.5) & (col <= dataset.width - 0.5) & (row >= -0.5) & (row <= dataset.height - 0.5)
            heights[r0:r1] = np.where(on_raster, _bilinear(block, valid, col - c0, row - q0), np.nan)
        holes = ~np.isfinite(heights)
        for x, y in keep_xy:
            if geometry.contains_xy(x, y):
                c = min(int((x - geometry.origin_x) / geometry.resolution), geometry.size_x - 1)
                r = min(int((y - geometry.origin_y) / geometry.resolution), geometry.size_y - 1)
                if holes[r, c]:
                    raise ElevationError(f"initial surface {path!r} has no data under the start at ({x:.2f}, {y:.2f}) "
                                         f"(CRS {x + offset[0]:.2f}, {y + offset[1]:.2f})")
        if holes.all():
            raise ElevationError(f"initial surface {path!r}: the grid lies outside the raster's data "
                                 f"(grid in the CRS from ({xs[0] + offset[0]:.1f}, {ys[0] + offset[1]:.1f}); "
                                 f"raster bounds {tuple(round(b, 1) for b in dataset.bounds)})")
        if holes.any():
            from scipy.ndimage import distance_transform_edt
            nearest = distance_transform_edt(holes, return_distances=False, return_indices=True)
            heights = heights[nearest[0], nearest[1]]
        res = dataset.res
        return ElevationSurface(heights * height_scale, holes, crs.to_string(), (float(res[0]), float(res[1])),
                                windows, largest)


def _bilinear(block: np.ndarray, valid: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear between the cell centres of block at continuous (col, row), held at the outermost
    centres within the block's last half cell; NaN where a corner of the stencil is nodata. (Not
    grid.bilinear_heights: a raster's cells may be rectangular or rotated, and nodata must spoil
    the stencil rather than be blended in.)"""
    rows, cols = block.shape
    col = np.clip(col, 0.0, cols - 1.0)
    row = np.clip(row, 0.0, rows - 1.0)
    c = np.minimum(np.floor(col).astype(np.int64), max(cols - 2, 0))
    r = np.minimum(np.floor(row).astype(np.int64), max(rows - 2, 0))
    c1, r1 = np.minimum(c + 1, cols - 1), np.minimum(r + 1, rows - 1)
    tx, ty = col - c, row - r
    ok = valid[r, c] & valid[r, c1] & valid[r1, c] & valid[r1, c1]
    z = ((block[r, c] * (1 - tx) + block[r, c1] * tx) * (1 - ty)
         + (block[r1, c] * (1 - tx) + block[r1, c1] * tx) * ty)
    return np.where(ok, z, np.nan)
