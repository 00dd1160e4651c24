"""Fields read from KML, GeoJSON and QGroundControl plans, against geodesy done apart
(pyproj's geodesic on the ellipsoid, not the projection the importer uses)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from offboard.missions.fields import (
    FieldError,
    load_field,
    parse_geojson,
    parse_kml,
    parse_qgc_plan,
)
from tests.offboard.missions.fields.field_files import (
    ORIGIN,
    RECT_EN,
    ZONE_EN,
    geodesic_area_m2,
    geojson_text,
    kml_text,
    ring_lat_lon,
    write_rect_kml,
)


def test_kml_field_has_the_geodesic_area_and_its_exclusion_zone(tmp_path: Path) -> None:
    field = load_field(write_rect_kml(tmp_path))
    assert field.name == "test field"
    assert len(field.exclusions) == 1
    local = field.local()
    # the ellipsoid's area of the drawn ring, and of the rectangle it was drawn from
    assert local.area_m2 == pytest.approx(geodesic_area_m2(field.boundary), rel=1e-4)
    assert local.area_m2 == pytest.approx(100.0 * 60.0, rel=1e-3)
    assert local.exclusions[0].area == pytest.approx(100.0, rel=1e-3)


def test_local_frame_at_an_origin_puts_the_corners_where_they_were_drawn(tmp_path: Path) -> None:
    field = load_field(write_rect_kml(tmp_path))
    local = field.local(origin=ORIGIN, offset_en_m=(3.0, -2.0))
    corners = np.asarray(local.boundary.exterior.coords)[:-1]
    expected = np.array(RECT_EN) + np.array([3.0, -2.0])
    assert np.abs(corners - expected).max() < 0.05
    lat, lon = local.to_geodetic(corners[:, 0], corners[:, 1])
    drawn = np.array(field.boundary)
    assert np.abs(lat - drawn[:, 0]).max() < 1e-9
    assert np.abs(lon - drawn[:, 1]).max() < 1e-9


def test_geojson_hole_is_an_exclusion_zone() -> None:
    field = parse_geojson(geojson_text(ring_lat_lon(RECT_EN), [ring_lat_lon(ZONE_EN)]), "f.geojson")
    assert len(field.exclusions) == 1
    assert field.local().exclusions[0].area == pytest.approx(100.0, rel=1e-3)


def test_qgc_plan_inclusion_polygon_is_the_boundary_exclusions_are_zones() -> None:
    circle_centre = ring_lat_lon([(80.0, 15.0)])[0]
    plan = {
        "fileType": "Plan",
        "version": 1,
        "geoFence": {
            "version": 2,
            "polygons": [
                {
                    "inclusion": False,
                    "polygon": [list(p) for p in ring_lat_lon(ZONE_EN)],
                    "version": 1,
                },
                {
                    "inclusion": True,
                    "polygon": [list(p) for p in ring_lat_lon(RECT_EN)],
                    "version": 1,
                },
            ],
            "circles": [
                {
                    "inclusion": False,
                    "circle": {"center": list(circle_centre), "radius": 4.0},
                    "version": 1,
                }
            ],
        },
        "mission": {"items": []},
    }
    field = parse_qgc_plan(json.dumps(plan), "f.plan")
    local = field.local()
    assert local.area_m2 == pytest.approx(6000.0, rel=1e-3)
    areas = sorted(zone.area for zone in local.exclusions)
    # a 72-gon inscribed in a 4 m circle: area (n/2) r^2 sin(2 pi / n)
    assert areas[0] == pytest.approx(36 * 16.0 * np.sin(2 * np.pi / 72), rel=1e-3)
    assert areas[1] == pytest.approx(100.0, rel=1e-3)


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        (
            "bowtie.kml",
            kml_text([("boundary", ring_lat_lon([(0, 0), (50, 50), (50, 0), (0, 50)]))]),
            "self-intersection near lat 47",
        ),
        ("line.kml", kml_text([("boundary", ring_lat_lon([(0, 0), (50, 50)]))]), "not a polygon"),
        ("json.kml", '{"type": "Polygon"}', "not a KML file"),
        ("empty.kml", kml_text([]), "no polygon found"),
        (
            "outside.kml",
            kml_text(
                [
                    ("boundary", ring_lat_lon(RECT_EN)),
                    ("obstacle", ring_lat_lon([(200, 0), (210, 0), (210, 10)])),
                ]
            ),
            "exclusion zone 1 lies outside the boundary",
        ),
        (
            "field.plan",
            json.dumps({"fileType": "Plan", "geoFence": {"polygons": []}}),
            "no inclusion polygon",
        ),
        ("field.plan", "<kml/>", "not a QGroundControl plan file"),
        ("field.shp", "", "unknown field format"),
    ],
)
def test_bad_field_files_give_one_error_naming_the_problem(
    tmp_path: Path, name: str, text: str, match: str
) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(FieldError, match=match) as info:
        load_field(path)
    assert str(path) in str(info.value)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(FieldError, match="no such file"):
        load_field(tmp_path / "nowhere.kml")


def test_two_boundaries_are_refused() -> None:
    text = kml_text([("boundary", ring_lat_lon(RECT_EN)), ("field", ring_lat_lon(ZONE_EN))])
    with pytest.raises(FieldError, match="more than one boundary"):
        parse_kml(text, "two.kml")


def test_example_field_loads() -> None:
    field = load_field(Path(__file__).resolve().parents[4] / "configs/fields/example-field.kml")
    assert len(field.exclusions) == 1
    assert 2000.0 < field.local().area_m2 < 2600.0
