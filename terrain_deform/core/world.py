"""A world larger than one grid: the simulator's grid is a window that follows the bodies over a
world of up to 2^20 nodes a side, the ground it leaves is kept in a store of changed tiles, and
the rest is the base surface (flat, or an elevation model read window by window).

Memory follows the ground touched: the window (a TerrainSimulator of window_nodes^2, everything the
bodies can reach in the next seconds, particles and all), plus 8 bytes a node (static heights and
the blasts' and edits' change of the undisturbed surface, float32) for each tile of tile_nodes^2
that something changed, plus nothing for ground never touched. A tile that is back to its base
when the window leaves it is dropped. docs/MODEL.md, *Large worlds*, has the decisions.

The window moves in whole tiles, between steps, once a body comes within follow_margin_m of its
edge, so as to centre the bodies again; never while a blast settles or while a particle still
moving would leave it (it moves on a later step). What leaves it keeps its heights; the loose
layer of cut soil, the contact pressures and the particles' hardening do not leave it (they
become ground, as in a saved map).

Edits and charges work anywhere: an edit outside the window changes the kept tiles (or the base),
a charge outside it goes off on a blast site, a grid of its own over the crater's ground stepped
beside the window until it settles. core.world_maps saves and loads a world's tiles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .craters import PATCH_HALF_SIZE
from .edits import (
    MAX_EDIT_NODES,
    EditError,
    EditResult,
    TerrainEdit,
    check_edit,
    edited_heights,
    footprint,
    plan_bounds,
)
from .explosion import MIN_TNT_MASS_KG
from .grid import MAX_CELLS_PER_SIDE, GridGeometry
from .materials import Material
from .simulator import StepReport, TerrainSimulator
from .state import TILE

MAX_WORLD_NODES_PER_SIDE = 1 << 20
DEFAULT_TILE_NODES = 64  # 1.28 m at 2 cm: a rut touches few nodes beyond its own
DEFAULT_WINDOW_NODES = 1024
SITE_MARGIN_M = 0.5  # a blast site reaches this far beyond its blast patch, each way
MAX_BLAST_SITES = 8  # blasts settling outside the window at once (each a grid of its own)


def _world_box(edit: TerrainEdit, extent) -> tuple[int, int, int, int] | None:
    """The world nodes (row0, col0, row1, col1) whose centres an edit's plan bounds hold, or None."""
    try:
        x0, y0, x1, y1 = plan_bounds(edit)
    except (TypeError, ValueError, IndexError) as error:
        raise EditError("bad_value", f"the edit's shape cannot be read: {error}") from error
    h = extent.resolution
    with np.errstate(invalid="ignore", over="ignore"):
        bounds = np.array([(x0 - extent.origin_x) / h - 0.5, (y0 - extent.origin_y) / h - 0.5,
                           (x1 - extent.origin_x) / h - 0.5, (y1 - extent.origin_y) / h - 0.5])
    if not np.all(np.isfinite(bounds)):
        raise EditError("bad_value", "non-finite number in the edit")
    col0, row0 = max(int(math.ceil(bounds[0])), 0), max(int(math.ceil(bounds[1])), 0)
    col1, row1 = min(int(math.floor(bounds[2])), extent.size_x - 1), min(int(math.floor(bounds[3])), extent.size_y - 1)
    if col1 < col0 or row1 < row0:
        return None
    return row0, col0, row1, col1


@dataclass(frozen=True)
class WorldExtent:
    """The whole world's node grid (node (0, 0)'s cell corner at the origin, as GridGeometry's)."""

    size_x: int
    size_y: int
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def __post_init__(self):
        for name in ("size_x", "size_y"):
            value = getattr(self, name)
            if not (2 <= int(value) <= MAX_WORLD_NODES_PER_SIDE):
                raise ValueError(f"world {name} must be in [2, {MAX_WORLD_NODES_PER_SIDE}], got {value}")
        if not (np.isfinite(self.resolution) and 1e-4 <= self.resolution <= 1e3):
            raise ValueError(f"world resolution must be in [1e-4, 1e3] m, got {self.resolution}")
        if not (np.isfinite(self.origin_x) and np.isfinite(self.origin_y)):
            raise ValueError("world origin must be finite")

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies in the world, at least margin inside its edges."""
        x1 = self.origin_x + self.size_x * self.resolution
        y1 = self.origin_y + self.size_y * self.resolution
        return bool(self.origin_x + margin <= x <= x1 - margin and self.origin_y + margin <= y <= y1 - margin)

    def geometry_of(self, row0: int, col0: int, rows: int, cols: int) -> GridGeometry:
        """The grid of the world's nodes [row0, row0 + rows) x [col0, col0 + cols)."""
        h = self.resolution
        return GridGeometry(cols, rows, h, self.origin_x + col0 * h, self.origin_y + row0 * h)


class FlatBase:
    """Level ground at one height."""

    def __init__(self, height: float = 0.0):
        self.height = float(height)

    def heights(self, geometry: GridGeometry) -> np.ndarray:
        return np.full((geometry.size_y, geometry.size_x), self.height, dtype=np.float32)


class ElevationBase:
    """An elevation model (core.elevation: GeoTIFF through rasterio), read for each grid asked for;
    keep_xy: plan points (the bodies' starts) that must not fall on its nodata (ElevationError)."""

    def __init__(self, path: str, offset=(0.0, 0.0), height_scale: float = 1.0, keep_xy=()):
        self.path, self.offset, self.height_scale = str(path), tuple(offset), float(height_scale)
        self.keep_xy = tuple(tuple(p) for p in keep_xy)

    def heights(self, geometry: GridGeometry) -> np.ndarray:
        from .elevation import read_elevation
        return read_elevation(self.path, geometry, self.offset, self.height_scale,
                              self.keep_xy).heights.astype(np.float32)


class TileStore:
    """The world's tiles whose ground is not the base's: (static heights, disturbance), float32
    (tile_nodes, tile_nodes) each, by (tile row, tile column)."""

    def __init__(self, tile_nodes: int):
        self.tile_nodes = tile_nodes
        self.tiles: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        # Each put is numbered: a save writes the tiles put since the number it last saw, unless
        # the whole store was replaced since (a new generation).
        self.puts = 0
        self.put_number: dict[tuple[int, int], int] = {}
        self.generation = 0

    def put(self, key: tuple[int, int], heights: np.ndarray, disturbance: np.ndarray, base: np.ndarray) -> None:
        """Keep a tile's ground, or drop the tile where it is the base again."""
        if np.array_equal(heights, base) and not np.any(disturbance):
            self.tiles.pop(key, None)
        else:
            self.tiles[key] = (np.array(heights, dtype=np.float32), np.array(disturbance, dtype=np.float32))
        self.puts += 1
        self.put_number[key] = self.puts

    def replace(self, tiles: dict) -> None:
        """Hold these tiles, and only these (a loaded world's)."""
        self.tiles = dict(tiles)
        self.puts += 1
        self.put_number = dict.fromkeys(self.tiles, self.puts)
        self.generation += 1

    def put_since(self, number: int) -> list[tuple[int, int]]:
        """The tiles put (kept or dropped) after put number `number`."""
        return [key for key, n in self.put_number.items() if n > number]

    @property
    def nbytes(self) -> int:
        return sum(h.nbytes + d.nbytes for h, d in self.tiles.values())


@dataclass
class BlastSite:
    """A charge outside the window: a grid of its own over the crater's ground (whole tiles, its
    corner at world node (row0, col0), nodes a side), stepped beside the window until the crater
    has settled; then its ground goes to the store."""
    row0: int
    col0: int
    nodes: int
    sim: TerrainSimulator

    def overlaps(self, row0: int, col0: int, rows: int, cols: int) -> bool:
        return _boxes_overlap((self.row0, self.col0, self.nodes, self.nodes), (row0, col0, rows, cols))


def _boxes_overlap(a, b) -> bool:
    """Whether two node boxes (row0, col0, rows, cols) share a node."""
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


class TiledWorld:
    """A TerrainSimulator whose grid is a window over a world (the module's docstring)."""

    def __init__(self, extent: WorldExtent, material: Material, base=None, window_nodes: int = DEFAULT_WINDOW_NODES,
                 tile_nodes: int = DEFAULT_TILE_NODES, centre=None, follow_margin_m: float | None = None,
                 **simulator_options):
        if tile_nodes % TILE or tile_nodes <= 0:
            raise ValueError(f"tile_nodes must be a positive multiple of {TILE}")
        if window_nodes % tile_nodes or window_nodes < 2 * tile_nodes:
            raise ValueError("window_nodes must be a multiple of tile_nodes, at least two tiles")
        if window_nodes > min(extent.size_x, extent.size_y):
            raise ValueError("the window must fit in the world")
        self.extent = extent
        self.base = base if base is not None else FlatBase()
        self.window_nodes = window_nodes
        self.tile_nodes = tile_nodes
        window_m = window_nodes * extent.resolution
        self.follow_margin_m = 0.25 * window_m if follow_margin_m is None else float(follow_margin_m)
        if not (0.0 < self.follow_margin_m < 0.5 * window_m):
            raise ValueError("follow_margin_m must be in (0, half the window)")
        self.store = TileStore(tile_nodes)
        self.moves = 0
        if centre is None:
            centre = (extent.origin_x + 0.5 * extent.size_x * extent.resolution,
                      extent.origin_y + 0.5 * extent.size_y * extent.resolution)
        self.row0, self.col0 = self._window_corner(centre)
        geometry = extent.geometry_of(self.row0, self.col0, window_nodes, window_nodes)
        self.sim = TerrainSimulator(geometry, material, heights=self.base.heights(geometry), **simulator_options)
        self._simulator_options = simulator_options
        self.sites: list[BlastSite] = []

    # ------------------------------------------------------------- stepping
    def step(self) -> StepReport:
        """Move the window to the bodies where they near its edge, then one simulator step (and
        one of each blast site's; those that have settled give their ground to the store)."""
        self.follow()
        report = self.sim.step()
        self.step_sites()
        return report

    def step_sites(self) -> None:
        """One step of each blast site; those that have settled give their ground to the store."""
        for site in list(self.sites):
            site.sim.step()
            if site.sim.settled:
                self._close_site(site)

    def follow(self, points=None) -> bool:
        """Move the window, in whole tiles, so that it centres the bodies (or the plan points
        given, (n, 2): a robot's frame), once one of them is within follow_margin_m of its edge.
        Returns whether it moved."""
        pos = self.sim.body_arrays.pos[:, :2] if points is None else np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(pos) == 0 or not np.all(np.isfinite(pos)):
            return False
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        g = self.sim.geometry
        m = self.follow_margin_m
        if (lo[0] >= g.origin_x + m and lo[1] >= g.origin_y + m and hi[0] <= g.origin_x + g.extent_x - m
                and hi[1] <= g.origin_y + g.extent_y - m):
            return False
        return self.move_to(0.5 * (lo + hi))

    def move_to(self, centre) -> bool:
        """Move the window so that it centres `centre` (x, y) as nearly as whole tiles allow.
        Returns whether it moved (not while a blast settles, nor while a particle still moving
        would leave it)."""
        row0, col0 = self._window_corner(centre)
        rows, cols = row0 - self.row0, col0 - self.col0
        n = self.window_nodes
        if (rows == 0 and cols == 0) or self.sim.patches or self.sim.queued \
                or any(site.overlaps(row0, col0, n, n) for site in self.sites):
            return False
        leaving = self._leaving_tiles(row0, col0)
        try:
            self.sim.move_window(self.extent.geometry_of(row0, col0, self.window_nodes, self.window_nodes), rows, cols,
                                 self._incoming(row0, col0))
        except ValueError:
            return False
        for key, ground in leaving.items():
            self.store.put(key, *ground)
        self.row0, self.col0 = row0, col0
        self.moves += 1
        return True

    # ------------------------------------------------------------- charges
    def explode(self, position, tnt_mass_kg: float) -> tuple[float, float]:
        """A charge anywhere in the world: in the window where its crater falls inside it, in the
        blast site whose ground holds it, or on a new blast site (a grid of whole tiles over the
        crater's ground, stepped beside the window until it settles). Returns the predicted
        crater (width, depth). ValueError for a crater that would straddle the window's or a
        site's edge (it would be cut there)."""
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("charge position must be three finite numbers")
        if not (math.isfinite(tnt_mass_kg) and tnt_mass_kg >= MIN_TNT_MASS_KG):
            raise ValueError(f"tnt_mass_kg must be finite and at least {MIN_TNT_MASS_KG:g} kg")
        ground = float(self.heights_at(p[:1], p[1:2])[0][0])
        if not np.isfinite(ground):
            raise ValueError("charge outside the world")
        blast = self.sim.blast_for(tnt_mass_kg)
        width, _ = blast.predicted_crater(p[2] - ground)
        reach = PATCH_HALF_SIZE * blast.yield_radius_m + SITE_MARGIN_M  # the blast patch's ground
        e, t = self.extent, self.tile_nodes
        nodes = ((-(-int(math.ceil(2.0 * reach / e.resolution)) // t)) + 1) * t
        if nodes > min(e.size_x, e.size_y):
            raise ValueError("a crater wider than the world")
        row0, col0 = self._corner((p[0], p[1]), nodes)
        for holder, r0, c0, size in [(self.sim, self.row0, self.col0, self.window_nodes)] + \
                [(site.sim, site.row0, site.col0, site.nodes) for site in self.sites]:
            if r0 <= row0 and row0 + nodes <= r0 + size and c0 <= col0 and col0 + nodes <= c0 + size:
                return holder.explode(p, tnt_mass_kg)
        window = (self.row0, self.col0, self.window_nodes, self.window_nodes)
        if _boxes_overlap(window, (row0, col0, nodes, nodes)) or \
                any(site.overlaps(row0, col0, nodes, nodes) for site in self.sites):
            raise ValueError(f"a crater {width:.1f} m wide here would straddle the edge of the simulated window "
                             f"or of another blast's ground")
        if len(self.sites) >= MAX_BLAST_SITES:
            raise ValueError(f"{MAX_BLAST_SITES} blasts are settling outside the window already")
        geometry = e.geometry_of(row0, col0, nodes, nodes)
        heights, base, disturbance = self.ground(row0, col0, row0 + nodes - 1, col0 + nodes - 1)
        sim = TerrainSimulator(geometry, self.sim.material, heights=base, **self._simulator_options)
        sim.soil.set_ground(heights, base, disturbance)
        site = BlastSite(row0, col0, nodes, sim)
        self.sites.append(site)
        return sim.explode(p, tnt_mass_kg)

    def _close_site(self, site: BlastSite) -> None:
        for key, ground in self._tiles_of(site.sim, site.row0, site.col0, site.nodes).items():
            self.store.put(key, *ground)
        self.sites.remove(site)

    # ---------------------------------------------------------------- edits
    def modify(self, edit: TerrainEdit) -> EditResult:
        """A terrain edit (core.edits) anywhere in the world: inside the window as
        TerrainSimulator.modify; otherwise over the nodes it covers, on the window's part as an
        edit there and on the kept tiles (or the base) for the rest. The result's box is the
        window's nodes it changed (None where none). EditError when it is refused."""
        e = self.extent
        box = _world_box(edit, e)
        if box is None:
            raise EditError("off_grid", "the edit covers no node of the world")
        row0, col0, row1, col1 = box
        n = self.window_nodes
        if self.row0 <= row0 and row1 < self.row0 + n and self.col0 <= col0 and col1 < self.col0 + n:
            return self.sim.modify(edit)
        if self.sim.patches or self.sim.queued or any(
                site.overlaps(row0, col0, row1 - row0 + 1, col1 - col0 + 1) for site in self.sites):
            raise EditError("busy", "a blast is in progress: edit once it has settled")
        # The edit over its own grid of the world's nodes, its current heights the window's
        # visible surface where it overlaps the window and the kept ground elsewhere.
        rows, cols = max(row1 - row0 + 1, 2), max(col1 - col0 + 1, 2)
        if rows * cols > MAX_EDIT_NODES or max(rows, cols) > MAX_CELLS_PER_SIDE:
            raise EditError("too_large", f"the edit spans more than {MAX_EDIT_NODES} nodes")
        geometry = e.geometry_of(row0, col0, rows, cols)
        check_edit(edit, geometry)
        fp = footprint(edit, geometry)
        r0, c0, r1, c1 = (fp.box[0] + row0, fp.box[1] + col0, fp.box[2] + row0, fp.box[3] + col0)
        current = self.ground(r0, c0, r1, c1)[0].astype(np.float64)
        inside = self._window_part(r0, c0, r1, c1)
        if inside is not None:
            (a0, b0, a1, b1), (w0, v0) = inside
            current[a0:a1 + 1, b0:b1 + 1] = self.sim.soil.surface[w0:w0 + a1 - a0 + 1, v0:v0 + b1 - b0 + 1]
        change = edited_heights(current, fp.covered, fp.amount, edit.operation) - current
        area = e.resolution * e.resolution
        removed, added = float(np.sum(np.maximum(-change, 0.0)) * area), float(np.sum(np.maximum(change, 0.0)) * area)
        window_box = None
        if inside is not None:
            (a0, b0, a1, b1), (w0, v0) = inside
            part = change[a0:a1 + 1, b0:b1 + 1]
            if np.any(part):
                window_box = self.sim.add_height_change((w0, v0, w0 + a1 - a0, v0 + b1 - b0), part)
        self._change_tiles(r0, c0, r1, c1, change)
        return EditResult(window_box, removed, added, int(np.count_nonzero(fp.covered)))

    def _window_part(self, r0: int, c0: int, r1: int, c1: int):
        """The part of a world node box inside the window: ((row0, col0, row1, col1) within the
        box, (row, col) of its corner in the window), or None."""
        n = self.window_nodes
        a0, a1 = max(r0, self.row0), min(r1, self.row0 + n - 1)
        b0, b1 = max(c0, self.col0), min(c1, self.col0 + n - 1)
        if a0 > a1 or b0 > b1:
            return None
        return (a0 - r0, b0 - c0, a1 - r0, b1 - c0), (a0 - self.row0, b0 - self.col0)

    def _change_tiles(self, r0: int, c0: int, r1: int, c1: int, change: np.ndarray) -> None:
        """Add a height change over a world node box to the ground outside the window (the kept
        tiles, or the base), as an edit moves it: heights and disturbance alike."""
        t, n = self.tile_nodes, self.window_nodes
        for tr in range(r0 // t, r1 // t + 1):
            for tc in range(c0 // t, c1 // t + 1):
                if self.row0 <= tr * t < self.row0 + n and self.col0 <= tc * t < self.col0 + n:
                    continue  # the window's: changed there
                a0, a1 = max(r0, tr * t), min(r1, tr * t + t - 1)
                b0, b1 = max(c0, tc * t), min(c1, tc * t + t - 1)
                part = change[a0 - r0:a1 - r0 + 1, b0 - c0:b1 - c0 + 1]
                if not np.any(part):
                    continue
                heights, base, disturbance = self.ground(tr * t, tc * t, tr * t + t - 1, tc * t + t - 1)
                box = np.s_[a0 - tr * t:a1 - tr * t + 1, b0 - tc * t:b1 - tc * t + 1]
                heights[box] = (heights[box] + part).astype(np.float32)
                disturbance[box] = (disturbance[box] + part).astype(np.float32)
                self.store.put((tr, tc), heights, disturbance, base)

    # --------------------------------------------------------------- ground
    def heights_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Heights at plan points anywhere in the world (bilinear between nodes): the window's
        visible surface where they lie in it, the stored or base ground elsewhere; and whether
        each point is in the world."""
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        y = np.atleast_1d(np.asarray(y, dtype=np.float64))
        z, inside = self.sim.heights_at(x, y)
        for site in self.sites:
            zs, in_site = site.sim.heights_at(x, y)
            z, inside = np.where(in_site & ~inside, zs, z), inside | in_site
        e = self.extent
        h = e.resolution
        with np.errstate(invalid="ignore", over="ignore"):
            fx = (x - e.origin_x) / h - 0.5
            fy = (y - e.origin_y) / h - 0.5
        valid = np.isfinite(fx) & np.isfinite(fy) & (fx >= -0.5) & (fx <= e.size_x - 0.5) & (fy >= -0.5) \
            & (fy <= e.size_y - 0.5)
        outside = np.nonzero(valid & ~inside)[0]
        if len(outside):
            # Bilinear between the 2 x 2 nodes around each point, read tile by tile from the store
            # or the base (each tile once).
            fxc = np.clip(fx[outside], 0.0, e.size_x - 1.0)
            fyc = np.clip(fy[outside], 0.0, e.size_y - 1.0)
            c0 = np.minimum(fxc.astype(np.int64), e.size_x - 2)
            r0 = np.minimum(fyc.astype(np.int64), e.size_y - 2)
            tx, ty = fxc - c0, fyc - r0
            rows = np.stack([r0, r0, r0 + 1, r0 + 1])
            cols = np.stack([c0, c0 + 1, c0, c0 + 1])
            corner = self._node_heights(rows.ravel(), cols.ravel()).reshape(4, -1)
            z[outside] = ((1 - ty) * ((1 - tx) * corner[0] + tx * corner[1])
                          + ty * ((1 - tx) * corner[2] + tx * corner[3]))
        return np.where(valid, z, np.nan), valid

    def _node_heights(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Static heights of world nodes outside the window, gathered tile by tile."""
        t = self.tile_nodes
        out = np.empty(len(rows))
        keys = (rows // t) * (self.extent.size_x // t + 1) + cols // t
        for key in np.unique(keys):
            at = keys == key
            tr, tc = int(rows[at][0] // t), int(cols[at][0] // t)
            r1 = min(tr * t + t, self.extent.size_y) - 1
            c1 = min(tc * t + t, self.extent.size_x) - 1
            tile = self.ground(tr * t, tc * t, r1, c1)[0]
            out[at] = tile[rows[at] - tr * t, cols[at] - tc * t]
        return out

    def ground(self, row0: int, col0: int, row1: int, col1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(static heights, base heights, disturbance) of the world's node box [row0, row1] x
        [col0, col1] outside the window: stored tiles where something changed them, the base
        elsewhere (a box in the window reads what the window held when it last left it)."""
        t = self.tile_nodes
        rows, cols = row1 - row0 + 1, col1 - col0 + 1
        # (a grid has two nodes a side at least: a one-node strip at the world's edge reads two)
        geometry = self.extent.geometry_of(row0, col0, max(rows, 2), max(cols, 2))
        base = np.ascontiguousarray(self.base.heights(geometry)[:rows, :cols])
        heights, disturbance = base.copy(), np.zeros_like(base)
        for tr in range(row0 // t, row1 // t + 1):
            for tc in range(col0 // t, col1 // t + 1):
                stored = self.store.tiles.get((tr, tc))
                if stored is None:
                    continue
                # The overlap of the tile and the box, in world nodes.
                a0, a1 = max(row0, tr * t), min(row1, tr * t + t - 1)
                b0, b1 = max(col0, tc * t), min(col1, tc * t + t - 1)
                box = np.s_[a0 - row0:a1 - row0 + 1, b0 - col0:b1 - col0 + 1]
                tile = np.s_[a0 - tr * t:a1 - tr * t + 1, b0 - tc * t:b1 - tc * t + 1]
                heights[box] = stored[0][tile]
                disturbance[box] = stored[1][tile]
        return heights, base, disturbance

    def reset(self) -> None:
        """Back to the base everywhere, bodies at their initial states (the window stays where it
        is: its initial heights are the base)."""
        self.store.replace({})
        self.sites.clear()
        self.sim.reset()

    def replace_ground(self, tiles: dict) -> None:
        """The world's ground becomes these tiles (key: (heights, disturbance)) over the base (a
        loaded world): the window shows them where it is, with no particle free and bodies at
        their initial states."""
        self.store.replace(tiles)
        self.sites.clear()
        self.sim.reset()
        n = self.window_nodes
        heights, base, disturbance = self.ground(self.row0, self.col0, self.row0 + n - 1, self.col0 + n - 1)
        self.sim.soil.set_ground(heights, base, disturbance)

    def window_tiles(self) -> dict:
        """(visible heights, disturbance, base) of each tile of the window and of the blast
        sites, as of now."""
        tiles = self._window_tiles(lambda key: True, visible=True)
        for site in self.sites:
            tiles.update(self._tiles_of(site.sim, site.row0, site.col0, site.nodes, visible=True))
        return tiles

    @property
    def window_keys(self) -> list[tuple[int, int]]:
        t = self.tile_nodes
        return [((self.row0 + r) // t, (self.col0 + c) // t) for r in range(0, self.window_nodes, t)
                for c in range(0, self.window_nodes, t)]

    @property
    def memory_bytes(self) -> int:
        """Bytes the world holds: the window's terrain and the stored tiles."""
        return self.sim.memory_bytes + self.store.nbytes + sum(site.sim.memory_bytes for site in self.sites)

    # ------------------------------------------------------------- internals
    def _window_corner(self, centre) -> tuple[int, int]:
        return self._corner(centre, self.window_nodes)

    def _corner(self, centre, n: int) -> tuple[int, int]:
        """The tile-aligned world node of the corner of a square of n nodes centred as nearly as
        possible on centre, inside the world."""
        e, t = self.extent, self.tile_nodes
        corner = []
        for value, origin, size in ((centre[1], e.origin_y, e.size_y), (centre[0], e.origin_x, e.size_x)):
            node = (float(value) - origin) / e.resolution - 0.5 * n
            node = int(round(node / t)) * t if np.isfinite(node) else 0
            corner.append(min(max(node, 0), (size - n) // t * t))
        return corner[0], corner[1]

    def _window_tiles(self, chosen, visible: bool = False) -> dict:
        """(static heights, or with visible the surface; disturbance, base) of the window's tiles
        for which chosen(key) holds."""
        return self._tiles_of(self.sim, self.row0, self.col0, self.window_nodes, chosen, visible)

    def _tiles_of(self, sim: TerrainSimulator, row0: int, col0: int, nodes: int, chosen=None,
                  visible: bool = False) -> dict:
        """The tiles of a grid of nodes^2 whose corner is world node (row0, col0) (the window or a
        blast site), key: (heights, disturbance, base), copies; only those chosen(key) where given."""
        t = self.tile_nodes
        soil = sim.soil
        disturbance = soil.disturbance.to_dense()
        heights = soil.surface if visible else soil.heights
        out = {}
        for r in range(0, nodes, t):
            for c in range(0, nodes, t):
                key = ((row0 + r) // t, (col0 + c) // t)
                if chosen is None or chosen(key):
                    box = np.s_[r:r + t, c:c + t]
                    out[key] = (heights[box].copy(), disturbance[box].copy(), soil.initial[box].copy())
        return out

    def _leaving_tiles(self, row0: int, col0: int) -> dict:
        t, n = self.tile_nodes, self.window_nodes

        def leaves(key):
            return not (row0 <= key[0] * t < row0 + n and col0 <= key[1] * t < col0 + n)
        return self._window_tiles(leaves)

    def _incoming(self, row0: int, col0: int):
        """incoming(...) for TerrainSimulator.move_window to a window with corner (row0, col0)."""
        def incoming(r0, c0, r1, c1):
            heights, base, disturbance = self.ground(row0 + r0, col0 + c0, row0 + r1, col0 + c1)
            return heights, base, disturbance
        return incoming
