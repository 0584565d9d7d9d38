"""Conversions between the core's arrays and ROS messages; the node's only message code.

Sequences of primitives are filled from bytes (array.array), never element by element: a
1024 x 1024 heightmap then costs milliseconds instead of a tenth of a second.
"""
from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, TransformStamped, WrenchStamped
from nav_msgs.msg import MapMetaData, Odometry
from std_msgs.msg import ColorRGBA, Header
from terrain_deform_msgs.msg import BodyContact, HeightMap, HeightMapUpdate, TerrainEdit
from visualization_msgs.msg import Marker, MarkerArray

from ..core import edits
from ..core.bodies import BodyReport
from ..core.contact_law import ContactLaw
from ..core.grid import GridGeometry
from ..core.math3d import rotation
from ..shell.stats import ERROR, OK, WARN, Diagnosis
from .cdr import triangle_list_markers


def header(frame_id: str, stamp: Time) -> Header:
    return Header(frame_id=frame_id, stamp=stamp)


def diagnostic_array(name: str, diagnosis: Diagnosis, stamp: Time) -> DiagnosticArray:
    """One status, by diagnostic_updater's conventions: named "<node name>: <task>", and
    hardware_id "none" for what is no device."""
    level = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}[diagnosis.level]
    status = DiagnosticStatus(name=name, hardware_id="none", level=level, message=diagnosis.message,
                              values=[KeyValue(key=k, value=v) for k, v in diagnosis.values.items()])
    return DiagnosticArray(header=header("", stamp), status=[status])


def float32_sequence(values: np.ndarray) -> array.array:
    """One copy, straight from the array's buffer (rclpy keeps an array.array as it is)."""
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).data.cast("B"))
    return out


def float64_sequence(values: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).data.cast("B"))
    return out


def map_metadata(geometry: GridGeometry, stamp: Time) -> MapMetaData:
    info = MapMetaData()
    info.map_load_time = stamp
    info.resolution = float(geometry.resolution)
    info.width = geometry.size_x
    info.height = geometry.size_y
    info.origin.position.x = float(geometry.origin_x)
    info.origin.position.y = float(geometry.origin_y)
    info.origin.orientation.w = 1.0
    return info


def elevation_buffer(geometry: GridGeometry) -> array.array:
    """A float32 sequence for every node, its pages touched now: a 16M-node map's first
    HeightMap then copies into memory that is already there instead of faulting 64 MB in."""
    return array.array("f", bytes(4 * geometry.node_count))


def heightmap_msg(geometry: GridGeometry, surface: np.ndarray, frame_id: str, stamp: Time,
                  elevation: array.array | None = None) -> HeightMap:
    """The whole surface as a HeightMap; into `elevation` (elevation_buffer) when given, which
    the message then shares until the next call."""
    msg = HeightMap()
    msg.header = header(frame_id, stamp)
    msg.info = map_metadata(geometry, stamp)
    if elevation is None:
        msg.elevation = float32_sequence(surface.ravel())
    else:
        np.frombuffer(elevation, dtype=np.float32)[:] = surface.ravel()
        msg.elevation = elevation
    return msg


def heightmap_array(msg: HeightMap) -> np.ndarray:
    """The elevation grid of a HeightMap as a (height, width) float32 array."""
    return np.frombuffer(memoryview(msg.elevation), dtype=np.float32).reshape(msg.info.height, msg.info.width)


def heightmap_update_msg(surface: np.ndarray, box: tuple, frame_id: str, stamp: Time) -> HeightMapUpdate:
    r0, c0, r1, c1 = box
    msg = HeightMapUpdate()
    msg.header = header(frame_id, stamp)
    msg.x, msg.y = int(c0), int(r0)
    msg.width, msg.height = int(c1 - c0 + 1), int(r1 - r0 + 1)
    msg.elevation = float32_sequence(surface[r0:r1 + 1, c0:c1 + 1].ravel())
    return msg


def apply_update(grid: np.ndarray, update: HeightMapUpdate) -> None:
    patch = np.frombuffer(memoryview(update.elevation), dtype=np.float32).reshape(update.height, update.width)
    grid[update.y:update.y + update.height, update.x:update.x + update.width] = patch


GRID_MAP_LAYERS = ("elevation", "deformation", "sinkage_load")


def grid_map_msg(geometry: GridGeometry, layers: dict[str, np.ndarray], box, frame_id: str, stamp: Time):
    """grid_map_msgs/GridMap of the (row0, col0, row1, col1) box of the grid (all of it when
    box is None), one float32 layer per entry of `layers` (each the box's (rows, cols) values in
    the HeightMap's order).

    grid_map's conventions differ from OccupancyGrid's (and HeightMap's): info.pose is the centre
    of the map, not the corner of cell (0, 0); each layer is an Eigen column-major matrix whose
    row index i runs along -x from the +x edge and column index j along -y from the +y edge, so
    cell (i, j) is data[j * size_x + i] = heights[size_y - 1 - j, size_x - 1 - i], the heightmap
    flipped in both axes (grid_map_ros's toOccupancyGrid reverses the cell order for the same
    reason). The layout labels say it: dim[0] "column_index" (size_y), dim[1] "row_index" (size_x).
    """
    from grid_map_msgs.msg import GridMap
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension
    g = geometry
    r0, c0, r1, c1 = box if box is not None else (0, 0, g.size_y - 1, g.size_x - 1)
    rows, cols = r1 - r0 + 1, c1 - c0 + 1
    msg = GridMap()
    msg.header = header(frame_id, stamp)
    msg.info.resolution = float(g.resolution)
    msg.info.length_x = cols * float(g.resolution)
    msg.info.length_y = rows * float(g.resolution)
    msg.info.pose.position.x = float(g.origin_x + (c0 + 0.5 * cols) * g.resolution)
    msg.info.pose.position.y = float(g.origin_y + (r0 + 0.5 * rows) * g.resolution)
    msg.info.pose.orientation.w = 1.0
    msg.layers = list(layers)
    msg.basic_layers = ["elevation"] if "elevation" in layers else []
    for values in layers.values():
        array_msg = Float32MultiArray()
        array_msg.layout.dim = [
            MultiArrayDimension(label="column_index", size=rows, stride=rows * cols),
            MultiArrayDimension(label="row_index", size=cols, stride=cols)]
        array_msg.data = float32_sequence(values[::-1, ::-1])
        msg.data.append(array_msg)
    return msg


def grid_map_arrays(msg) -> dict[str, np.ndarray]:
    """The layers of a GridMap (no circular-buffer offset) as (rows along +y, cols along +x)
    float32 arrays in the HeightMap's order."""
    if msg.outer_start_index or msg.inner_start_index:
        raise ValueError("GridMap with a circular-buffer start index: not a map this node publishes")
    out = {}
    for name, data in zip(msg.layers, msg.data):
        ny, nx = data.layout.dim[0].size, data.layout.dim[1].size
        if data.layout.dim[0].label != "column_index":
            raise ValueError(f"layer {name}: row-major GridMap layouts are not read here")
        out[name] = np.frombuffer(memoryview(data.data), dtype=np.float32).reshape(ny, nx)[::-1, ::-1].copy()
    return out


def grid_map_corner(msg) -> tuple[float, float]:
    """(x, y) of the corner of a GridMap's cell nearest -x, -y (the HeightMap's origin)."""
    return (msg.info.pose.position.x - 0.5 * msg.info.length_x, msg.info.pose.position.y - 0.5 * msg.info.length_y)


def occupancy_grid_msg(geometry: GridGeometry, cost: np.ndarray, frame_id: str, stamp: Time, out=None):
    """nav_msgs/OccupancyGrid of an int8 (rows, cols) cost grid, the HeightMap's layout."""
    from nav_msgs.msg import OccupancyGrid
    msg = OccupancyGrid() if out is None else out
    msg.header = header(frame_id, stamp)
    msg.info = map_metadata(geometry, stamp)
    data = array.array("b")
    data.frombytes(np.ascontiguousarray(cost, dtype=np.int8).data.cast("B"))
    msg.data = data
    return msg


def occupancy_grid_array(msg) -> np.ndarray:
    """The data of an OccupancyGrid as an int8 (height, width) array (row along +y)."""
    return np.frombuffer(memoryview(msg.data), dtype=np.int8).reshape(msg.info.height, msg.info.width).copy()


def _rotate_inverse(q_wxyz, v):
    """v expressed in the frame rotated by q (i.e. R(q)^T v)."""
    return rotation(np.asarray(q_wxyz, dtype=np.float64)).T @ np.asarray(v)


def _set_header(msg, frame_id: str, stamp: Time) -> None:
    msg.header.frame_id = frame_id
    msg.header.stamp.sec = stamp.sec
    msg.header.stamp.nanosec = stamp.nanosec


def _set_vector(vector, values) -> None:
    vector.x, vector.y, vector.z = float(values[0]), float(values[1]), float(values[2])


def _set_wrench(wrench, report: BodyReport) -> None:
    _set_vector(wrench.force, report.force)
    _set_vector(wrench.torque, report.torque)


# Each *_msg fills `out` when given (the node keeps one message per body and topic, because
# building a message's nested fields costs more than publishing it) or a new message.
def wrench_msg(report: BodyReport, frame_id: str, stamp: Time, out: WrenchStamped | None = None) -> WrenchStamped:
    msg = WrenchStamped() if out is None else out
    _set_header(msg, frame_id, stamp)
    _set_wrench(msg.wrench, report)
    return msg


def odometry_msg(report: BodyReport, frame_id: str, child_frame_id: str, stamp: Time,
                 out: Odometry | None = None) -> Odometry:
    """Pose in the terrain frame; twist in the body frame (child_frame_id, the body's tf frame),
    as REP 105 has it."""
    msg = Odometry() if out is None else out
    _set_header(msg, frame_id, stamp)
    msg.child_frame_id = child_frame_id
    _set_vector(msg.pose.pose.position, report.position)
    q = msg.pose.pose.orientation
    q.w, q.x, q.y, q.z = (float(c) for c in report.orientation)
    _set_vector(msg.twist.twist.linear, _rotate_inverse(report.orientation, report.velocity))
    _set_vector(msg.twist.twist.angular, _rotate_inverse(report.orientation, report.angular_velocity))
    return msg


def body_transform(report: BodyReport, frame_id: str, child_frame_id: str, stamp: Time,
                   out: TransformStamped | None = None) -> TransformStamped:
    """The body's pose as a tf transform frame_id -> child_frame_id (the same as its odometry)."""
    msg = TransformStamped() if out is None else out
    _set_header(msg, frame_id, stamp)
    msg.child_frame_id = child_frame_id
    _set_vector(msg.transform.translation, report.position)
    q = msg.transform.rotation
    q.w, q.x, q.y, q.z = (float(c) for c in report.orientation)
    return msg


def contact_msg(report: BodyReport, frame_id: str, stamp: Time, out: BodyContact | None = None) -> BodyContact:
    msg = BodyContact() if out is None else out
    _set_header(msg, frame_id, stamp)
    msg.body = report.name
    msg.in_contact = bool(report.in_contact)
    _set_vector(msg.contact_point, report.contact_point)
    msg.sinkage_m = float(report.sinkage)
    msg.contact_area_m2 = float(report.contact_area)
    _set_wrench(msg.wrench, report)
    msg.normal_load_n = float(report.normal_load)
    wheel = report.wheel
    nan = float("nan")
    msg.slip_ratio = wheel.slip_ratio if wheel else nan
    msg.slip_angle_rad = wheel.slip_angle if wheel else nan
    msg.drawbar_pull_n = wheel.drawbar_pull if wheel else nan
    msg.rolling_resistance_torque_nm = wheel.rolling_resistance_torque if wheel else nan
    msg.forward_speed_mps = wheel.forward_speed if wheel else nan
    msg.wheel_spin_rad_s = wheel.spin_rate if wheel else nan
    cut = report.cut
    msg.cut_depth_m = cut.depth if cut else nan
    msg.surcharge_pa = cut.surcharge if cut else nan
    msg.draught_n = cut.draught if cut else nan
    msg.load_volume_m3 = cut.load_m3 if cut else nan
    msg.load_mass_kg = cut.load_kg if cut else nan
    if report.law is not None:
        _set_contact_law(msg.law, report.law)
    return msg


def _set_contact_law(out, law: ContactLaw) -> None:
    _set_vector(out.position, law.position)
    _set_vector(out.velocity, law.velocity)
    _set_vector(out.force, law.force)
    _set_vector(out.torque, law.torque)
    _set_vector(out.normal, law.normal)
    out.penetration_m = float(law.penetration)
    out.normal_stiffness_n_per_m = float(law.normal_stiffness)
    out.normal_damping_n_s_per_m = float(law.normal_damping)
    out.loading_stiffness_n_per_m = float(law.loading_stiffness)
    out.yield_margin_n = float(law.yield_margin)
    out.loading_exponent = float(law.loading_exponent)
    out.stiffness = np.ascontiguousarray(law.stiffness, dtype=np.float64).ravel()
    out.damping = np.ascontiguousarray(law.damping, dtype=np.float64).ravel()


def contact_law_from_msg(msg: BodyContact) -> ContactLaw:
    """The ContactLaw of a BodyContact message, for a client's ContactCoupling."""
    law = msg.law

    def vec(v):
        return np.array([v.x, v.y, v.z])

    return ContactLaw(vec(law.position), vec(law.velocity), vec(law.force), vec(law.torque), vec(law.normal),
                      law.penetration_m, law.normal_stiffness_n_per_m, law.normal_damping_n_s_per_m,
                      np.asarray(law.stiffness, dtype=np.float64).reshape(3, 3),
                      np.asarray(law.damping, dtype=np.float64).reshape(3, 3),
                      np.array([msg.contact_point.x, msg.contact_point.y, msg.contact_point.z]),
                      law.loading_stiffness_n_per_m, law.yield_margin_n, law.loading_exponent)


def _height_colours(z: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """Earth tones from low (dark brown) to high (light sand), RGBA in [0, 1]."""
    t = np.clip((z - z_lo) / max(z_hi - z_lo, 1e-9), 0.0, 1.0)[:, None]
    low = np.array([0.30, 0.20, 0.12])
    high = np.array([0.90, 0.82, 0.60])
    return np.hstack([low + t * (high - low), np.ones((len(z), 1))])


class MeshTiler:
    """The terrain as TRIANGLE_LIST markers, one per tile, decimated to at most max_cells per side."""

    def __init__(self, geometry: GridGeometry, tile_cells: int = 32, max_cells: int = 256):
        self.geometry = geometry
        self.stride = max(1, -(-max(geometry.size_x - 1, geometry.size_y - 1) // max_cells))
        self.tile_nodes = tile_cells * self.stride  # grid nodes per tile side
        self.tiles_x = -(-(geometry.size_x - 1) // self.tile_nodes)
        self.tiles_y = -(-(geometry.size_y - 1) // self.tile_nodes)
        xs, ys = geometry.node_xy()
        self._xs, self._ys = xs, ys

    @property
    def tile_count(self) -> int:
        return self.tiles_x * self.tiles_y

    def tiles_in_box(self, box) -> list[int]:
        """Tiles holding any node of the (r0, c0, r1, c1) box (a node on a border: both sides)."""
        if box is None:
            return []
        r0, c0, r1, c1 = box
        n = self.tile_nodes
        tr = range(max((r0 - 1) // n, 0), min(r1 // n, self.tiles_y - 1) + 1)
        tc = range(max((c0 - 1) // n, 0), min(c1 // n, self.tiles_x - 1) + 1)
        return [r * self.tiles_x + c for r in tr for c in tc]

    def tile_triangles(self, tile: int, surface: np.ndarray, z_range: tuple[float, float]):
        """(points (N, 3) float64, colours (N, 4) float32) of a tile's triangle list."""
        g, s = self.geometry, self.stride
        tr, tc = divmod(tile, self.tiles_x)
        rows = np.arange(tr * self.tile_nodes, min((tr + 1) * self.tile_nodes, g.size_y - 1) + 1, s)
        cols = np.arange(tc * self.tile_nodes, min((tc + 1) * self.tile_nodes, g.size_x - 1) + 1, s)
        if len(rows) < 2 or len(cols) < 2:
            return np.zeros((0, 3)), np.zeros((0, 4), dtype=np.float32)
        z = surface[np.ix_(rows, cols)]
        gx, gy = np.meshgrid(self._xs[cols], self._ys[rows])
        # Two counter-clockwise triangles per (decimated) cell, the core's diagonal.
        idx = np.arange(len(rows) * len(cols)).reshape(len(rows), len(cols))
        a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        order = np.stack([a, b, c, a, c, d], axis=1).ravel()
        points = np.column_stack([gx.ravel()[order], gy.ravel()[order], z.ravel()[order]])
        return points, _height_colours(points[:, 2], *z_range).astype(np.float32)

    def marker(self, tile: int, surface: np.ndarray, frame_id: str, stamp: Time,
               z_range: tuple[float, float]) -> Marker:
        """One tile as a message object (what serialized_markers writes as bytes)."""
        m = Marker()
        m.header = header(frame_id, stamp)
        m.ns = "terrain"
        m.id = int(tile)
        m.type = Marker.TRIANGLE_LIST
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 1.0
        m.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        points, colours = self.tile_triangles(tile, surface, z_range)
        m.points = [Point(x=x, y=y, z=z) for x, y, z in points.tolist()]
        m.colors = [ColorRGBA(r=r, g=g, b=b, a=a) for r, g, b, a in colours.tolist()]
        return m

    def markers(self, tiles, surface, frame_id, stamp, z_range) -> MarkerArray:
        return MarkerArray(markers=[self.marker(t, surface, frame_id, stamp, z_range) for t in tiles])

    def serialized_markers(self, tiles, surface, frame_id: str, stamp: Time, z_range) -> bytes:
        """The MarkerArray of markers() as serialized bytes for Publisher.publish, ~50x faster."""
        data = [(int(t), *self.tile_triangles(t, surface, z_range)) for t in tiles]
        return triangle_list_markers(data, frame_id, stamp.sec, stamp.nanosec)


def terrain_edit_from_msg(msg: TerrainEdit) -> edits.TerrainEdit:
    """The core's edit from a message; EditError where its arrays do not fit together."""
    if len(msg.polygon_x) != len(msg.polygon_y):
        raise edits.EditError("bad_value", f"polygon_x has {len(msg.polygon_x)} values, polygon_y "
                                           f"{len(msg.polygon_y)}")
    if msg.operation not in tuple(edits.EditOperation) or msg.shape not in tuple(edits.EditShape):
        raise edits.EditError("bad_value", f"unknown operation {msg.operation} or shape {msg.shape}")
    raster = None
    if msg.shape == edits.EditShape.RASTER:
        rows, cols = int(msg.raster_rows), int(msg.raster_cols)
        if rows * cols > edits.MAX_EDIT_NODES or len(msg.raster) > edits.MAX_EDIT_NODES:
            raise edits.EditError("too_large", f"raster of {max(rows * cols, len(msg.raster))} cells, more than "
                                               f"{edits.MAX_EDIT_NODES}")
        if rows * cols != len(msg.raster) or rows == 0:
            raise edits.EditError("bad_value", f"raster of {len(msg.raster)} values for {rows} x {cols} cells")
        raster = np.asarray(msg.raster, dtype=np.float32).reshape(rows, cols)
    polygon = np.column_stack([np.asarray(msg.polygon_x, dtype=np.float64),
                               np.asarray(msg.polygon_y, dtype=np.float64)])
    return edits.TerrainEdit(edits.EditOperation(msg.operation), edits.EditShape(msg.shape),
                             (msg.centre.x, msg.centre.y), msg.radius_x, msg.radius_y, msg.yaw,
                             polygon if len(polygon) else None, msg.amount, raster, msg.raster_resolution)
