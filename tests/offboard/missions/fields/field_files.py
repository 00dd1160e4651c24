"""Fields written by the tests: corners placed with pyproj's geodesic (not the
projection under test), so areas and distances are known independently."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from pyproj import Geod

ORIGIN = (47.397742, 8.545594)
GEOD = Geod(ellps="WGS84")


def geodetic(
    east_m: float, north_m: float, origin: tuple[float, float] = ORIGIN
) -> tuple[float, float]:
    """(lat, lon) of a point east / north of ``origin`` along geodesics (north, then east)."""
    lon, lat, _ = GEOD.fwd(origin[1], origin[0], 0.0, north_m)
    lon, lat, _ = GEOD.fwd(lon, lat, 90.0, east_m)
    return lat, lon


def ring_lat_lon(points_en: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    return [geodetic(e, n) for e, n in points_en]


def geodesic_area_m2(ring: Sequence[tuple[float, float]]) -> float:
    area, _ = GEOD.polygon_area_perimeter([p[1] for p in ring], [p[0] for p in ring])
    return abs(area)


def kml_text(polygons: Sequence[tuple[str, Sequence[tuple[float, float]]]]) -> str:
    marks = []
    for name, ring in polygons:
        closed = [*ring, ring[0]]
        coordinates = " ".join(f"{lon:.9f},{lat:.9f},0" for lat, lon in closed)
        marks.append(
            f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing>"
            f"<coordinates>{coordinates}</coordinates></LinearRing></outerBoundaryIs>"
            "</Polygon></Placemark>"
        )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>'
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>test field</name>'
        + "".join(marks)
        + "</Document></kml>"
    )


# a 100 m x 60 m rectangle with a 10 m x 10 m exclusion zone off its centre
RECT_EN = [(0.0, 0.0), (100.0, 0.0), (100.0, 60.0), (0.0, 60.0)]
ZONE_EN = [(40.0, 25.0), (50.0, 25.0), (50.0, 35.0), (40.0, 35.0)]


def write_rect_kml(folder: Path) -> Path:
    path = folder / "rect.kml"
    path.write_text(
        kml_text([("boundary", ring_lat_lon(RECT_EN)), ("exclusion zone", ring_lat_lon(ZONE_EN))])
    )
    return path


def geojson_text(
    outer: Sequence[tuple[float, float]], holes: Sequence[Sequence[tuple[float, float]]]
) -> str:
    rings = [[[lon, lat] for lat, lon in [*r, r[0]]] for r in [outer, *holes]]
    return json.dumps(
        {
            "type": "FeatureCollection",
            "features": [
                {
                    "type": "Feature",
                    "properties": {"name": "field"},
                    "geometry": {"type": "Polygon", "coordinates": rings},
                }
            ],
        }
    )
