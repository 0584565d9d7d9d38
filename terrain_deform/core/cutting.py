"""Cutting: a kinematic box with `cutting` set (a dozer blade) or a bucket (its lip) cuts the soil
it moves through, and meets the earthmoving equation's draught (core.earthmoving); a bucket holds
what it cuts, up to its capacity, and pours it out over its lip once tipped past the angle of
repose.

Each step, on a window of nodes around the blade (docs/MODEL.md, *Earthmoving*):
1. Measured first: the depth d the blade cuts, the ground (the surface less the loose soil blades
   have put down) just ahead of its face above its lowest edge, z_b; with its edge above the
   ground (levelling a pile), the loose soil's height above the edge, a wedge without cohesion.
2. Cut: every node the blade's plan footprint covers at the step's end, or sweeps during the step,
   is cut down to 1 mm below z_b; the soil cut in each lane across the blade goes to that lane's
   nodes one to two cells ahead of the face (a bucket moving mouth first takes it in, up to its
   capacity): the surcharge pile, pushed on as the blade advances. Mass is kept node by node.
3. The pile spills: loose soil on a slope steeper than the angle of repose moves down to its
   neighbour until it stands at the angle (the blade's footprint is a wall; the ground under the
   loose soil stands as cut, as an edit's walls do).
4. The draught: the earthmoving equation for the blade's width, d, its rake (the face's tilt) and
   the surcharge q = rho g times the loose soil's mean height over the failure wedge ahead of the
   face, d (cot alpha + cot beta) long.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .bodies import CutTerms
from .bulldozing import NO_WALL, relax_slopes
from .earthmoving import blade_force
from .materials import Material
from .model import GRAVITY

# The window reaches this far beyond the blade's footprint and path, and further by twice the run
# of the pile's slope at the angle of repose (its height over tan(repose)): room for it to spill.
WINDOW_MARGIN_M = 0.3
SLUMP_SWEEPS = 60
SLUMP_TOLERANCE_M = 1e-5  # a sweep whose largest moved excess is below this ends the slumping
MIN_CUT_DEPTH_M = 1e-3
MIN_TRAVEL_M = 1e-6  # a step's plan travel below this cuts nothing
POUR_SECONDS = 1.0  # a tipped bucket pours out a full load in this long
# The floor is cut this far below the lowest edge: the blade's underside then slides over its cut
# instead of pressing (and compacting) it through the column contact.
FLOOR_CLEARANCE_M = 1e-3


class BladeGeometry(NamedTuple):
    """A box's blade seen along its travel: plan unit vectors along (u) and across (e) it."""
    u: np.ndarray  # (2,)
    e: np.ndarray  # (2,)
    half_width: float  # m, the plan half-extent across the travel
    front: float  # m, the plan half-extent along it: the face is this far ahead of the centre
    edge_z: float  # m, the lowest point's height
    rake_deg: float  # the face's angle to the horizontal (90 upright, less leaning back)


class CutResult(NamedTuple):
    box: tuple[int, int, int, int] | None  # node box of the change (rows, cols, inclusive)
    change: np.ndarray  # (rows, cols) m, the surface's change over the box
    loose_change: np.ndarray  # (rows, cols) m, the loose layer's
    force: np.ndarray  # (3,) N on the blade
    terms: CutTerms
    pile_height: float = 0.0  # m, the loose soil's highest point in the window after the step


def blade_geometry(rotation: np.ndarray, half: np.ndarray, centre_z: float, travel_xy: np.ndarray) -> BladeGeometry:
    """The blade of a box (rotation (3, 3), half-edges) moving by travel_xy in plan."""
    u = travel_xy / float(np.hypot(travel_xy[0], travel_xy[1]))
    e = np.array([-u[1], u[0]])
    along = np.abs(u[0] * rotation[0] + u[1] * rotation[1])  # per box axis
    across = np.abs(e[0] * rotation[0] + e[1] * rotation[1])
    face_axis = int(np.argmax(along))
    normal = rotation[:, face_axis] * math.copysign(1.0, float(u @ rotation[:2, face_axis]))
    rake = 90.0 - math.degrees(math.asin(min(max(float(normal[2]), -1.0), 1.0)))
    return BladeGeometry(u, e, float(across @ half), float(along @ half),
                         float(centre_z - np.abs(rotation[2]) @ half), rake)


def cut(surface: np.ndarray, loose_of_box, geometry, material: Material, centre_xy: np.ndarray,
        blade: BladeGeometry, travel: float, room_m3: float = 0.0, pile_height: float = 0.0) -> CutResult:
    """One step of a blade whose footprint ends the step centred at centre_xy, having travelled
    `travel` m along blade.u: the surface's and the loose layer's change over a node box, and the
    force. loose_of_box(row0, col0, row1, col1) gives the loose layer's heights over a box. A
    bucket takes what it cuts into its load, up to room_m3; the rest piles ahead of it
    (CutTerms.load_m3 is then what it took). pile_height: the last step's (CutResult), which
    sizes the window."""
    h = geometry.resolution
    tan_repose = math.tan(math.radians(material.angle_of_repose_deg))
    reach = blade.front + blade.half_width + travel + _margin(pile_height, tan_repose)
    none = CutResult(None, np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(3), CutTerms(0.0, 0.0, 0.0, 0.0))
    window = _window(surface, loose_of_box, geometry, centre_xy, reach)
    if window is None:
        return none
    (row0, col0, _, _), z, loose, dx, dy = window
    s = dx * blade.u[0] + dy * blade.u[1]  # along the travel, from the blade's centre
    lateral = dx * blade.e[0] + dy * blade.e[1]
    in_lanes = np.abs(lateral) <= blade.half_width
    ahead = in_lanes & (s > blade.front) & (s <= blade.front + 2.0 * h)
    if not ahead.any():
        return none
    depth = float(np.mean(np.maximum(z[ahead] - loose[ahead] - blade.edge_z, 0.0)))
    cohesion = material.cohesion_pa
    pile_pushed = depth < MIN_CUT_DEPTH_M
    if pile_pushed:  # its edge above the ground: it pushes loose soil, a wedge without cohesion
        depth = float(np.mean(np.maximum(z[ahead] - blade.edge_z, 0.0)))
        cohesion = 0.0

    swept = in_lanes & (s >= -blade.front - travel - 0.5 * h) & (s <= blade.front)
    taken = np.where(swept, np.maximum(z - (blade.edge_z - FLOOR_CLEARANCE_M), 0.0), 0.0)
    new_z = z - taken
    new_loose = np.maximum(loose - taken, 0.0)
    lanes = np.floor((lateral + blade.half_width) / h).astype(np.int64)
    n_lanes = int(lanes[in_lanes].max()) + 1 if in_lanes.any() else 1
    lanes = np.clip(lanes, 0, n_lanes - 1)
    cut_in_lane = np.bincount(lanes[swept], weights=taken[swept], minlength=n_lanes)
    cut_m3 = float(cut_in_lane.sum()) * h * h
    loaded_m3 = min(cut_m3, max(room_m3, 0.0))
    if loaded_m3 > 0.0:  # into the bucket, every lane alike; the rest piles ahead
        cut_in_lane *= 1.0 - loaded_m3 / cut_m3
    nodes_ahead = np.bincount(lanes[ahead], minlength=n_lanes).astype(np.float64)
    # A lane with no node ahead (a blade across the grid's axes) shares its soil with all of them.
    orphan = float(cut_in_lane[nodes_ahead == 0.0].sum())
    per_node = np.where(nodes_ahead > 0.0, cut_in_lane / np.maximum(nodes_ahead, 1.0), 0.0)
    deposit = np.where(ahead, per_node[lanes] + orphan / ahead.sum(), 0.0)
    new_z += deposit
    new_loose += deposit
    wall = in_lanes & (s >= -blade.front - 0.5 * h) & (s <= blade.front)
    relax_slopes(new_z, h, tan_repose, SLUMP_SWEEPS, SLUMP_TOLERANCE_M, new_loose, wall)

    force = np.zeros(3)
    surcharge = draught_n = 0.0
    if depth >= MIN_CUT_DEPTH_M:
        phi = material.friction_angle_deg
        bare = blade_force(2.0 * blade.half_width, depth, material.bulk_density, cohesion, phi,
                           rake_angle_deg=blade.rake_deg)
        wedge = depth * (1.0 / math.tan(math.radians(blade.rake_deg))
                         + 1.0 / math.tan(math.radians(bare.failure_angle_deg)))
        on_wedge = in_lanes & (s > blade.front) & (s <= blade.front + max(wedge, h))
        # The pile on the wedge, above the height the blade pushes (all of it where it cuts ground).
        above = np.maximum(new_z - blade.edge_z - depth, 0.0) if pile_pushed else new_loose
        surcharge = material.bulk_density * GRAVITY * float(np.mean(np.minimum(above, new_loose)[on_wedge]))
        draught = blade_force(2.0 * blade.half_width, depth, material.bulk_density, cohesion, phi,
                              rake_angle_deg=blade.rake_deg, surcharge=surcharge)
        force[:2] = -draught.horizontal * blade.u
        force[2] = -draught.vertical
        draught_n = draught.horizontal
    change, loose_change = new_z - z, new_loose - loose
    rows, cols = np.nonzero((change != 0.0) | (loose_change != 0.0))
    if len(rows) == 0:
        return none
    r0, r1, c0, c1 = int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
    terms = CutTerms(depth, surcharge, draught_n, cut_m3, loaded_m3)
    return CutResult((row0 + r0, col0 + c0, row0 + r1 - 1, col0 + c1 - 1), np.ascontiguousarray(change[r0:r1, c0:c1]),
                     np.ascontiguousarray(loose_change[r0:r1, c0:c1]), force, terms, float(new_loose.max()))


def pour(surface: np.ndarray, loose_of_box, geometry, material: Material, lip_xy: np.ndarray, across: np.ndarray,
         half_width: float, volume_m3: float):
    """A bucket's load poured over its lip: volume_m3 put down as loose soil on the nodes within a
    cell of the lip's line (lip_xy its middle, `across` its plan direction, half_width its half
    length), then slumped to the angle of repose. (box, surface change, loose change), or None
    where no node lies under the lip (off the grid)."""
    h = geometry.resolution
    tan_repose = math.tan(math.radians(material.angle_of_repose_deg))
    z_lip = _node_of(geometry, lip_xy[0], lip_xy[1])
    # Room for everything poured so far to spill: as tall as the pile under the lip and this pour.
    height = volume_m3 / max(2.0 * half_width * h, h * h) + _loose_at(loose_of_box, geometry, z_lip)
    reach = half_width + _margin(height, tan_repose)
    window = _window(surface, loose_of_box, geometry, lip_xy, reach) if volume_m3 > 0.0 else None
    if window is None:
        return None
    box, z, loose, dx, dy = window
    along_lip = dx * across[0] + dy * across[1]
    off_lip = np.abs(dx * across[1] - dy * across[0])
    under = (np.abs(along_lip) <= max(half_width, 0.5 * h)) & (off_lip <= h)
    if not under.any():
        return None
    rise = np.where(under, volume_m3 / (under.sum() * h * h), 0.0)
    new_z, new_loose = z + rise, loose + rise
    relax_slopes(new_z, h, tan_repose, SLUMP_SWEEPS, SLUMP_TOLERANCE_M, new_loose, NO_WALL)
    return box, new_z - z, new_loose - loose


def _window(surface, loose_of_box, geometry, centre_xy, reach: float):
    """The nodes within reach of centre_xy in plan (clipped to the grid): (box, surface heights,
    loose heights, x and y offsets of the nodes from centre_xy), or None off the grid."""
    h = geometry.resolution
    col0, row0 = _node_of(geometry, centre_xy[0] - reach, centre_xy[1] - reach)
    col1, row1 = _node_of(geometry, centre_xy[0] + reach, centre_xy[1] + reach)
    col0, col1 = max(col0, 0), min(col1, geometry.size_x - 1)
    row0, row1 = max(row0, 0), min(row1, geometry.size_y - 1)
    if col1 < col0 or row1 < row0:
        return None
    z = surface[row0:row1 + 1, col0:col1 + 1].astype(np.float64)
    loose = loose_of_box(row0, col0, row1, col1)
    dx = (geometry.origin_x + (np.arange(col0, col1 + 1) + 0.5) * h)[None, :] - centre_xy[0]
    dy = (geometry.origin_y + (np.arange(row0, row1 + 1) + 0.5) * h)[:, None] - centre_xy[1]
    return (row0, col0, row1, col1), z, loose, dx, dy


def _margin(pile_height: float, tan_repose: float) -> float:
    """How far beyond its source a pile this high may spill (twice its slope's run), m."""
    return WINDOW_MARGIN_M + 2.0 * max(pile_height, 0.0) / tan_repose


def _loose_at(loose_of_box, geometry, node: tuple[int, int]) -> float:
    col, row = node
    if not (0 <= col < geometry.size_x and 0 <= row < geometry.size_y):
        return 0.0
    return float(loose_of_box(row, col, row, col)[0, 0])


def _node_of(geometry, x: float, y: float) -> tuple[int, int]:
    h = geometry.resolution
    return (int(math.floor((x - geometry.origin_x) / h)), int(math.floor((y - geometry.origin_y) / h)))
