"""The flight plan: climb, the mission relative to the start, landing."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.app.plan import FlightPlan, MinimumJerk
from offboard.missions import HoverReference


def test_minimum_jerk_starts_and_ends_at_rest_with_the_peak_speed_asked_for():
    mj = MinimumJerk.between(np.zeros(3), np.array([0.0, 0.0, 3.0]), speed_mps=1.0)
    p0, v0, a0 = mj.at(0.0)
    p1, v1, a1 = mj.at(mj.duration_s)
    _, v_mid, _ = mj.at(mj.duration_s / 2)
    np.testing.assert_allclose(p0, 0.0)
    np.testing.assert_allclose(p1, [0, 0, 3.0])
    np.testing.assert_allclose([*v0, *v1, *a0, *a1], 0.0, atol=1e-12)
    assert v_mid[2] == pytest.approx(1.0)
    # velocity is the derivative of position
    h = 1e-5
    t = 0.3 * mj.duration_s
    fd = (mj.at(t + h)[0] - mj.at(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(fd, mj.at(t)[1], atol=1e-6)


def test_plan_climbs_flies_the_mission_relative_to_start_and_lands():
    mission = HoverReference(position_enu_m=np.array([1.0, 0.0, 2.0]), duration_s=5.0)
    start = np.array([10.0, 20.0, 0.3])
    plan = FlightPlan(
        mission, start, relative_to_start=True, climb_speed_mps=1.0, land_speed_mps=0.5
    )
    assert plan.phase(0.0) == "climb"
    np.testing.assert_allclose(plan.sample(0.0).position_enu_m, start)
    mid = plan.t_mission_start_s + 1.0
    assert plan.phase(mid) == "mission"
    np.testing.assert_allclose(plan.sample(mid).position_enu_m, [11.0, 20.0, 2.3])
    assert plan.phase(plan.t_mission_end_s + 0.1) == "land"
    end = plan.sample(plan.t_land_end_s)
    np.testing.assert_allclose(end.position_enu_m, [11.0, 20.0, 0.3], atol=1e-9)
    assert plan.phase(plan.t_land_end_s + 0.1) == "landed"
    assert plan.sample(plan.t_land_end_s + 10).position_enu_m[2] < 0.3  # pressed down
    assert not any(plan.sample(t).pump_on for t in np.linspace(0, plan.duration_s + 5, 200))


def test_plan_taken_over_in_the_air_keeps_heights_above_the_origin():
    mission = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0]), duration_s=5.0)
    plan = FlightPlan(
        mission,
        np.array([2.0, 2.0, 2.5]),
        relative_to_start=True,
        climb_speed_mps=1.0,
        land_speed_mps=0.5,
        land=False,
        ground_z_m=0.0,
    )
    np.testing.assert_allclose(plan.sample(plan.t_mission_start_s + 1).position_enu_m, [2, 2, 3])
    assert plan.phase(plan.duration_s + 1) == "hold"
