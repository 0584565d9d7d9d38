"""Record ROS 2 topics to MCAP (ros2msg schemas, CDR messages), as `ros2 bag` and Foxglove read.

Messages are written as the raw CDR bytes rclpy hands to a raw subscription, so recording
costs no deserialisation. Schemas are the full .msg definitions with their dependencies,
concatenated the way rosbag2 stores them.
"""
from __future__ import annotations

import os
import pathlib
import re
import sys

from mcap.writer import CompressionType, Writer

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def _share_dirs() -> list[pathlib.Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [pathlib.Path(p) / "share" for p in prefixes]


def _definition_text(package: str, name: str) -> str:
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"no definition for {package}/msg/{name} under {_share_dirs()}")


def _dependencies(package: str, text: str) -> list[tuple[str, str]]:
    """Message types a definition uses (constants and primitives skipped)."""
    deps = []
    for line in text.splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) < 2 or "=" in words[1] or "=" in words[0]:
            continue  # blank, or a constant
        base = re.sub(r"\[.*\]$", "", words[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if "/" in base:
            parts = base.split("/")
            pkg, msg = parts[0], parts[-1]
        else:
            pkg, msg = package, base
        deps.append((pkg, msg))
    return deps


def full_definition(datatype: str) -> str:
    """The rosbag2 'ros2msg' schema of a type such as 'nav_msgs/msg/Odometry'."""
    package, _, name = datatype.split("/")
    text = _definition_text(package, name)
    seen, order = set(), []
    stack = list(reversed(_dependencies(package, text)))
    while stack:
        pkg, msg = stack.pop()
        if (pkg, msg) in seen:
            continue
        seen.add((pkg, msg))
        sub = _definition_text(pkg, msg)
        order.append((pkg, msg, sub))
        stack.extend(reversed(_dependencies(pkg, sub)))
    parts = [text.rstrip("\n")]
    for pkg, msg, sub in order:
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{msg}\n{sub.rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def datatype_of(msg_type) -> str:
    module = msg_type.__module__.split(".")[0]
    return f"{module}/msg/{msg_type.__name__}"


class McapRecorder:
    def __init__(self, path: str | os.PathLike):
        self._file = open(path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="terrain_deform")
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msg_type) -> None:
        datatype = datatype_of(msg_type)
        schema = self._writer.register_schema(name=datatype, encoding="ros2msg",
                                              data=full_definition(datatype).encode())
        self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="cdr",
                                                              schema_id=schema)
        self.counts[topic] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                 sequence=self.counts[topic])
        self.counts[topic] += 1

    def close(self) -> None:
        self._writer.finish()
        self._file.close()
