"""Serialized (CDR, little-endian) MarkerArray of TRIANGLE_LIST tiles, written from numpy.

Arrays of nested messages (geometry_msgs/Point[], std_msgs/ColorRGBA[]) have no fast path in
rclpy: building a 64k-cell mesh as Python objects costs ~70 ms. Publishers accept serialized
bytes, and a triangle list's points and colours are plain float64 x 3 and float32 x 4 rows, so
the message is written here directly. The layout is XCDR1 as rmw implementations use it:
a 4-byte encapsulation header, then every primitive aligned to its size relative to the data
start. The test suite checks the bytes against rclpy.serialization of the same message.
"""
from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
TRIANGLE_LIST = 11  # visualization_msgs/Marker.TRIANGLE_LIST
ADD = 0


class CdrWriter:
    def __init__(self) -> None:
        self._chunks: list[bytes] = [ENCAPSULATION_CDR_LE]
        self._size = 0  # bytes after the encapsulation header (the alignment origin)

    def _put(self, data: bytes) -> None:
        self._chunks.append(data)
        self._size += len(data)

    def align(self, n: int) -> None:
        pad = -self._size % n
        if pad:
            self._put(b"\x00" * pad)

    def pack(self, fmt: str, *values, alignment: int) -> None:
        self.align(alignment)
        self._put(struct.pack("<" + fmt, *values))

    def uint32(self, value: int) -> None:
        self.pack("I", value, alignment=4)

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.uint32(len(data))
        self._put(data)

    def array(self, values: np.ndarray, alignment: int) -> None:
        """A sequence of fixed-size rows: its length, then the raw little-endian rows."""
        self.uint32(len(values))
        if len(values):
            self.align(alignment)
            self._put(np.ascontiguousarray(values).astype(values.dtype.newbyteorder("<"), copy=False).tobytes())

    def getvalue(self) -> bytes:
        return b"".join(self._chunks)


def _header(w: CdrWriter, frame_id: str, sec: int, nanosec: int) -> None:
    w.pack("iI", sec, nanosec, alignment=4)
    w.string(frame_id)


def triangle_list_markers(tiles, frame_id: str, sec: int, nanosec: int) -> bytes:
    """tiles: (marker id, points (N, 3) float64, colours (N, 4) float32) per marker; the pose is
    the identity, scale 1, colour white, no lifetime, as MeshTiler.marker builds them."""
    w = CdrWriter()
    w.uint32(len(tiles))
    for marker_id, points, colours in tiles:
        _header(w, frame_id, sec, nanosec)
        w.string("terrain")
        w.pack("iii", marker_id, TRIANGLE_LIST, ADD, alignment=4)
        w.pack("7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, alignment=8)  # pose
        w.pack("3d", 1.0, 1.0, 1.0, alignment=8)  # scale
        w.pack("4f", 1.0, 1.0, 1.0, 1.0, alignment=4)  # colour
        w.pack("iI", 0, 0, alignment=4)  # lifetime
        w.pack("?", False, alignment=1)  # frame_locked
        w.array(np.asarray(points, dtype=np.float64), 8)
        w.array(np.asarray(colours, dtype=np.float32), 4)
        w.string("")  # texture_resource
        _header(w, "", 0, 0)  # texture: sensor_msgs/CompressedImage
        w.string("")  # texture.format
        w.uint32(0)  # texture.data
        w.uint32(0)  # uv_coordinates
        w.string("")  # text
        w.string("")  # mesh_resource
        w.string("")  # mesh_file.filename
        w.uint32(0)  # mesh_file.data
        w.pack("?", False, alignment=1)  # mesh_use_embedded_materials
    return w.getvalue()
