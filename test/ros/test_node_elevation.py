"""terrain_node started on an elevation model (grid.initial_surface: a GeoTIFF)."""
import numpy as np
import pytest
from rclpy.parameter import Parameter
from terrain_deform_msgs.msg import HeightMap

from terrain_deform.core.elevation import read_elevation
from terrain_deform.testing import LATCHED, TerrainHarness, heightmap_array

pytest.importorskip("rasterio")
from elevation_cases import EAST, NORTH, plane, write_dem  # noqa: E402


def test_the_node_starts_on_an_elevation_model(tmp_path):
    path = write_dem(tmp_path / "plane.tif", plane(60, 60))
    params = [Parameter("grid.size_x", value=40), Parameter("grid.size_y", value=30),
              Parameter("grid.resolution", value=0.5), Parameter("grid.initial_surface", value=path),
              Parameter("grid.crs_offset_x", value=EAST + 10.0), Parameter("grid.crs_offset_y", value=NORTH - 50.0)]
    with TerrainHarness(parameter_overrides=params) as h:
        expected = read_elevation(path, h.node.sim.geometry, (EAST + 10.0, NORTH - 50.0)).heights
        np.testing.assert_allclose(np.array(h.node.sim.surface), expected, atol=1e-4)
        heightmap = h.wait_for_message(HeightMap, "terrain/heightmap", LATCHED)
        np.testing.assert_allclose(heightmap_array(heightmap), expected, atol=1e-4)
