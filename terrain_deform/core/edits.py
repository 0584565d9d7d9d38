"""Terrain edits a stack applies by script: dig, deposit, flatten or set the heights over a circle,
an ellipse, a polygon or a raster patch (TerrainSimulator.modify). Here: the edit's description,
its checks, the nodes it covers and their new heights; the simulator moves its particles along.

Semantics (docs/MODEL.md, *Terrain edits*): `amount` is the depth dug or the height deposited
(m, > 0), or the height (m, terrain frame) the covered ground is flattened or set to; a raster
gives it per cell instead (its cells axis-aligned with the grid, cell (0, 0) centred at `centre`,
rows along +y). Flatten cuts and fills to one height; set writes a raster's heights as they are
(with one `amount` it is flatten). The volume moved is what the heights lost and gained.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from .grid import GridGeometry

MAX_EDIT_NODES = 4_000_000  # nodes one edit may cover (a 2000 x 2000 patch)
MAX_POLYGON_VERTICES = 1024
MAX_EDIT_AMOUNT_M = 100.0  # depth or height of one dig or deposit
MAX_EDIT_HEIGHT_M = 1.0e4  # |height| flatten and set may write


class EditOperation(IntEnum):
    DIG = 0
    DEPOSIT = 1
    FLATTEN = 2
    SET = 3


class EditShape(IntEnum):
    CIRCLE = 0
    ELLIPSE = 1
    POLYGON = 2
    RASTER = 3


class EditError(ValueError):
    """An edit refused; `reason` is a short key for counting (bad_value, too_large, off_grid, busy)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


@dataclass(frozen=True)
class TerrainEdit:
    operation: EditOperation
    shape: EditShape
    centre: tuple[float, float] = (0.0, 0.0)  # m: circle or ellipse centre; a raster's cell (0, 0)
    radius_x: float = 0.0  # m: a circle's radius; an ellipse's semi-axis along its yawed x
    radius_y: float = 0.0  # m: an ellipse's other semi-axis
    yaw: float = 0.0  # rad: an ellipse's rotation about z
    polygon: np.ndarray | None = None  # (N, 2) m: vertices in order
    amount: float = 0.0  # m: see the module's docstring
    raster: np.ndarray | None = None  # (rows, cols): amount per cell
    raster_resolution: float = 0.0  # m: a raster's cell size


@dataclass(frozen=True)
class EditResult:
    box: tuple[int, int, int, int] | None  # (row0, col0, row1, col1) of the nodes that changed
    removed_m3: float  # volume the heights lost
    added_m3: float  # volume they gained
    nodes: int  # nodes the edit covered


@dataclass(frozen=True)
class Footprint:
    box: tuple[int, int, int, int]  # node box that holds the covered nodes
    covered: np.ndarray  # (rows, cols) bool over the box
    amount: np.ndarray  # (rows, cols) float64 over the box: the edit's amount at each node


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def check_edit(edit: TerrainEdit, geometry: GridGeometry) -> None:
    """Raise EditError unless the edit can be applied as described."""
    if edit.operation not in tuple(EditOperation) or edit.shape not in tuple(EditShape):
        raise EditError("bad_value", f"unknown operation {edit.operation} or shape {edit.shape}")
    if not _finite(*edit.centre, edit.radius_x, edit.radius_y, edit.yaw, edit.amount, edit.raster_resolution):
        raise EditError("bad_value", "non-finite number in the edit")
    heights = edit.operation in (EditOperation.FLATTEN, EditOperation.SET)
    if edit.shape != EditShape.RASTER:
        if heights and abs(edit.amount) > MAX_EDIT_HEIGHT_M:
            raise EditError("bad_value", f"height {edit.amount:g} m beyond +-{MAX_EDIT_HEIGHT_M:g} m")
        if not heights and not 0.0 < edit.amount <= MAX_EDIT_AMOUNT_M:
            raise EditError("bad_value", f"amount {edit.amount:g} m outside (0, {MAX_EDIT_AMOUNT_M:g}] m")
    reach = math.hypot(geometry.extent_x, geometry.extent_y)
    if edit.shape == EditShape.CIRCLE and not 0.0 < edit.radius_x <= reach:
        raise EditError("bad_value", f"circle radius {edit.radius_x:g} m outside (0, {reach:.1f}] m")
    if edit.shape == EditShape.ELLIPSE and not (0.0 < edit.radius_x <= reach and 0.0 < edit.radius_y <= reach):
        raise EditError("bad_value", f"ellipse semi-axes {edit.radius_x:g}, {edit.radius_y:g} m outside "
                                     f"(0, {reach:.1f}] m")
    if edit.shape == EditShape.POLYGON:
        polygon = np.asarray(edit.polygon if edit.polygon is not None else np.zeros((0, 2)), dtype=np.float64)
        if polygon.ndim != 2 or polygon.shape[1] != 2 or not 3 <= len(polygon) <= MAX_POLYGON_VERTICES:
            raise EditError("bad_value", f"a polygon needs 3 to {MAX_POLYGON_VERTICES} vertices (x, y)")
        if not np.all(np.isfinite(polygon)):
            raise EditError("bad_value", "non-finite polygon vertex")
    if edit.shape == EditShape.RASTER:
        raster = np.asarray(edit.raster if edit.raster is not None else np.zeros((0, 0)))
        if raster.ndim != 2 or raster.size == 0:
            raise EditError("bad_value", "a raster needs rows x cols values")
        if raster.size > MAX_EDIT_NODES:
            raise EditError("too_large", f"raster of {raster.size} cells, more than {MAX_EDIT_NODES}")
        if not 0.0 < edit.raster_resolution <= reach:
            raise EditError("bad_value", f"raster resolution {edit.raster_resolution:g} m outside (0, {reach:.1f}] m")
        if not np.all(np.isfinite(raster)):
            raise EditError("bad_value", "non-finite raster value")
        low, high = (-MAX_EDIT_HEIGHT_M, MAX_EDIT_HEIGHT_M) if heights else (0.0, MAX_EDIT_AMOUNT_M)
        if raster.min() < low or raster.max() > high:
            raise EditError("bad_value", f"raster values outside [{low:g}, {high:g}] m")


def plan_bounds(edit: TerrainEdit) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of what the edit covers, m."""
    cx, cy = edit.centre
    if edit.shape == EditShape.CIRCLE:
        r = edit.radius_x
        return cx - r, cy - r, cx + r, cy + r
    if edit.shape == EditShape.ELLIPSE:
        c, s = math.cos(edit.yaw), math.sin(edit.yaw)
        hx = math.hypot(edit.radius_x * c, edit.radius_y * s)
        hy = math.hypot(edit.radius_x * s, edit.radius_y * c)
        return cx - hx, cy - hy, cx + hx, cy + hy
    if edit.shape == EditShape.POLYGON:
        p = np.asarray(edit.polygon, dtype=np.float64)
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())
    rows, cols = np.asarray(edit.raster).shape
    half = 0.5 * edit.raster_resolution
    return cx - half, cy - half, cx + (cols - 1) * edit.raster_resolution + half, \
        cy + (rows - 1) * edit.raster_resolution + half


@njit(cache=True)
def _inside_polygon(px, py, xs, ys, out):
    """Even-odd rule for the points (xs[c], ys[r]) into out[r, c]."""
    n = px.shape[0]
    for r in range(ys.shape[0]):
        y = ys[r]
        for c in range(xs.shape[0]):
            x = xs[c]
            inside = False
            j = n - 1
            for i in range(n):
                if (py[i] > y) != (py[j] > y):
                    cross = px[j] + (y - py[j]) * (px[i] - px[j]) / (py[i] - py[j])
                    if x < cross:
                        inside = not inside
                j = i
            out[r, c] = inside


def footprint(edit: TerrainEdit, geometry: GridGeometry) -> Footprint:
    """The nodes the edit covers (their centres inside its shape) and its amount there. Raises
    EditError when it covers no node of the grid or more than MAX_EDIT_NODES."""
    x0, y0, x1, y1 = plan_bounds(edit)
    res = geometry.resolution
    # Compared as floats first: a shape near 1e308 m has bounds that overflow to inf.
    gx0, gy0 = geometry.origin_x, geometry.origin_y
    gx1, gy1 = gx0 + geometry.extent_x, gy0 + geometry.extent_y
    if not (x1 >= gx0 and x0 <= gx1 and y1 >= gy0 and y0 <= gy1):
        raise EditError("off_grid", f"the edit covers no node of the grid (x {x0:.3g}..{x1:.3g}, "
                                    f"y {y0:.3g}..{y1:.3g} m)")
    x0, x1 = max(x0, gx0 - res), min(x1, gx1 + res)
    y0, y1 = max(y0, gy0 - res), min(y1, gy1 + res)
    col0 = max(0, int(math.ceil((x0 - geometry.origin_x) / res - 0.5)))
    col1 = min(geometry.size_x - 1, int(math.floor((x1 - geometry.origin_x) / res - 0.5)))
    row0 = max(0, int(math.ceil((y0 - geometry.origin_y) / res - 0.5)))
    row1 = min(geometry.size_y - 1, int(math.floor((y1 - geometry.origin_y) / res - 0.5)))
    if col1 < col0 or row1 < row0:
        raise EditError("off_grid", f"the edit covers no node of the grid (x {x0:.2f}..{x1:.2f}, "
                                    f"y {y0:.2f}..{y1:.2f} m)")
    if (row1 - row0 + 1) * (col1 - col0 + 1) > MAX_EDIT_NODES:
        raise EditError("too_large", f"the edit spans more than {MAX_EDIT_NODES} nodes")
    xs = geometry.origin_x + (np.arange(col0, col1 + 1) + 0.5) * res
    ys = geometry.origin_y + (np.arange(row0, row1 + 1) + 0.5) * res
    amount = np.full((len(ys), len(xs)), float(edit.amount))
    cx, cy = edit.centre
    if edit.shape in (EditShape.CIRCLE, EditShape.ELLIPSE):
        ry = edit.radius_x if edit.shape == EditShape.CIRCLE else edit.radius_y
        yaw = 0.0 if edit.shape == EditShape.CIRCLE else edit.yaw
        dx = xs[None, :] - cx
        dy = ys[:, None] - cy
        u = (math.cos(yaw) * dx + math.sin(yaw) * dy) / edit.radius_x
        v = (-math.sin(yaw) * dx + math.cos(yaw) * dy) / ry
        covered = u * u + v * v <= 1.0
    elif edit.shape == EditShape.POLYGON:
        p = np.asarray(edit.polygon, dtype=np.float64)
        covered = np.zeros((len(ys), len(xs)), dtype=np.bool_)
        _inside_polygon(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), xs, ys, covered)
    else:  # the raster cell whose square holds the node
        raster = np.asarray(edit.raster, dtype=np.float64)
        c = np.floor((xs - cx) / edit.raster_resolution + 0.5).astype(np.int64)
        r = np.floor((ys - cy) / edit.raster_resolution + 0.5).astype(np.int64)
        covered = ((r >= 0) & (r < raster.shape[0]))[:, None] & ((c >= 0) & (c < raster.shape[1]))[None, :]
        amount = raster[np.clip(r, 0, raster.shape[0] - 1)][:, np.clip(c, 0, raster.shape[1] - 1)]
    if not covered.any():
        raise EditError("off_grid", "the edit's shape holds no node centre of the grid")
    return Footprint((row0, col0, row1, col1), covered, amount)


def edited_heights(heights: np.ndarray, covered: np.ndarray, amount: np.ndarray,
                   operation: EditOperation) -> np.ndarray:
    """The new heights over a footprint's box (heights there before the edit)."""
    before = heights.astype(np.float64)
    if operation == EditOperation.DIG:
        after = before - amount
    elif operation == EditOperation.DEPOSIT:
        after = before + amount
    else:
        after = amount
    return np.where(covered, after, before)
