"""Flat-earth geodesy at home: ENU metres <-> latitude / longitude / altitude AMSL.

The mock flies fields of a few hundred metres, over which a plane tangent at
home errs far less than GPS noise.
"""

from __future__ import annotations

import math

import numpy as np

from vehicle_mock.profile import HomeSettings

EARTH_RADIUS_M = 6378137.0


def geodetic(
    home: HomeSettings, origin_enu_m: np.ndarray, position_enu_m: np.ndarray
) -> tuple[int, int, int]:
    """(lat 1e7 deg, lon 1e7 deg, alt mm AMSL) of an ENU position; ``origin_enu_m`` is home."""
    offset = position_enu_m - origin_enu_m
    lat = home.latitude_deg + math.degrees(offset[1] / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(
        offset[0] / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg)))
    )
    alt = home.altitude_amsl_m + offset[2]
    return round(lat * 1e7), round(lon * 1e7), round(alt * 1000)


def local_from_geodetic(
    home: HomeSettings, origin_enu_m: np.ndarray, latitude_deg: float, longitude_deg: float
) -> np.ndarray:
    """East/north (m) of a lat/lon, in the frame whose ``origin_enu_m`` is home."""
    north = math.radians(latitude_deg - home.latitude_deg) * EARTH_RADIUS_M
    east = (
        math.radians(longitude_deg - home.longitude_deg)
        * EARTH_RADIUS_M
        * math.cos(math.radians(home.latitude_deg))
    )
    east_north: np.ndarray = origin_enu_m[:2] + np.array([east, north])
    return east_north
