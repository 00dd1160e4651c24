"""A field flight's record: the georeferenced track (GeoJSON, KML), the as-applied
map (GeoJSON cells, PNG) and its figures, and ``offboard report`` drawing them again."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, shape
from typer.testing import CliRunner

from offboard.app.mission_factory import FieldSite, build_plan, field_summary
from offboard.app.record import COLUMNS, FlightRecorder
from offboard.app.report import report_app
from offboard.profile import load_profile
from tests.offboard.app.test_field_mission import _profile, _state
from tests.offboard.missions.fields.field_files import ORIGIN, write_rect_kml


def _record(
    tmp_path: Path,
    part: slice = slice(None),
    name: str = "field-test",
    resumed_from: Path | None = None,
) -> Path:
    """A record of the rect field flown exactly as planned (``part``: of its rows)."""
    write_rect_kml(tmp_path)
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    site = FieldSite(profile)
    coverage = site.place(ORIGIN, np.zeros(3), start_xy=(-3.0, -3.0))
    plan, _ = build_plan(profile, _state(-3.0, -3.0), 0.0, coverage)
    recorder = FlightRecorder(tmp_path / "records", name, stamp="20260101-000000")
    flow_kgps = profile.tank.pump_flow_lpm / 60.0 * profile.tank.density_kg_per_l
    for t in np.arange(0.0, plan.duration_s, 0.05)[part]:
        ref = plan.sample(float(t))
        values = {c: math.nan for c in COLUMNS}
        x, y, z = ref.position_enu_m
        values.update(
            t_s=float(t), phase=plan.phase(float(t)), x_m=x, y_m=y, z_m=z,
            x_ref_m=x, y_ref_m=y, z_ref_m=z, pump_cmd=1.0 if ref.pump_on else 0.0,
            liquid_mass_rate_est_kgps=-flow_kgps if ref.pump_on else 0.0,
            period_ms=50.0, state_age_ms=1.0, tank_est_l=10.0, tank_reported_l=10.0,
        )  # fmt: skip
        recorder.row(**values)
    recorder.summary["field"] = field_summary(site, coverage)
    recorder.summary["profile_values"] = profile.model_dump(mode="json")
    recorder.summary["outcome"] = "completed"
    if resumed_from is not None:
        recorder.summary["resumed_from"] = str(resumed_from)
    return recorder.write(png=False)  # the PNGs: drawn by offboard report below


@pytest.fixture(scope="module")
def whole_flight(tmp_path_factory) -> Path:
    """The rect field flown in one tank load, exactly as planned (one record)."""
    return _record(tmp_path_factory.mktemp("whole"))


@pytest.mark.slow  # draws two report figures
def test_a_field_record_holds_the_georeferenced_track_and_the_as_applied_map(
    whole_flight,
) -> None:
    folder = whole_flight
    summary = json.loads((folder / "summary.json").read_text())
    applied = summary["as_applied"]
    assert applied["covered_vs_planned"] == pytest.approx(1.0, abs=0.02)
    assert applied["mean_l_per_ha"] == pytest.approx(applied["target_l_per_ha"], rel=0.05)
    assert 0.0 < applied["cv"] < 0.3
    assert applied["exclusion_sprayed_m2"] == 0.0
    track = json.loads((folder / "track.geojson").read_text())
    roles = {f["properties"]["role"]: f for f in track["features"]}
    assert {"track", "sprayed", "boundary", "exclusion"} <= set(roles)
    boundary = shape(roles["boundary"]["geometry"])
    sprayed = shape(roles["sprayed"]["geometry"])
    # WGS84 longitude, latitude: the sprayed lines lie inside the drawn boundary
    assert boundary.buffer(1e-7).contains(sprayed)
    assert boundary.contains(Point(ORIGIN[1] + 4e-4, ORIGIN[0] + 2.5e-4))
    assert "<LineString>" in (folder / "track.kml").read_text()
    cells = json.loads((folder / "as_applied.geojson").read_text())
    rates = [f["properties"]["l_per_ha"] for f in cells["features"]]
    # 1 m cells over a 100 m x 60 m field
    assert len(rates) == pytest.approx(6000, rel=0.05)
    assert np.median(rates) == pytest.approx(applied["target_l_per_ha"], rel=0.02)
    assert not (folder / "as_applied.png").exists()
    # offboard report draws the map over the field and prints its figures
    result = CliRunner().invoke(report_app, [str(folder)])
    assert result.exit_code == 0, result.output
    assert "as applied:" in result.output and "CV" in result.output
    assert (folder / "as_applied.png").stat().st_size > 10_000


@pytest.mark.slow  # two more records
def test_a_resumed_flights_map_holds_every_tank_load(tmp_path, whole_flight) -> None:
    whole = json.loads((whole_flight / "summary.json").read_text())["as_applied"]
    first = _record(tmp_path, slice(None, 2000), "load-1")
    second = _record(tmp_path, slice(2000, None), "load-2", resumed_from=first)
    alone = json.loads((first / "summary.json").read_text())["as_applied"]
    both = json.loads((second / "summary.json").read_text())["as_applied"]
    assert alone["covered_m2"] < 0.8 * whole["covered_m2"]
    # the two loads together: the whole flight's map (the join between them sprays
    # nothing), against the whole plan
    assert both["covered_m2"] == pytest.approx(whole["covered_m2"], rel=0.005)
    assert both["planned_m2"] == pytest.approx(whole["planned_m2"], rel=1e-6)
    assert both["applied_l"] == pytest.approx(whole["applied_l"], rel=0.01)
