"""Small GeoTIFF elevation models written with rasterio, for the elevation tests."""
import numpy as np
import rasterio
from rasterio.transform import from_origin

UTM = "EPSG:32633"  # WGS 84 / UTM zone 33N, metres
EAST, NORTH = 500_000.0, 5_000_000.0  # the raster's top-left corner


def write_dem(path, values, cell=1.0, crs=UTM, nodata=None, west=EAST, top=NORTH):
    rows, cols = values.shape
    with rasterio.open(path, "w", driver="GTiff", height=rows, width=cols, count=1, dtype="float32", crs=crs,
                       transform=from_origin(west, top, cell, cell), nodata=nodata, tiled=True,
                       blockxsize=64, blockysize=64) as out:
        out.write(values.astype(np.float32), 1)
    return str(path)


def plane(rows, cols, cell=1.0, west=EAST, top=NORTH):
    """z = 100 + 0.02 E' - 0.01 N' at the cell centres (E', N' from the corner)."""
    e = west + (np.arange(cols) + 0.5) * cell - EAST
    n = top - (np.arange(rows) + 0.5) * cell - (NORTH - rows * cell)
    return 100.0 + 0.02 * e[None, :] - 0.01 * n[:, None]
