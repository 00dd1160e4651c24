"""A refill stop's breakpoint and the plan that resumes from it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.missions.fields import FieldError, load_field
from offboard.missions.fields.coverage import CoverageReference, FieldMission, plan_coverage
from tests.offboard.missions.fields.field_files import ORIGIN, write_rect_kml


@pytest.fixture
def plan(tmp_path: Path):
    field = load_field(write_rect_kml(tmp_path)).local(origin=ORIGIN)
    return plan_coverage(field, FieldMission(path=Path("r.kml")), math.radians(30.0), (0.0, 0.0))


def test_the_breakpoint_is_the_line_flown_and_the_vehicle_projected_on_it(plan) -> None:
    ref = CoverageReference(plan, np.array([0.0, 0.0, 0.0]), 3.0)
    times = np.arange(0.0, ref.duration_s, 0.1)
    spraying = [t for t in times if ref.sample(t).pump_on]
    t = spraying[len(spraying) // 2]
    here = ref.sample(t).position_enu_m
    line, along = ref.breakpoint(t, here + np.array([0.0, 0.3, 0.0]))  # 0.3 m off the line
    piece = plan.pieces[line]
    expected = float(np.dot(here[:2] - piece.start, piece.direction))
    assert along == pytest.approx(expected, abs=0.05)
    # in the turn after a line: that line, at its end
    after = next(s for s in times if s > t and not ref.sample(s).pump_on)
    line_after, along_after = ref.breakpoint(after + 0.5, ref.sample(after + 0.5).position_enu_m)
    assert line_after == line
    assert along_after == pytest.approx(piece.length_m, abs=1e-6)


def test_the_remaining_plan_starts_a_little_before_the_breakpoint(plan) -> None:
    k = 3
    piece = plan.pieces[k]
    rest = plan.remaining(k, 20.0)
    assert len(rest.pieces) == len(plan.pieces) - k
    first = rest.pieces[0]
    overlap = plan.config.resume_overlap_m
    assert np.allclose(first.start, piece.start + piece.direction * (20.0 - overlap))
    assert np.allclose(first.end, piece.end)
    assert rest.spray_length_m == pytest.approx(
        sum(p.length_m for p in plan.pieces[k:]) - (20.0 - overlap)
    )
    # a breakpoint at the very end of a line resumes with the next one
    assert len(plan.remaining(k, piece.length_m + overlap).pieces) == len(plan.pieces) - k - 1
    with pytest.raises(FieldError, match="nothing of the field is left"):
        plan.remaining(len(plan.pieces) - 1, 1e6)
    # and it flies: from wherever the vehicle takes off after the refill
    ref = CoverageReference(rest, np.array([0.0, 0.0, 0.0]), 3.0)
    sprayed = sum(0.05 for t in np.arange(0.0, ref.duration_s, 0.05) if ref.sample(t).pump_on)
    assert sprayed == pytest.approx(rest.spray_time_s(), rel=0.12)
