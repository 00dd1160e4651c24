"""The horizontal fence a field gives: its boundary grown by a margin (pure)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import shapely
from shapely.geometry import Point, Polygon


class PolygonFence:
    """Inside or how far outside a polygon (local metres) a point is."""

    def __init__(self, polygon: Polygon, name: str = "field fence") -> None:
        if polygon.is_empty or not polygon.is_valid:
            raise ValueError(f"{name}: not a valid polygon")
        self.polygon = polygon
        self.name = name
        shapely.prepare(polygon)

    def outside_m(self, x_m: float, y_m: float) -> float:
        """0 inside (or on) the fence, else the distance to it."""
        if shapely.intersects_xy(self.polygon, x_m, y_m):
            return 0.0
        return float(self.polygon.exterior.distance(Point(x_m, y_m)))


# MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (the fence mission items)
FENCE_VERTEX_INCLUSION = 5001
FENCE_VERTEX_EXCLUSION = 5002
# PX4 takes polygons of at least 3 vertices; ArduCopter at most 255 in all
MAX_FENCE_VERTICES = 255


@dataclass(frozen=True)
class FenceVertex:
    """One fence mission item: a vertex of an inclusion or exclusion polygon (param1 is
    the polygon's vertex count)."""

    command: int
    vertex_count: int
    lat_deg: float
    lon_deg: float


def fence_vertices(
    inclusion: Sequence[tuple[float, float]],
    exclusions: Sequence[Sequence[tuple[float, float]]] = (),
) -> list[FenceVertex]:
    """The fence items of one inclusion polygon and exclusion polygons, rings of
    (lat, lon) degrees, open (no repeated first vertex)."""
    items: list[FenceVertex] = []
    for command, rings in (
        (FENCE_VERTEX_INCLUSION, [inclusion]),
        (FENCE_VERTEX_EXCLUSION, list(exclusions)),
    ):
        for ring in rings:
            if len(ring) < 3:
                raise ValueError(f"a fence polygon needs 3 vertices, got {len(ring)}")
            items.extend(FenceVertex(command, len(ring), lat, lon) for lat, lon in ring)
    if len(items) > MAX_FENCE_VERTICES:
        raise ValueError(
            f"the fence has {len(items)} vertices; autopilots take at most {MAX_FENCE_VERTICES}"
        )
    return items


def polygon_ring(polygon: Polygon) -> list[tuple[float, float]]:
    """A polygon's exterior as an open ring of (x, y)."""
    coords = list(polygon.exterior.coords)[:-1]
    return [(float(x), float(y)) for x, y in coords]
