"""The coverage plan and the reference that flies it, against the field's geometry
(shapely's areas and distances) and the vehicle's limits."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from offboard.missions import Reference
from offboard.missions.fields import FieldError, load_field, parse_kml
from offboard.missions.fields.coverage import (
    GRAVITY_MPS2,
    CoverageReference,
    FieldMission,
    longest_edge_heading,
    plan_coverage,
)
from tests.offboard.missions.fields.field_files import (
    ORIGIN,
    kml_text,
    ring_lat_lon,
    write_rect_kml,
)

TILT = math.radians(30.0)


def _samples(ref: CoverageReference, dt: float = 0.05) -> dict[str, np.ndarray]:
    ts = np.arange(0.0, ref.duration_s + dt, dt)
    s = [ref.sample(float(t)) for t in ts]
    return {
        "t": ts,
        "p": np.array([x.position_enu_m for x in s]),
        "v": np.array([x.velocity_enu_mps for x in s]),
        "a": np.array([x.acceleration_enu_mps2 for x in s]),
        "pump": np.array([x.pump_on for x in s]),
    }


@pytest.fixture
def rect_plan(tmp_path: Path):
    field = load_field(write_rect_kml(tmp_path)).local(origin=ORIGIN)
    config = FieldMission(path=Path("rect.kml"), swath_m=5.0, headland_m=1.0)
    return plan_coverage(field, config, TILT, start_xy=(-3.0, -3.0))


def test_planned_coverage_is_the_sprayable_area_within_2_percent(rect_plan) -> None:
    sprayable = rect_plan.sprayable
    covered = rect_plan.coverage().intersection(sprayable).area
    assert covered == pytest.approx(sprayable.area, rel=0.02)
    # and the sprayable area is the boundary less headland and the grown zone
    expected = 98.0 * 58.0 - 14.0 * 14.0
    assert sprayable.area == pytest.approx(expected, rel=0.01)


def test_no_spray_line_passes_through_an_exclusion_zone(rect_plan) -> None:
    grown = rect_plan.field.keep_out(rect_plan.config.exclusion_buffer_m - 1e-6)
    split_rows = 0
    for piece in rect_plan.pieces:
        assert not LineString([piece.start, piece.end]).intersects(grown)
    rows = [p.row for p in rect_plan.pieces]
    split_rows = len(rows) - len(set(rows))
    assert split_rows >= 2  # the rows across the 14 m grown zone are cut in two


def test_lines_follow_the_longest_edge_or_the_given_heading(tmp_path: Path) -> None:
    # a long thin parallelogram whose longest edge runs at 30 deg
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    ring = [(0.0, 0.0), (120 * c, 120 * s), (120 * c - 10, 120 * s + 30), (-10.0, 30.0)]
    field = parse_kml(kml_text([("field", ring_lat_lon(ring))]), "p.kml").local(origin=ORIGIN)
    assert math.degrees(longest_edge_heading(field.boundary)) == pytest.approx(30.0, abs=0.1)
    plan = plan_coverage(field, FieldMission(path=Path("p.kml")), TILT)
    for piece in plan.pieces:
        angle = math.degrees(math.atan2(piece.direction[1], piece.direction[0])) % 180
        assert angle == pytest.approx(30.0, abs=0.1)
    given = plan_coverage(field, FieldMission(path=Path("p.kml"), heading_deg=100.0), TILT)
    for piece in given.pieces:
        angle = math.degrees(math.atan2(piece.direction[1], piece.direction[0])) % 180
        assert angle == pytest.approx(100.0, abs=0.1)


def test_reference_stays_in_the_fence_and_out_of_the_zone_within_limits(rect_plan) -> None:
    ref = CoverageReference(rect_plan, np.array([-3.0, -3.0, 0.0]), 3.0)
    assert isinstance(ref, Reference)
    out = _samples(ref)
    p, v, a, pump = out["p"], out["v"], out["a"], out["pump"]
    cfg = rect_plan.config
    zone = rect_plan.field.exclusions[0]
    horizontal = [Point(x[:2]) for x in p]
    assert all(rect_plan.fence.contains(q) for q in horizontal)
    # never over the zone, nor nearer than its buffer less the transit clearance
    assert min(zone.distance(q) for q in horizontal) > cfg.exclusion_buffer_m - 0.3
    # spraying only over the sprayable area (a sample step of slack at the line ends)
    slack = cfg.speed_mps * 0.05 + 1e-6
    assert all(
        rect_plan.sprayable.buffer(slack).contains(q)
        for q, on in zip(horizontal, pump, strict=True)
        if on
    )
    speed = np.linalg.norm(v[:, :2], axis=1)
    assert speed.max() <= cfg.speed_mps + 1e-9
    # every turn within the tilt the plan allows for turning, every speed change within
    # max_accel: the horizontal acceleration never needs more
    a_turn = GRAVITY_MPS2 * math.tan(cfg.turn_tilt_fraction * TILT)
    assert np.linalg.norm(a[:, :2], axis=1).max() <= max(a_turn, cfg.max_accel_mps2) + 1e-6
    # position continuous (no jump between segments at the sample step)
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() <= cfg.speed_mps * 0.05 + 1e-6
    # the spray time is the spray length at the spray speed (lines are crossed at speed;
    # near the zone the run-out is short and the vehicle slows while still spraying)
    assert pump.sum() * 0.05 == pytest.approx(rect_plan.spray_time_s(), rel=0.12)
    assert pump.sum() * 0.05 >= rect_plan.spray_time_s() - 0.1
    assert "u" in ref.turns and "stop" in ref.turns


def test_stop_turns_only_when_asked(tmp_path: Path) -> None:
    field = load_field(write_rect_kml(tmp_path)).local(origin=ORIGIN)
    plan = plan_coverage(field, FieldMission(path=Path("r.kml"), turns="stop"), TILT)
    ref = CoverageReference(plan, np.zeros(3), 3.0)
    assert set(ref.turns) == {"stop"}
    out = _samples(ref)
    # stopping at each line end: the speed falls to rest between every two pieces
    on = out["pump"].astype(int)
    starts = np.flatnonzero(np.diff(on) == 1)
    speeds = np.linalg.norm(out["v"][:, :2], axis=1)
    for a, b in itertools.pairwise(starts):
        # at rest in between (sampled 0.05 s apart: within 0.1 m/s of it at 1.5 m/s^2)
        assert speeds[a:b].min() < 0.1


def test_take_off_outside_the_fence_is_refused(rect_plan) -> None:
    with pytest.raises(FieldError, match="outside the fence"):
        CoverageReference(rect_plan, np.array([500.0, 0.0, 0.0]), 3.0)


def test_nothing_to_spray_is_an_error(tmp_path: Path) -> None:
    field = load_field(write_rect_kml(tmp_path)).local(origin=ORIGIN)
    with pytest.raises(FieldError, match="nothing left to spray"):
        plan_coverage(field, FieldMission(path=Path("r.kml"), headland_m=40.0), TILT)
