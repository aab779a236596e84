"""The ground from a DEM GeoTIFF (``dem``), resampled with rasterio onto a local grid about the origin."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from pyproj import Transformer

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.site.file import SiteFile

__all__ = ["DEM_MAX_EXTENT_M", "DEM_MIN_RES_M", "DemGrid", "read_dem"]


@dataclass(frozen=True)
class DemGrid:
    """The DEM resampled to the local frame: ground z (relative to the origin) on cell centres, NaN = none."""

    x0: float
    y0: float
    res: float
    z: np.ndarray  # (ny, nx), row = y index


DEM_MAX_EXTENT_M = 400.0  # the DEM is read this far round the origin at most
DEM_MIN_RES_M = 0.5


def read_dem(site: SiteFile, frame: LocalFrame) -> DemGrid:
    """Read ``site.dem`` with rasterio and resample it (bilinear) onto a local grid about the origin."""
    import rasterio  # a site without a DEM never pays for the import
    from rasterio.errors import RasterioError

    assert site.dem is not None
    path = site.path_of(site.dem)
    try:
        with warnings.catch_warnings():  # a file without georeference is refused below, in one line
            warnings.simplefilter("ignore")
            with rasterio.open(path) as src:
                band = src.read(1, masked=True).astype(float).filled(np.nan)
                transform, crs = src.transform, src.crs
    except (RasterioError, OSError) as exc:
        raise SiteError(f"cannot read the DEM: {exc}".splitlines()[0], source=str(path), field="dem") from exc
    if crs is None:
        raise SiteError("the DEM GeoTIFF has no CRS", source=str(path), field="dem")
    if not np.isfinite(band).any():
        raise SiteError("the DEM holds no valid height", source=str(path), field="dem")
    res = max(DEM_MIN_RES_M, min(abs(transform.a), abs(transform.e)))
    axis = np.arange(-DEM_MAX_EXTENT_M, DEM_MAX_EXTENT_M + res, res)
    xx, yy = np.meshgrid(axis, axis)
    lat, lon = frame.to_wgs84(xx.ravel(), yy.ravel())
    try:
        to_dem = Transformer.from_crs("EPSG:4326", crs.to_wkt(), always_xy=True)
        ex, ey = to_dem.transform(lon, lat)
    except Exception as exc:  # pyproj raises several kinds for an unusable CRS: one boundary
        raise SiteError(f"unusable CRS: {exc}".splitlines()[0], source=str(path), field="dem") from exc
    inverse = ~transform
    cols, rows = inverse @ (np.asarray(ex), np.asarray(ey))
    from scipy import ndimage

    filled = np.where(np.isfinite(band), band, np.nanmean(band))
    z = ndimage.map_coordinates(
        filled, [np.asarray(rows) - 0.5, np.asarray(cols) - 0.5], order=1, mode="nearest"
    )
    h, w = band.shape
    nearest = (
        np.clip(np.round(np.asarray(rows) - 0.5).astype(int), 0, h - 1),
        np.clip(np.round(np.asarray(cols) - 0.5).astype(int), 0, w - 1),
    )
    outside = (
        (np.asarray(cols) < 0) | (np.asarray(rows) < 0) | (np.asarray(cols) > w) | (np.asarray(rows) > h)
    )
    z = np.where(outside | ~np.isfinite(band[nearest]), np.nan, z - frame.altitude_amsl_m)
    grid = z.reshape(xx.shape)
    if not np.isfinite(grid).any():
        raise SiteError("the DEM does not cover the site", source=str(path), field="dem")
    return DemGrid(float(axis[0]), float(axis[0]), float(res), grid)
