"""A field mission from a profile: config, placement at the autopilot's home, the
fence the flight enforces and the checks before take-off."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from offboard.app.mission_factory import FieldSite, build_plan, check_field_plan
from offboard.configuration import ConfigError
from offboard.missions.fields.coverage import CoverageReference
from offboard.profile import load_profile
from offboard.state import VehicleState
from tests.offboard.missions.fields.field_files import ORIGIN, RECT_EN, geodetic, write_rect_kml
from tests.offboard.mock_harness import REPO

PROFILE = REPO / "configs" / "sim-px4-field.toml"


def _profile(tmp_path: Path, mission: str):
    text = PROFILE.read_text()
    head, _, rest = text.partition("[mission]")
    _, _, tail = rest.partition("[limits]")
    path = tmp_path / "p.toml"
    text = head + "[mission]\n" + mission + "\n[limits]" + tail
    path.write_text(text.replace('"gains/', f'"{REPO}/configs/gains/'))
    return path


def _state(x: float, y: float, z: float = 0.0) -> VehicleState:
    return VehicleState(
        vehicle_time_s=0.0,
        received_s=0.0,
        attitude_vehicle_time_s=0.0,
        position_enu_m=np.array([x, y, z]),
        velocity_enu_mps=np.zeros(3),
        q_body_to_enu=np.array([1.0, 0.0, 0.0, 0.0]),
        omega_body_flu_radps=np.zeros(3),
    )


def test_mission_field_names_a_file_next_to_the_profile(tmp_path: Path) -> None:
    write_rect_kml(tmp_path)
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    assert profile.mission.field is not None
    assert profile.mission.field.path == tmp_path / "rect.kml"
    assert profile.mission.field.swath_m == 5.0


@pytest.mark.parametrize(
    ("mission", "match"),
    [
        ('kind = "field"\n', "mission: .*kind = 'field' needs mission.field"),
        ('kind = "spray_pass"\nfield = "rect.kml"\n', "set kind = 'field'"),
        (
            'kind = "field"\nrelative_to_start = true\nfield = "rect.kml"\n',
            "placed by its coordinates",
        ),
        (
            'kind = "field"\n[mission.field]\npath = "rect.kml"\nswath_m = -1\n',
            "mission.field.swath_m",
        ),
    ],
)
def test_bad_field_config_names_the_field(tmp_path: Path, mission: str, match: str) -> None:
    write_rect_kml(tmp_path)
    with pytest.raises(ConfigError, match=match):
        load_profile(_profile(tmp_path, mission))


def test_a_bad_field_file_is_a_config_error_naming_it(tmp_path: Path) -> None:
    (tmp_path / "bad.kml").write_text("<kml><Document/></kml>")
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "bad.kml"\n'))
    with pytest.raises(ConfigError, match=r"mission.field.path: .*bad.kml: no polygon found"):
        FieldSite(profile)


def test_field_lands_in_the_autopilot_frame_at_its_home(tmp_path: Path) -> None:
    write_rect_kml(tmp_path)
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    site = FieldSite(profile)
    # home 30 m west and 20 m south of the field's corner, at local (5, -7)
    home = geodetic(-30.0, -20.0)
    coverage = site.place(home, np.array([5.0, -7.0, 0.0]))
    corners = np.asarray(coverage.field.boundary.exterior.coords)[:-1]
    expected = np.array(RECT_EN) + np.array([35.0, 13.0])
    assert np.abs(corners - expected).max() < 0.05
    plan, mission = build_plan(profile, _state(30.0, 10.0), 0.0, coverage)
    assert isinstance(mission, CoverageReference)
    assert plan.fence is not None
    # the mission flies at the field's height above the ground, inside the fence
    assert plan.sample(plan.t_mission_start_s + 30.0).position_enu_m[2] == pytest.approx(3.0)
    assert plan.fence.outside_m(40.0, 30.0) == 0.0
    assert plan.fence.outside_m(35.0 + 100.0 + 10.0 + 2.0, 30.0) == pytest.approx(2.0, abs=0.01)


def test_preflight_refuses_a_field_that_needs_more_liquid_than_aboard(tmp_path: Path) -> None:
    write_rect_kml(tmp_path)
    no_refill = 'kind = "field"\n[mission.field]\npath = "rect.kml"\non_empty = "continue"\n'
    profile = load_profile(_profile(tmp_path, no_refill))
    coverage = FieldSite(profile).place(ORIGIN, np.zeros(3), start_xy=(-2.0, -2.0))
    plan, _ = build_plan(profile, _state(-2.0, -2.0), 0.0, coverage)
    checks = {
        name: (ok, detail) for name, ok, detail in check_field_plan(profile, plan, coverage, 16.0)
    }
    assert checks["field fence"][0]
    # ~5400 m^2 at a 5 m swath: ~1080 m at 4 m/s and 8 L/min is ~36 L
    ok, detail = checks["field liquid"]
    assert not ok and "refill" in detail
    needed = coverage.spray_length_m / 4.0 * 8.0 / 60.0
    match = re.search(r"([\d.]+) L at", detail)
    assert match is not None
    # slower near the exclusion zone (short run-outs) it sprays a little more per metre
    assert float(match.group(1)) == pytest.approx(needed, rel=0.05)
    full = {n: ok for n, ok, _ in check_field_plan(profile, plan, coverage, 100.0)}
    assert full["field liquid"]
    # with refill stops (the default: return when the tank runs dry) it flies, in loads
    refills = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    coverage = FieldSite(refills).place(ORIGIN, np.zeros(3), start_xy=(-2.0, -2.0))
    plan, _ = build_plan(refills, _state(-2.0, -2.0), 0.0, coverage)
    checks = {n: (ok, d) for n, ok, d in check_field_plan(refills, plan, coverage, 16.0)}
    ok, detail = checks["field liquid"]
    assert ok and "about 3 tank loads" in detail


def test_preflight_refuses_a_plan_that_leaves_the_fence(tmp_path: Path) -> None:
    write_rect_kml(tmp_path)
    # a 1 m fence margin: the U-turns and run-outs at 4 m/s need more room
    text = (
        'kind = "field"\n[mission.field]\npath = "rect.kml"\nfence_margin_m = 1.0\nturns = "stop"\n'
    )
    profile = load_profile(_profile(tmp_path, text))
    coverage = FieldSite(profile).place(ORIGIN, np.zeros(3), start_xy=(1.0, 1.0))
    plan, _ = build_plan(profile, _state(1.0, 1.0), 0.0, coverage)
    checks = {name: ok for name, ok, _ in check_field_plan(profile, plan, coverage, 100.0)}
    # the run-outs are shortened at the fence (the plan keeps itself inside): the check
    # passes, and the check itself catches a plan moved out of it
    assert checks["field fence"]
    moved = build_plan(profile, _state(1.0, 1.0), 0.0, coverage)[0]
    moved.offset_enu_m = np.array([5.0, 0.0, 0.0])
    checks = {name: (ok, d) for name, ok, d in check_field_plan(profile, moved, coverage, 100.0)}
    assert not checks["field fence"][0]
    assert "leaves the field" in checks["field fence"][1]


def test_resume_flies_the_lines_a_record_left_wherever_home_is_now(tmp_path: Path) -> None:
    import json

    from offboard.app.mission_factory import resume_lines

    write_rect_kml(tmp_path)
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    site = FieldSite(profile)
    first = site.place(ORIGIN, np.zeros(3), start_xy=(0.0, 0.0))
    rest = first.remaining(4, 12.0)
    lines = []
    for piece in rest.pieces:
        lat, lon = first.field.to_geodetic(
            [piece.start[0], piece.end[0]], [piece.start[1], piece.end[1]]
        )
        lines.append([lat[0], lon[0], lat[1], lon[1], piece.row])
    record = tmp_path / "record"
    record.mkdir()
    (record / "summary.json").write_text(
        json.dumps({"breakpoint": {"remaining_lines_lat_lon_deg": lines}})
    )
    # after the refill the autopilot's home is elsewhere (another take-off point, its
    # local origin moved): the same lines on the ground
    home = geodetic(-20.0, -10.0)
    resumed = site.place(home, np.array([3.0, 4.0, 0.0]), lines_lat_lon=resume_lines(record))
    shift = np.array([20.0 + 3.0, 10.0 + 4.0])
    assert len(resumed.pieces) == len(rest.pieces)
    for a, b in zip(resumed.pieces, rest.pieces, strict=True):
        assert np.abs(a.start - (b.start + shift)).max() < 0.05
        assert np.abs(a.end - (b.end + shift)).max() < 0.05
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "summary.json").write_text("{}")
    with pytest.raises(ConfigError, match="no breakpoint"):
        resume_lines(empty)
