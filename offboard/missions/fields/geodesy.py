"""WGS84 latitude / longitude <-> local east / north metres, through pyproj.

The projection is a transverse Mercator centred on an origin (scale 1 on its
central meridian): over a field of a few kilometres its scale error is below
1e-6 and its grid convergence at the origin is zero, so east / north are the
local ENU frame's to the millimetre. Geodesy lives here only; everything
downstream works in local metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pyproj import CRS, Transformer


class LocalProjection:
    """East / north metres around ``(origin_lat_deg, origin_lon_deg)``."""

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float) -> None:
        if not (math.isfinite(origin_lat_deg) and -85.0 <= origin_lat_deg <= 85.0):
            raise ValueError(f"origin latitude {origin_lat_deg!r} is outside -85..85 deg")
        if not (math.isfinite(origin_lon_deg) and -180.0 <= origin_lon_deg <= 180.0):
            raise ValueError(f"origin longitude {origin_lon_deg!r} is outside -180..180 deg")
        self.origin_lat_deg = float(origin_lat_deg)
        self.origin_lon_deg = float(origin_lon_deg)
        local = CRS.from_proj4(
            f"+proj=tmerc +lat_0={self.origin_lat_deg:.10f} +lon_0={self.origin_lon_deg:.10f}"
            " +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        wgs84 = CRS.from_epsg(4326)
        self._forward = Transformer.from_crs(wgs84, local, always_xy=True)
        self._inverse = Transformer.from_crs(local, wgs84, always_xy=True)

    def to_local(
        self, lat_deg: Sequence[float] | np.ndarray, lon_deg: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(east, north) metres of latitudes / longitudes (degrees)."""
        east, north = self._forward.transform(
            np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float)
        )
        return np.asarray(east, dtype=float), np.asarray(north, dtype=float)

    def to_geodetic(
        self, east_m: Sequence[float] | np.ndarray, north_m: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(latitude, longitude) degrees of local east / north metres."""
        lon, lat = self._inverse.transform(
            np.asarray(east_m, dtype=float), np.asarray(north_m, dtype=float)
        )
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
