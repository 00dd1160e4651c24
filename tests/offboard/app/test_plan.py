"""The flight plan: climb, the mission relative to the start, landing."""

from __future__ import annotations

import math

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


def test_minimum_jerk_from_a_moving_start_joins_its_velocity_and_ends_at_rest():
    v0 = np.array([0.6, -0.2, 0.3])
    mj = MinimumJerk.between(np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.0, start_velocity=v0)
    p0, v_start, a0 = mj.at(0.0)
    np.testing.assert_allclose([*p0, *a0], 0.0, atol=1e-12)
    np.testing.assert_allclose(v_start, v0, atol=1e-12)
    p1, v1, a1 = mj.at(mj.duration_s - 1e-9)
    np.testing.assert_allclose(p1, [0, 0, 1.0], atol=1e-6)
    np.testing.assert_allclose([*v1, *a1], 0.0, atol=1e-6)
    h, t = 1e-5, 0.4 * mj.duration_s
    np.testing.assert_allclose(
        (mj.at(t + h)[0] - mj.at(t - h)[0]) / (2 * h), mj.at(t)[1], atol=1e-6
    )
    np.testing.assert_allclose(
        (mj.at(t + h)[1] - mj.at(t - h)[1]) / (2 * h), mj.at(t)[2], atol=1e-5
    )
    # the time is long enough to bring the start velocity to rest gently
    assert mj.duration_s >= 2.0 * float(np.linalg.norm(v0))


def airborne_plan(mission, start, velocity=(0.0, 0.0, 0.0), yaw=0.0, ground=0.0):
    return FlightPlan(
        mission,
        np.array(start),
        relative_to_start=True,
        climb_speed_mps=0.8,
        land_speed_mps=0.5,
        land=False,
        ground_z_m=ground,
        start_velocity_enu_mps=np.array(velocity),
        start_yaw_rad=yaw,
    )


def test_taken_over_in_the_air_the_reference_starts_at_the_vehicle_state():
    mission = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0]), yaw_rad=0.0)
    plan = airborne_plan(mission, [4.0, -1.0, 2.5], velocity=(0.3, 0.0, -0.1), yaw=2.8)
    first = plan.sample(0.0)
    np.testing.assert_allclose(first.position_enu_m, [4.0, -1.0, 2.5])
    np.testing.assert_allclose(first.velocity_enu_mps, [0.3, 0.0, -0.1])
    assert first.yaw_rad == pytest.approx(2.8) and first.yaw_rate_radps == pytest.approx(0.0)
    # the yaw turns the short way and arrives with the mission
    yaws = [plan.sample(t).yaw_rad for t in np.linspace(0, plan.t_mission_start_s, 100)]
    assert plan.sample(plan.t_mission_start_s).yaw_rad == pytest.approx(0.0)
    assert np.all(np.abs(np.diff(np.unwrap(yaws))) < 0.1)
    assert max(abs(plan.sample(t).yaw_rate_radps) for t in np.linspace(0, 20, 400)) <= 0.51
    np.testing.assert_allclose(plan.sample(plan.t_mission_start_s + 1).position_enu_m, [4, -1, 3])


def test_a_spray_pass_taken_over_above_its_altitude_start_climbs_never_descends(tmp_path):
    # PX4's own take-off leaves the vehicle at 2.5 m above home (local z 2.7 here: the
    # EKF origin 0.2 m below home); the pass flies at 3 m above home
    from offboard.app.mission_factory import build_plan
    from offboard.missions import SprayPassConfig
    from offboard.state import VehicleState
    from tests.offboard.mock_harness import sim_profile

    pass_config = SprayPassConfig(width_m=10.0, length_m=20.0, altitude_m=3.0, hold_s=1.0)
    profile = sim_profile(
        "px4",
        mission={"spray_pass": pass_config},
        flight={"arming": "pilot", "takeoff": "airborne", "landing": "hold"},
    )
    state = VehicleState(
        0.0, 0.0, np.array([1.0, 2.0, 2.7]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), 0
    )
    plan, _ = build_plan(profile, state, ground_z_m=0.2)
    heights = np.array([plan.sample(t).position_enu_m[2] for t in np.arange(0.0, 10.0, 0.05)])
    assert heights[0] == pytest.approx(2.7)
    assert np.all(np.diff(heights) >= -1e-9)  # up only
    assert heights[-1] == pytest.approx(3.2)  # 3 m above home
    assert plan.phase(plan.duration_s + 1.0) == "hold"


def test_a_slow_yaw_turn_does_not_let_the_engage_velocity_carry_the_reference_on():
    """Taken over climbing at 0.26 m/s with a quarter turn to make: the reference stops
    within a few centimetres (over the 6 s of the turn, it had overshot 0.3 m)."""
    mission = HoverReference(position_enu_m=np.array([0.0, 0.0, 2.5]), yaw_rad=0.0)
    plan = airborne_plan(mission, [0.0, 0.0, 2.5], velocity=(0.0, 0.0, 0.26), yaw=math.pi / 2)
    heights = [
        plan.sample(t).position_enu_m[2] for t in np.linspace(0, plan.t_mission_start_s, 300)
    ]
    assert max(abs(z - 2.5) for z in heights) < 0.1
    assert plan.sample(plan.t_mission_start_s).yaw_rad == pytest.approx(0.0)
    accels = [plan.sample(t).acceleration_enu_mps2[2] for t in np.linspace(0, 5, 500)]
    assert max(abs(a) for a in accels) <= 1.05  # JOIN_MAX_ACCEL_MPS2: a thrust change of 10 %


def test_joining_a_nearby_first_point_from_a_slow_drift_is_gentle():
    """Engaged 4 cm below the mission, drifting at 3 cm/s (ArduCopter's Loiter): the
    join took 0.12 s, a 14 m/s^2 reference and a thrust step from 0.39 to 0.9."""
    mission = HoverReference(position_enu_m=np.array([0.0, 0.0, 2.5]), yaw_rad=0.0)
    # drifting (joined with its velocity), or all but still (joined from rest), with
    # a turn to make
    for velocity, yaw in (((0.02, -0.02, 0.009), 0.0), ((0.01, 0.0, 0.01), 0.5)):
        plan = airborne_plan(mission, [0.0, 0.0, 2.464], velocity=velocity, yaw=yaw)
        accels = [
            float(np.linalg.norm(plan.sample(t).acceleration_enu_mps2))
            for t in np.linspace(0, plan.t_mission_start_s, 500)
        ]
        assert max(accels) <= 1.05, (velocity, yaw)
