"""Fields read from KML (Google Earth, Mission Planner), GeoJSON and QGroundControl
``.plan`` files, all WGS84.

Which polygon is the boundary:

* **KML** and **GeoJSON**: a polygon whose name (KML ``<name>``, GeoJSON property
  ``name`` or ``role``) says ``exclusion`` / ``obstacle`` / ``keep out`` is an
  exclusion zone, one that says ``boundary`` / ``field`` is the boundary; of the
  rest the largest is the boundary and the others are exclusion zones. The inner
  rings (holes) of the boundary polygon are exclusion zones too.
* **QGroundControl plan**: the geofence's one inclusion polygon (or inclusion
  circle) is the boundary; its exclusion polygons and circles are the exclusion
  zones.

A file that is not what its name says, holds no polygon, or more than one
boundary raises :class:`~offboard.missions.fields.field.FieldError` naming it.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pyproj import Geod

from offboard.missions.fields.field import Field, FieldError, LatLon

_EXCLUSION_WORDS = re.compile(r"exclu|obstacle|keep[ _-]?out|no[ _-]?spray|avoid", re.IGNORECASE)
_BOUNDARY_WORDS = re.compile(r"boundary|field|inclu|perimeter", re.IGNORECASE)
# vertices of the polygon standing for a QGroundControl fence circle
CIRCLE_VERTICES = 72
_EARTH_RADIUS_M = 6_371_008.8  # only to rank rings by size
_GEOD = Geod(ellps="WGS84")


@dataclass
class _Drawn:
    name: str
    outer: list[LatLon]
    holes: list[list[LatLon]]
    role: str | None  # "boundary", "exclusion" or None (by size)


def load_field(path: str | Path) -> Field:
    """The field in ``path`` (``.kml``, ``.geojson`` / ``.json``, ``.plan``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FieldError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FieldError(f"{path}: cannot read: {exc}") from None
    suffix = path.suffix.lower()
    if suffix == ".kml":
        return parse_kml(text, str(path))
    if suffix in (".geojson", ".json"):
        return parse_geojson(text, str(path))
    if suffix == ".plan":
        return parse_qgc_plan(text, str(path))
    raise FieldError(f"{path}: unknown field format {suffix!r} (.kml, .geojson, .json, .plan)")


# -- KML --------------------------------------------------------------------------------


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _kml_coordinates(text: str | None, source: str) -> list[LatLon]:
    points: list[LatLon] = []
    for k, token in enumerate((text or "").split()):
        parts = token.split(",")
        try:
            lon, lat = float(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            raise FieldError(
                f"{source}: coordinate {k + 1} {token!r} is not 'longitude,latitude[,altitude]'"
            ) from None
        points.append((lat, lon))
    return points


def parse_kml(text: str, source: str = "<kml>") -> Field:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise FieldError(f"{source}: not a KML file (XML: {exc})") from None
    if _local(root.tag) != "kml":
        raise FieldError(f"{source}: not a KML file (root element <{_local(root.tag)}>)")
    drawn: list[_Drawn] = []
    for placemark in root.iter():
        if _local(placemark.tag) != "Placemark":
            continue
        name = ""
        for child in placemark:
            if _local(child.tag) == "name":
                name = (child.text or "").strip()
        for polygon in placemark.iter():
            if _local(polygon.tag) != "Polygon":
                continue
            outer: list[LatLon] = []
            holes: list[list[LatLon]] = []
            for boundary in polygon:
                tag = _local(boundary.tag)
                if tag not in ("outerBoundaryIs", "innerBoundaryIs"):
                    continue
                ring = next((e for e in boundary.iter() if _local(e.tag) == "coordinates"), None)
                points = _kml_coordinates(None if ring is None else ring.text, source)
                if tag == "outerBoundaryIs":
                    outer = points
                else:
                    holes.append(points)
            drawn.append(_Drawn(name or f"polygon {len(drawn) + 1}", outer, holes, _role(name)))
    return _assemble(drawn, source, _document_name(root, source))


def _document_name(root: ET.Element, source: str) -> str:
    for element in root.iter():
        if _local(element.tag) in ("Document", "Folder"):
            for child in element:
                if _local(child.tag) == "name" and (child.text or "").strip():
                    return (child.text or "").strip()
    return Path(source).stem


# -- GeoJSON ----------------------------------------------------------------------------


def _json(text: str, source: str, what: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise FieldError(f"{source}: not a {what} file (JSON: {exc})") from None


def _geojson_ring(ring: Any, source: str) -> list[LatLon]:
    if not isinstance(ring, list):
        raise FieldError(f"{source}: a polygon ring is not a list of [longitude, latitude]")
    points: list[LatLon] = []
    for k, point in enumerate(ring):
        if not (isinstance(point, list) and len(point) >= 2):
            raise FieldError(f"{source}: position {k + 1} is not [longitude, latitude]")
        try:
            points.append((float(point[1]), float(point[0])))
        except (TypeError, ValueError):
            raise FieldError(f"{source}: position {k + 1} is not numeric") from None
    return points


def parse_geojson(text: str, source: str = "<geojson>") -> Field:
    data = _json(text, source, "GeoJSON")
    if not isinstance(data, dict) or "type" not in data:
        raise FieldError(f"{source}: not GeoJSON (no 'type')")
    features: list[tuple[dict[str, Any], dict[str, Any]]] = []
    kind = data["type"]
    if kind == "FeatureCollection":
        for feature in data.get("features") or []:
            if isinstance(feature, dict) and isinstance(feature.get("geometry"), dict):
                features.append((feature["geometry"], feature.get("properties") or {}))
    elif kind == "Feature":
        if isinstance(data.get("geometry"), dict):
            features.append((data["geometry"], data.get("properties") or {}))
    else:
        features.append((data, {}))
    drawn: list[_Drawn] = []
    for geometry, properties in features:
        label = str(properties.get("role") or properties.get("name") or "")
        gtype = geometry.get("type")
        if gtype == "Polygon":
            polygons = [geometry.get("coordinates")]
        elif gtype == "MultiPolygon":
            polygons = list(geometry.get("coordinates") or [])
        else:
            continue
        for rings in polygons:
            if not isinstance(rings, list) or not rings:
                raise FieldError(f"{source}: a Polygon without coordinates")
            outer = _geojson_ring(rings[0], source)
            holes = [_geojson_ring(r, source) for r in rings[1:]]
            drawn.append(_Drawn(label or f"polygon {len(drawn) + 1}", outer, holes, _role(label)))
    name = str(data.get("name") or Path(source).stem)
    return _assemble(drawn, source, name)


# -- QGroundControl plan ----------------------------------------------------------------


def _circle(lat: float, lon: float, radius_m: float) -> list[LatLon]:
    """A circle as a polygon of CIRCLE_VERTICES vertices (geodesics from the centre)."""
    azimuths = [360.0 * k / CIRCLE_VERTICES for k in range(CIRCLE_VERTICES)]
    lons, lats, _ = _GEOD.fwd(
        [lon] * CIRCLE_VERTICES, [lat] * CIRCLE_VERTICES, azimuths, [radius_m] * CIRCLE_VERTICES
    )
    return [(float(a), float(o)) for a, o in zip(lats, lons, strict=True)]


def parse_qgc_plan(text: str, source: str = "<plan>") -> Field:
    data = _json(text, source, "QGroundControl plan")
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise FieldError(f"{source}: not a QGroundControl plan (fileType is not 'Plan')")
    fence = data.get("geoFence")
    if not isinstance(fence, dict):
        raise FieldError(f"{source}: the plan has no geoFence")
    drawn: list[_Drawn] = []
    for k, entry in enumerate(fence.get("polygons") or []):
        if not isinstance(entry, dict) or not isinstance(entry.get("polygon"), list):
            raise FieldError(f"{source}: geoFence polygon {k + 1} has no vertex list")
        points: list[LatLon] = []
        for j, vertex in enumerate(entry["polygon"]):
            if not (isinstance(vertex, list) and len(vertex) >= 2):
                raise FieldError(
                    f"{source}: geoFence polygon {k + 1} vertex {j + 1}: not [lat, lon]"
                )
            points.append((float(vertex[0]), float(vertex[1])))
        role = "boundary" if entry.get("inclusion", True) else "exclusion"
        drawn.append(_Drawn(f"fence polygon {k + 1}", points, [], role))
    for k, entry in enumerate(fence.get("circles") or []):
        circle = entry.get("circle") if isinstance(entry, dict) else None
        try:
            lat, lon = (float(v) for v in circle["center"][:2])  # type: ignore[index]
            radius = float(circle["radius"])  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            raise FieldError(
                f"{source}: geoFence circle {k + 1} needs a center and a radius"
            ) from None
        if not (math.isfinite(radius) and radius > 0):
            raise FieldError(
                f"{source}: geoFence circle {k + 1}: radius {radius!r} is not positive"
            )
        role = "boundary" if entry.get("inclusion", True) else "exclusion"
        drawn.append(_Drawn(f"fence circle {k + 1}", _circle(lat, lon, radius), [], role))
    if not any(d.role == "boundary" for d in drawn):
        raise FieldError(f"{source}: the plan's geoFence has no inclusion polygon (the boundary)")
    return _assemble(drawn, source, Path(source).stem)


# -- which is which -----------------------------------------------------------------------


def _role(label: str) -> str | None:
    if _EXCLUSION_WORDS.search(label):
        return "exclusion"
    if _BOUNDARY_WORDS.search(label):
        return "boundary"
    return None


def _spherical_area(ring: list[LatLon]) -> float:
    """A rough area (m^2) to rank rings by size (an equirectangular shoelace)."""
    if len(ring) < 3:
        return 0.0
    lat0 = math.radians(sum(p[0] for p in ring) / len(ring))
    xs = [math.radians(p[1]) * math.cos(lat0) * _EARTH_RADIUS_M for p in ring]
    ys = [math.radians(p[0]) * _EARTH_RADIUS_M for p in ring]
    twice = sum(
        xs[i] * ys[(i + 1) % len(xs)] - xs[(i + 1) % len(xs)] * ys[i] for i in range(len(xs))
    )
    return abs(twice) / 2


def _assemble(drawn: list[_Drawn], source: str, name: str) -> Field:
    if not drawn:
        raise FieldError(f"{source}: no polygon found (a field is a boundary polygon)")
    boundaries = [d for d in drawn if d.role == "boundary"]
    if len(boundaries) > 1:
        names = ", ".join(repr(d.name) for d in boundaries)
        raise FieldError(f"{source}: more than one boundary ({names}); keep one")
    if boundaries:
        boundary = boundaries[0]
    else:
        unnamed = [d for d in drawn if d.role is None]
        if not unnamed:
            raise FieldError(f"{source}: every polygon is an exclusion zone; no boundary")
        boundary = max(unnamed, key=lambda d: _spherical_area(d.outer))
    zones = [hole for hole in boundary.holes]
    for d in drawn:
        if d is not boundary:
            zones.append(d.outer)
            zones.extend(d.holes)
    return Field(
        name=name,
        boundary=tuple(boundary.outer),
        exclusions=tuple(tuple(z) for z in zones),
        source=source,
    )
