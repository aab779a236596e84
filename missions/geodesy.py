"""The local metric frame about a survey origin: WGS84 <-> ENU metres, through pyproj only.

The horizontal frame is an azimuthal equidistant projection centred on the origin (distances
and bearings from the origin are exact, scale error under 1e-6 within a few km); heights are
plain differences of ellipsoidal height, so ``z`` stays a height and never dips with the
Earth's curvature over a building-sized site.

>>> frame = LocalFrame(47.397743, 8.545594, 489.6)
>>> x, y = frame.to_local(47.397743, 8.545594)
>>> round(float(x), 6), round(float(y), 6)
(0.0, 0.0)
>>> lat, lon = frame.to_wgs84(100.0, 0.0)
>>> round(float(lat), 6), round(float(lon), 5)
(47.397743, 8.54692)
"""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Geod, Transformer

__all__ = ["GEOD", "LocalFrame", "distance_m"]

GEOD = Geod(ellps="WGS84")

FloatArray = npt.NDArray[np.float64]


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Geodesic distance on the WGS84 ellipsoid."""
    _, _, dist = GEOD.inv(lon1, lat1, lon2, lat2)
    return float(dist)


@lru_cache(maxsize=256)
def _aeqd(latitude_deg: float, longitude_deg: float) -> CRS:
    """The azimuthal equidistant CRS about one origin, built once per origin.

    A survey makes a frame about the same origin for every file it writes; building pyproj's
    CRS and transformers each time cost 9 ms apiece, 0.4 s of a crowded site's 2 s of outputs.
    """
    return CRS.from_proj4(
        f"+proj=aeqd +lat_0={latitude_deg} +lon_0={longitude_deg} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"
    )


@lru_cache(maxsize=64)
def _transformers(latitude_deg: float, longitude_deg: float, thread: int) -> tuple[Transformer, Transformer]:
    """WGS84 -> local and local -> WGS84 about one origin, for one thread.

    pyproj's transformers are reusable but not shared safely between threads, hence the key.
    """
    crs = _aeqd(latitude_deg, longitude_deg)
    return (
        Transformer.from_crs("EPSG:4326", crs, always_xy=True),
        Transformer.from_crs(crs, "EPSG:4326", always_xy=True),
    )


class LocalFrame:
    """ENU metres about (lat, lon, ground altitude AMSL)."""

    def __init__(self, latitude_deg: float, longitude_deg: float, altitude_amsl_m: float = 0.0) -> None:
        self.latitude_deg = float(latitude_deg)
        self.longitude_deg = float(longitude_deg)
        self.altitude_amsl_m = float(altitude_amsl_m)

    @property
    def crs(self) -> CRS:
        """The projected CRS of the local frame."""
        return _aeqd(self.latitude_deg, self.longitude_deg)

    @property
    def _forward(self) -> Transformer:
        return _transformers(self.latitude_deg, self.longitude_deg, threading.get_ident())[0]

    @property
    def _inverse(self) -> Transformer:
        return _transformers(self.latitude_deg, self.longitude_deg, threading.get_ident())[1]

    def to_local(self, latitude_deg: npt.ArrayLike, longitude_deg: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(x east, y north) metres of WGS84 positions (scalars or arrays)."""
        x, y = self._forward.transform(np.asarray(longitude_deg, float), np.asarray(latitude_deg, float))
        return np.asarray(x, float), np.asarray(y, float)

    def to_wgs84(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(latitude, longitude) degrees of local positions (scalars or arrays)."""
        lon, lat = self._inverse.transform(np.asarray(x_m, float), np.asarray(y_m, float))
        return np.asarray(lat, float), np.asarray(lon, float)

    def transformer_from(self, crs: str | int) -> Transformer:
        """A transformer from another CRS (say a mesh's UTM zone) into this local frame."""
        return Transformer.from_crs(CRS.from_user_input(crs), self.crs, always_xy=True)

    def amsl(self, z_m: npt.ArrayLike) -> FloatArray:
        """Height above sea level of a local height."""
        out: FloatArray = np.asarray(z_m, float) + self.altitude_amsl_m
        return out
