"""The horizontal fence a field gives: its boundary grown by a margin (pure)."""

from __future__ import annotations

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
