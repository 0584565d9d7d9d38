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
from numba import njit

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
    lanes = (blade.u[0], blade.u[1], blade.e[0], blade.e[1], blade.half_width, blade.front)
    new_z, new_loose = z.copy(), loose.copy()
    wall = np.zeros(z.shape, dtype=np.bool_)
    n_ahead, ground_depth, face_depth, cut_m3, loaded_m3 = _cut_nodes(
        z, loose, dx[0], dy[:, 0], h, *lanes, travel, blade.edge_z, room_m3, new_z, new_loose, wall)
    if n_ahead == 0:
        return none
    # With its edge above the ground it pushes loose soil: a wedge without cohesion.
    pile_pushed = ground_depth < MIN_CUT_DEPTH_M
    depth, cohesion = (face_depth, 0.0) if pile_pushed else (ground_depth, material.cohesion_pa)
    relax_slopes(new_z, h, tan_repose, SLUMP_SWEEPS, SLUMP_TOLERANCE_M, new_loose, wall)

    force = np.zeros(3)
    surcharge = draught_n = wedge = 0.0
    phi = material.friction_angle_deg
    if depth >= MIN_CUT_DEPTH_M:
        bare = blade_force(2.0 * blade.half_width, depth, material.bulk_density, cohesion, phi,
                           rake_angle_deg=blade.rake_deg)
        wedge = depth * (1.0 / math.tan(math.radians(blade.rake_deg))
                         + 1.0 / math.tan(math.radians(bare.failure_angle_deg)))
    pile_on_wedge, box, pile_top = _after_cut(z, loose, new_z, new_loose, dx[0], dy[:, 0], h, *lanes,
                                              max(wedge, h), pile_pushed, blade.edge_z + depth)
    if depth >= MIN_CUT_DEPTH_M:
        surcharge = material.bulk_density * GRAVITY * pile_on_wedge
        draught = blade_force(2.0 * blade.half_width, depth, material.bulk_density, cohesion, phi,
                              rake_angle_deg=blade.rake_deg, surcharge=surcharge)
        force[:2] = -draught.horizontal * blade.u
        force[2] = -draught.vertical
        draught_n = draught.horizontal
    if box[0] < 0:
        return none
    r0, c0, r1, c1 = box
    terms = CutTerms(depth, surcharge, draught_n, cut_m3, loaded_m3)
    return CutResult((row0 + r0, col0 + c0, row0 + r1, col0 + c1),
                     np.ascontiguousarray(new_z[r0:r1 + 1, c0:c1 + 1] - z[r0:r1 + 1, c0:c1 + 1]),
                     np.ascontiguousarray(new_loose[r0:r1 + 1, c0:c1 + 1] - loose[r0:r1 + 1, c0:c1 + 1]),
                     force, terms, pile_top)


@njit(cache=True)
def _cut_nodes(z, loose, dx, dy, h, u0, u1, e0, e1, half_width, front, travel, edge_z, room_m3, new_z, new_loose,
               wall):
    """The cut over a window whose nodes lie dx (by column) and dy (by row) from the blade's centre (steps 1 and 2
    of the module's list): into new_z and new_loose (copies of z and loose), the blade's footprint
    marked in `wall`. Returns (nodes just ahead of the face, their mean ground depth below them
    (the surface less the loose layer) and mean surface height above the edge, m3 cut, m3 of it
    loaded); nothing is cut where no node lies ahead."""
    rows, cols = z.shape
    n_ahead = 0
    ground = face = 0.0
    for r in range(rows):
        for c in range(cols):
            s, lateral = _along_across(dx[c], dy[r], u0, u1, e0, e1)
            if abs(lateral) <= half_width and front < s <= front + 2.0 * h:
                n_ahead += 1
                ground += max(z[r, c] - loose[r, c] - edge_z, 0.0)
                face += max(z[r, c] - edge_z, 0.0)
    if n_ahead == 0:
        return 0, 0.0, 0.0, 0.0, 0.0
    n_lanes = int(math.floor(2.0 * half_width / h)) + 1
    cut_in_lane = np.zeros(n_lanes)
    nodes_ahead = np.zeros(n_lanes)
    floor = edge_z - FLOOR_CLEARANCE_M
    for r in range(rows):
        for c in range(cols):
            s, lateral = _along_across(dx[c], dy[r], u0, u1, e0, e1)
            if abs(lateral) > half_width:
                continue
            lane = min(int(math.floor((lateral + half_width) / h)), n_lanes - 1)
            if front < s <= front + 2.0 * h:
                nodes_ahead[lane] += 1.0
            if -front - travel - 0.5 * h <= s <= front:
                taken = max(z[r, c] - floor, 0.0)
                new_z[r, c] = z[r, c] - taken
                new_loose[r, c] = max(loose[r, c] - taken, 0.0)
                cut_in_lane[lane] += taken
                wall[r, c] = s >= -front - 0.5 * h
    cut_m3 = cut_in_lane.sum() * h * h
    loaded_m3 = min(cut_m3, max(room_m3, 0.0))
    if loaded_m3 > 0.0:  # into the bucket, every lane alike; the rest piles ahead
        cut_in_lane *= 1.0 - loaded_m3 / cut_m3
    # A lane with no node ahead (a blade across the grid's axes) shares its soil with all of them.
    orphan = 0.0
    for lane in range(n_lanes):
        if nodes_ahead[lane] == 0.0:
            orphan += cut_in_lane[lane]
    for r in range(rows):
        for c in range(cols):
            s, lateral = _along_across(dx[c], dy[r], u0, u1, e0, e1)
            if abs(lateral) <= half_width and front < s <= front + 2.0 * h:
                lane = min(int(math.floor((lateral + half_width) / h)), n_lanes - 1)
                deposit = cut_in_lane[lane] / nodes_ahead[lane] + orphan / n_ahead
                new_z[r, c] += deposit
                new_loose[r, c] += deposit
    return n_ahead, ground / n_ahead, face / n_ahead, cut_m3, loaded_m3


@njit(cache=True)
def _after_cut(z, loose, new_z, new_loose, dx, dy, h, u0, u1, e0, e1, half_width, front, wedge, pile_pushed,
               face_top):
    """After the pile has slumped (step 4's surcharge): the mean height of the pile on the failure
    wedge, `wedge` m ahead of the face (with the pile pushed, only what stands above the face's
    top, face_top; loose soil cut through counts whole), the node box that changed (rows, cols;
    -1 for none) and the loose layer's highest point."""
    rows, cols = z.shape
    on_wedge = 0
    height = pile_top = 0.0
    r0 = c0 = rows + cols
    r1 = c1 = -1
    for r in range(rows):
        for c in range(cols):
            pile_top = max(pile_top, new_loose[r, c])
            if new_z[r, c] != z[r, c] or new_loose[r, c] != loose[r, c]:
                r0, r1, c0, c1 = min(r0, r), max(r1, r), min(c0, c), max(c1, c)
            s, lateral = _along_across(dx[c], dy[r], u0, u1, e0, e1)
            if abs(lateral) <= half_width and front < s <= front + wedge:
                above = max(new_z[r, c] - face_top, 0.0) if pile_pushed else new_loose[r, c]
                height += min(above, new_loose[r, c])
                on_wedge += 1
    if r1 < 0:
        return 0.0, (-1, -1, -1, -1), pile_top
    return height / max(on_wedge, 1), (r0, c0, r1, c1), pile_top


@njit(cache=True, inline="always")
def _along_across(dx, dy, u0, u1, e0, e1):
    return dx * u0 + dy * u1, dx * e0 + dy * e1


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


def mouth_crossing(centre: np.ndarray, turn: np.ndarray, half: np.ndarray, point: np.ndarray) -> float | None:
    """Where soil falling straight down from `point` enters a bucket's mouth (the face at +x of
    its frame; centre, rotation (3, 3) and half-edges): the height at which it crosses the
    opening, or None where it misses it, or the mouth faces down or sideways (the soil would not
    stay in)."""
    normal = turn[:, 0]
    if normal[2] <= 1e-6:
        return None
    mouth = centre + normal * half[0]
    z = float(mouth[2] - (normal[0] * (point[0] - mouth[0]) + normal[1] * (point[1] - mouth[1])) / normal[2])
    if z > point[2]:
        return None
    hit = np.array([point[0], point[1], z]) - mouth
    if abs(float(turn[:, 1] @ hit)) <= half[1] and abs(float(turn[:, 2] @ hit)) <= half[2]:
        return z
    return None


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
