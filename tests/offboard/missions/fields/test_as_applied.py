"""The as-applied map against the deposition physics: the dose a line lays is flow /
(speed x swath), neighbouring lines a swath apart add up flat, the liquid is
conserved, a skipped line is a gap one swath wide."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon, box

from offboard.missions.fields import load_field
from offboard.missions.fields.as_applied import (
    as_applied,
    pattern_half_width_m,
    pattern_weight,
    target_rate_l_per_ha,
)
from offboard.missions.fields.coverage import CoverageReference, FieldMission, plan_coverage
from tests.offboard.missions.fields.field_files import ORIGIN, write_rect_kml

SWATH = 5.0
FLOW_LPM = 8.0
SPEED = 4.0


@pytest.mark.parametrize("pattern", ["flat", "trapezoid", "triangle"])
def test_patterns_integrate_to_one_and_overlap_flat_a_swath_apart(pattern) -> None:
    d = np.linspace(-3 * SWATH, 3 * SWATH, 60001)
    step = d[1] - d[0]
    q = pattern_weight(pattern, SWATH, d)
    assert np.sum(q) * step == pytest.approx(1.0, rel=1e-3)
    assert np.all(q[np.abs(d) > pattern_half_width_m(pattern, SWATH) + 1e-9] == 0.0)
    centre = np.abs(d) < SWATH / 2 - 1e-6
    total = sum(pattern_weight(pattern, SWATH, d[centre] - k * SWATH) for k in range(-3, 4))
    assert np.allclose(total, 1.0 / SWATH, rtol=1e-9, atol=1e-12)


def _lines_track(ys: list[float], x0: float, x1: float, dt: float = 0.01):
    """Straight lines along x at constant speed, pump on, joined by pump-off hops."""
    xy, volume = [], []
    for k, y in enumerate(ys):
        xs = (
            np.arange(x0, x1 + 1e-9, SPEED * dt)
            if k % 2 == 0
            else np.arange(x1, x0 - 1e-9, -SPEED * dt)
        )
        if xy:
            volume.append(0.0)  # the hop to this line: pump off
        for x in xs:
            xy.append((x, y))
            volume.append(FLOW_LPM / 60.0 * dt)
        volume.pop()
    return np.array(xy), np.array(volume)


def _square_map(ys, pattern="trapezoid", field=None):
    field = field or box(0.0, 0.0, 60.0, 40.0)
    sprayable = field.buffer(-0.0)
    xy, volume = _lines_track(ys, -10.0, 70.0)
    planned = LineString([(0, 0), (1, 0)]).buffer(0.1)
    target = target_rate_l_per_ha(FLOW_LPM, SPEED, SWATH)
    return as_applied(
        field, sprayable, planned, Polygon(), xy, volume,
        swath_m=SWATH, pattern=pattern, target_l_per_ha=target, cell_m=0.5,
    ), xy, volume, target  # fmt: skip


@pytest.mark.parametrize("pattern", ["flat", "trapezoid", "triangle"])
def test_parallel_lines_lay_the_target_rate_uniformly(pattern) -> None:
    # lines a swath apart, the first half a swath in, the last half a swath out: flat
    ys = [SWATH / 2 + k * SWATH for k in range(8)]
    result, _, _, target = _square_map(ys, pattern)
    assert target == pytest.approx(FLOW_LPM / 60 / (SPEED * SWATH) * 1e4)
    # the field's inner part (the outermost pattern flanks fall outside the field)
    inner = result.dose_l_per_ha[int(2 * SWATH / 0.5) : int((40 - 2 * SWATH) / 0.5), :]
    assert np.nanmean(inner) == pytest.approx(target, rel=0.01)
    assert np.nanstd(inner) / np.nanmean(inner) < 0.02


def test_the_liquid_is_conserved() -> None:
    ys = [10.0, 15.0, 20.0, 25.0]  # well inside: every pattern flank lands in the field
    field = box(-20.0, 0.0, 80.0, 40.0)
    result, _, volume, _ = _square_map(ys, field=field)
    assert result.applied_l == pytest.approx(float(np.sum(volume)), rel=0.01)
    assert result.delivered_l == pytest.approx(float(np.sum(volume)))


def test_a_skipped_line_is_a_gap_one_swath_wide_and_a_repeated_line_an_overlap() -> None:
    all_lines = [SWATH / 2 + k * SWATH for k in range(8)]
    full, *_ = _square_map(all_lines)
    skipped, *_ = _square_map([y for k, y in enumerate(all_lines) if k != 3])
    # a missing pass: the neighbours' trapezoid flanks reach its centre line's
    # |d| < S/4 not at all and rise to half the target only at |d| = S/2: a gap one
    # swath wide over the field's 60 m
    assert full.gap_m2 == pytest.approx(0.0, abs=1.0)
    assert skipped.gap_m2 == pytest.approx(SWATH * 60.0, rel=0.05)
    assert skipped.covered_m2 == pytest.approx(full.covered_m2 - SWATH * 60.0, rel=0.02)
    doubled, *_ = _square_map([*all_lines, all_lines[3]])
    # a second pass over one line doubles its swath: above 1.5x where its pattern is
    # above half the top (|d| < S/2)
    assert doubled.overlap_m2 == pytest.approx(SWATH * 60.0, rel=0.1)


def test_flying_the_plan_covers_the_planned_area_within_2_percent(tmp_path: Path) -> None:
    field = load_field(write_rect_kml(tmp_path)).local(origin=ORIGIN)
    config = FieldMission(path=Path("rect.kml"), swath_m=SWATH, speed_mps=SPEED)
    plan = plan_coverage(field, config, math.radians(30.0), start_xy=(-3.0, -3.0))
    ref = CoverageReference(plan, np.array([-3.0, -3.0, 0.0]), 3.0)
    dt = 0.02
    samples = [ref.sample(t) for t in np.arange(0.0, ref.duration_s, dt)]
    xy = np.array([s.position_enu_m[:2] for s in samples])
    volume = np.array([FLOW_LPM / 60.0 * dt if s.pump_on else 0.0 for s in samples[:-1]])
    sprayable = plan.sprayable
    result = as_applied(
        field.boundary, sprayable, plan.coverage(), field.keep_out(0.0), xy, volume,
        swath_m=SWATH, pattern="trapezoid",
        target_l_per_ha=target_rate_l_per_ha(FLOW_LPM, SPEED, SWATH),
    )  # fmt: skip
    assert result.planned_m2 == pytest.approx(sprayable.area, rel=0.02)
    assert result.covered_m2 == pytest.approx(result.planned_m2, rel=0.02)
    assert result.exclusion_sprayed_m2 == 0.0
    # away from the exclusion zone the plan lays the target rate uniformly
    grid = result.grid
    far = result.sprayable_mask & ~grid.inside(field.keep_out(10.0))
    dose = result.dose_l_per_ha[far]
    assert np.mean(dose) == pytest.approx(result.target_l_per_ha, rel=0.01)
    assert np.std(dose) / np.mean(dose) < 0.03
    # beside it the lines end with a short run-out (the vehicle slows while spraying:
    # overdose) and the rows whose swath would reach it are cut (strips left): the
    # whole field's CV is above the ideal, below 30 %
    assert 0.03 < result.cv < 0.30
    assert result.overlap_m2 > 0.0
