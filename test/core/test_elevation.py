"""Initial heights from an elevation model (core.elevation, grid.initial_surface: a GeoTIFF):
resampled bilinearly onto the grid in the raster's projected CRS less an offset, read window by
window, nodata filled or refused under a start, unusable rasters refused with a reason."""
import numpy as np
import pytest

from terrain_deform.core import GridGeometry
from terrain_deform.core.elevation import ElevationError, read_elevation
from terrain_deform.core.persistence import load_initial_surface

rasterio = pytest.importorskip("rasterio")

from elevation_cases import EAST, NORTH, UTM, plane, write_dem  # noqa: E402


def test_a_1_m_dem_becomes_a_2_cm_grid_and_a_plane_stays_a_plane(tmp_path):
    path = write_dem(tmp_path / "plane.tif", plane(200, 300))
    geometry = GridGeometry(500, 400, 0.02, origin_x=3.0, origin_y=-6.0)
    offset = (EAST + 100.0, NORTH - 200.0 + 50.0)  # the terrain frame's origin in the CRS
    dem = read_elevation(path, geometry, offset)
    xs, ys = geometry.node_xy()
    e = xs + offset[0] - EAST
    n = ys + offset[1] - (NORTH - 200.0)
    expected = 100.0 + 0.02 * e[None, :] - 0.01 * n[:, None]
    np.testing.assert_allclose(dem.heights, expected, atol=2e-5)  # float32 raster
    assert not dem.holes.any() and dem.crs == UTM and dem.raster_resolution == (1.0, 1.0)


def test_between_cell_centres_the_height_is_bilinear(tmp_path):
    values = np.array([[0.0, 1.0], [2.0, 7.0]])  # top row first
    path = write_dem(tmp_path / "four.tif", values, cell=10.0)
    geometry = GridGeometry(4, 4, 2.5, origin_x=5.0, origin_y=5.0)  # nodes 6.25 .. 13.75 m from the corner
    heights = read_elevation(path, geometry, (EAST, NORTH - 20.0)).heights
    # Node (row 0, col 0) at 6.25 m east and north of the corner: 0.125 of the way from the
    # south-western centre (at 5 m, value 2) to its neighbours (7 east, 0 north, 1 north-east).
    t = 0.125
    south, north = 2.0 * (1 - t) + 7.0 * t, 0.0 * (1 - t) + 1.0 * t
    assert heights[0, 0] == pytest.approx(south * (1 - t) + north * t)  # 2.3125
    t = 0.875  # node (3, 3), 13.75 m east and north
    south, north = 2.0 * (1 - t) + 7.0 * t, 0.0 * (1 - t) + 1.0 * t
    assert heights[3, 3] == pytest.approx(south * (1 - t) + north * t)  # 1.5625


def test_the_raster_is_read_window_by_window(tmp_path):
    values = np.random.default_rng(3).normal(size=(1000, 1000))
    path = write_dem(tmp_path / "big.tif", values)
    geometry = GridGeometry(1000, 1000, 0.05)  # 50 m square in the middle of a 1 km raster
    dem = read_elevation(path, geometry, (EAST + 400.0, NORTH - 600.0), strip_rows=200)
    assert dem.windows_read == 5
    assert dem.largest_window_cells <= 52 * 12  # a strip's 50 m x 10 m and a cell of margin
    assert dem.largest_window_cells < 1e-3 * values.size


def test_nodata_is_filled_from_the_nearest_node_but_refused_under_a_start(tmp_path):
    values = plane(100, 100)
    values[40:60, 40:60] = -9999.0
    path = write_dem(tmp_path / "hole.tif", values, nodata=-9999.0)
    geometry = GridGeometry(100, 100, 1.0)
    offset = (EAST, NORTH - 100.0)
    dem = read_elevation(path, geometry, offset, keep_xy=[(10.0, 10.0)])
    assert dem.holes[50, 50] and not dem.holes[10, 10] and np.all(np.isfinite(dem.heights))
    assert dem.heights.min() > 90.0  # nodata never becomes a height
    with pytest.raises(ElevationError, match="no data under the start"):
        read_elevation(path, geometry, offset, keep_xy=[(50.0, 50.0)])


@pytest.mark.parametrize("crs, reason", [("EPSG:4326", "geographic CRS"), (None, "no CRS")])
def test_a_raster_without_a_projected_crs_is_refused(tmp_path, crs, reason):
    path = write_dem(tmp_path / "geo.tif", plane(20, 20), crs=crs)
    with pytest.raises(ElevationError, match=reason):
        read_elevation(path, GridGeometry(10, 10, 1.0), (EAST, NORTH - 20.0))


def test_an_unreadable_raster_or_a_grid_beside_it_is_refused(tmp_path):
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"not a tiff")
    with pytest.raises(ElevationError, match="does not open"):
        load_initial_surface(GridGeometry(10, 10, 1.0), str(broken))
    path = write_dem(tmp_path / "plane.tif", plane(20, 20))
    with pytest.raises(ElevationError, match="outside the raster"):
        read_elevation(path, GridGeometry(10, 10, 1.0), (EAST + 1000.0, NORTH))
