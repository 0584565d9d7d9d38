"""Launch-free test helpers: the node in-process (harness.py: TerrainHarness, TfTreePublisher, the
maps as arrays) and as a process (process.py: NodeProcess, spin_until).

    from terrain_deform.testing import TerrainHarness
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__all__ = ["LATCHED", "STREAM", "TerrainHarness", "TfTreePublisher", "grid_map_corner", "grid_map_layers",
           "heightmap_array", "occupancy_grid_array", "NodeProcess", "console_script", "spin_until"]
_PROCESS = ("NodeProcess", "console_script", "spin_until")


def __getattr__(name: str):
    # Imported on first use: process.py needs no rclpy, the harness loads the whole node.
    if name in _PROCESS:
        return getattr(importlib.import_module(".process", __name__), name)
    if name in __all__:
        return getattr(importlib.import_module(".harness", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if TYPE_CHECKING:
    from .harness import (
        LATCHED,
        STREAM,
        TerrainHarness,
        TfTreePublisher,
        grid_map_corner,
        grid_map_layers,
        heightmap_array,
        occupancy_grid_array,
    )
    from .process import NodeProcess, console_script, spin_until
