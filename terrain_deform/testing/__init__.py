"""Launch-free test helpers for suites that run terrain_node in-process (harness.py):

    from terrain_deform.testing import TerrainHarness
"""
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

__all__ = ["LATCHED", "STREAM", "TerrainHarness", "TfTreePublisher", "grid_map_corner", "grid_map_layers",
           "heightmap_array", "occupancy_grid_array"]
