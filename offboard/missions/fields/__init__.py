"""Fields: a boundary and exclusion zones drawn in WGS84 (KML, GeoJSON, QGroundControl
plan), projected to local metres, and the coverage planned inside them.

Geodesy (pyproj) is used only to bring the field into local east / north metres;
the planner and everything after it work in those.
"""

from offboard.missions.fields.field import Field, FieldError, LocalField
from offboard.missions.fields.formats import load_field, parse_geojson, parse_kml, parse_qgc_plan
from offboard.missions.fields.geodesy import LocalProjection

__all__ = [
    "Field",
    "FieldError",
    "LocalField",
    "LocalProjection",
    "load_field",
    "parse_geojson",
    "parse_kml",
    "parse_qgc_plan",
]
