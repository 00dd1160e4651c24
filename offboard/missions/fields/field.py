"""A field: a boundary polygon and the exclusion zones inside it, in WGS84.

:class:`Field` holds what was drawn (latitude / longitude rings, as read from a
KML, GeoJSON or QGroundControl plan); :meth:`Field.local` projects it onto local
east / north metres around an origin (the field's own centre, or the autopilot's
home so that the field lands in the autopilot's local frame) as a
:class:`LocalField` of shapely polygons, which is all the planner sees.

Every problem raises :class:`FieldError` with one message naming what is wrong:
too few vertices, a ring that crosses itself (and where, in degrees), an
exclusion zone outside the boundary, a latitude out of range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.validation import explain_validity

from offboard.missions.fields.geodesy import LocalProjection

# (latitude, longitude) in degrees
LatLon = tuple[float, float]


class FieldError(ValueError):
    """A field that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class Field:
    """A boundary and exclusion zones, each a ring of (lat, lon) degrees (open or
    closed: a repeated first vertex is dropped)."""

    name: str
    boundary: tuple[LatLon, ...]
    exclusions: tuple[tuple[LatLon, ...], ...] = ()
    source: str = "<field>"

    def __post_init__(self) -> None:
        object.__setattr__(self, "boundary", _ring(self.boundary, "boundary", self.source))
        object.__setattr__(
            self,
            "exclusions",
            tuple(
                _ring(zone, f"exclusion zone {k + 1}", self.source)
                for k, zone in enumerate(self.exclusions)
            ),
        )
        # geometry checks in the field's own projection
        self.local()

    @property
    def centre_lat_lon(self) -> LatLon:
        lats = [p[0] for p in self.boundary]
        lons = [p[1] for p in self.boundary]
        return (min(lats) + max(lats)) / 2, (min(lons) + max(lons)) / 2

    def local(
        self,
        origin: LatLon | None = None,
        offset_en_m: tuple[float, float] = (0.0, 0.0),
    ) -> LocalField:
        """The field in east / north metres around ``origin`` (default: its centre),
        shifted by ``offset_en_m`` (the origin's position in the target frame)."""
        lat0, lon0 = self.centre_lat_lon if origin is None else origin
        projection = LocalProjection(lat0, lon0)
        dx, dy = float(offset_en_m[0]), float(offset_en_m[1])

        def polygon(ring: tuple[LatLon, ...], what: str) -> Polygon:
            east, north = projection.to_local([p[0] for p in ring], [p[1] for p in ring])
            shape = Polygon(np.column_stack([east + dx, north + dy]))
            if not shape.is_valid:
                raise FieldError(
                    f"{self.source}: {what} is not a simple polygon: "
                    f"{_explain(shape, projection, dx, dy)}"
                )
            if shape.area < 1.0:
                raise FieldError(f"{self.source}: {what} encloses {shape.area:.2f} m^2 (< 1 m^2)")
            return shape

        boundary = polygon(self.boundary, "boundary")
        zones = []
        for k, ring in enumerate(self.exclusions):
            what = f"exclusion zone {k + 1}"
            zone = polygon(ring, what)
            if not zone.intersects(boundary):
                raise FieldError(f"{self.source}: {what} lies outside the boundary")
            zones.append(zone)
        return LocalField(self.name, boundary, tuple(zones), projection, (dx, dy))


@dataclass(frozen=True)
class LocalField:
    """The field in local metres: ``boundary`` and ``exclusions`` are shapely polygons
    with x east, y north; ``projection`` and ``offset_en_m`` map them back to WGS84."""

    name: str
    boundary: Polygon
    exclusions: tuple[Polygon, ...]
    projection: LocalProjection
    offset_en_m: tuple[float, float]

    @property
    def area_m2(self) -> float:
        return float(self.boundary.area)

    def keep_out(self, buffer_m: float = 0.0) -> Polygon | MultiPolygon:
        """The exclusion zones grown by ``buffer_m`` (empty if there are none)."""
        if not self.exclusions:
            return Polygon()
        merged = shapely.union_all([zone.buffer(buffer_m) for zone in self.exclusions])
        assert isinstance(merged, Polygon | MultiPolygon)
        return merged

    def sprayable(self, headland_m: float, exclusion_buffer_m: float) -> Polygon | MultiPolygon:
        """The boundary shrunk by ``headland_m``, minus the grown exclusion zones."""
        inner = self.boundary.buffer(-headland_m, join_style="mitre")
        area = inner.difference(self.keep_out(exclusion_buffer_m))
        if area.is_empty:
            raise FieldError(
                f"field {self.name!r}: nothing left to spray inside a {headland_m:g} m "
                f"headland and {exclusion_buffer_m:g} m around the exclusion zones"
            )
        assert isinstance(area, Polygon | MultiPolygon)
        return area

    def to_geodetic(
        self, x_m: Sequence[float] | np.ndarray, y_m: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(lat, lon) degrees of local points."""
        dx, dy = self.offset_en_m
        return self.projection.to_geodetic(np.asarray(x_m) - dx, np.asarray(y_m) - dy)


def _ring(points: Sequence[Sequence[float]], what: str, source: str) -> tuple[LatLon, ...]:
    ring: list[LatLon] = []
    for k, point in enumerate(points):
        if len(point) < 2:
            raise FieldError(f"{source}: {what} vertex {k + 1} has no latitude and longitude")
        lat, lon = float(point[0]), float(point[1])
        if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
            raise FieldError(f"{source}: {what} vertex {k + 1}: latitude {lat!r} out of range")
        if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
            raise FieldError(f"{source}: {what} vertex {k + 1}: longitude {lon!r} out of range")
        if ring and (lat, lon) == ring[-1]:
            continue  # a repeated vertex
        ring.append((lat, lon))
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()
    if len(ring) < 3:
        raise FieldError(f"{source}: {what} is not a polygon ({len(ring)} distinct vertices)")
    return tuple(ring)


def _explain(shape: Polygon, projection: LocalProjection, dx: float, dy: float) -> str:
    """shapely's reason, with the point it names in degrees."""
    reason = explain_validity(shape)
    if "[" not in reason:
        return reason
    head, _, rest = reason.partition("[")
    try:
        x, y = (float(v) for v in rest.rstrip("]").split()[:2])
    except ValueError:
        return reason
    lat, lon = projection.to_geodetic([x - dx], [y - dy])
    return f"{head.strip().lower()} near lat {lat[0]:.7f}, lon {lon[0]:.7f}"
