"""Pure parts of the offboard process: frames at the boundary, the flight plan,
the control step and its final guard, the profile, the MQTT payload."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.app.plan import FlightPlan, MinimumJerk
from offboard.app.step import (
    ControlFault,
    ControlStep,
    StepLimits,
    check_setpoint,
    slew_limit,
)
from offboard.app.timing import LoopStats
from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.configuration import ConfigError
from offboard.estimation import (
    GRAVITY_MPS2,
    HoverThrustConfig,
    HoverThrustEstimator,
    TankEstimatorConfig,
    TankMassEstimator,
)
from offboard.frames import (
    euler_from_quat,
    quat_enu_flu_to_ned_frd,
    quat_from_euler,
    quat_to_rotation_matrix,
)
from offboard.mavlink import MAVLink_fuel_status_message, mavlink_dialect
from offboard.missions import HoverReference
from offboard.profile import Profile, load_profile
from offboard.tank import PayloadError, format_tank_payload, parse_tank_payload

mav = mavlink_dialect
REPO = Path(__file__).resolve().parents[2]


# --- telemetry at the MAVLink boundary ----------------------------------------------------


def test_local_position_ned_becomes_enu():
    decoder = TelemetryDecoder()
    msg = mav.MAVLink_local_position_ned_message(1500, 1.0, 2.0, -3.0, 0.5, -0.25, -1.0)
    assert decoder.handle(msg, received_s=10.0) == "position"
    q = mav.MAVLink_attitude_quaternion_message(1500, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    decoder.handle(q, 10.0)
    state = decoder.state()
    # north 1, east 2, down -3  ->  east 2, north 1, up 3
    np.testing.assert_allclose(state.position_enu_m, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(state.velocity_enu_mps, [-0.25, 0.5, 1.0])
    assert state.vehicle_time_s == 1.5


def test_attitude_quaternion_facing_east_is_zero_enu_yaw_and_nose_down_is_positive_pitch():
    decoder = TelemetryDecoder()
    # NED/FRD: yaw 90 deg (east), pitch -10 deg (nose down in FRD)
    q_ned = quat_from_euler(0.0, math.radians(-10.0), math.pi / 2)
    msg = mav.MAVLink_attitude_quaternion_message(10, *q_ned, 0.0, 0.0, 0.1)
    decoder.handle(msg, 0.0)
    decoder.handle(mav.MAVLink_local_position_ned_message(10, 0, 0, 0, 0, 0, 0), 0.0)
    roll, pitch, yaw = euler_from_quat(decoder.state().q_body_to_enu)
    assert yaw == pytest.approx(0.0, abs=1e-9)
    assert pitch == pytest.approx(math.radians(10.0))
    assert roll == pytest.approx(0.0, abs=1e-9)
    # yaw rate about FRD z (down) is the opposite sign about FLU z (up)
    assert decoder.state().omega_body_flu_radps[2] == pytest.approx(-0.1)


def test_implausible_and_nonfinite_telemetry_is_dropped():
    decoder = TelemetryDecoder(max_speed_mps=20.0)
    assert (
        decoder.handle(mav.MAVLink_local_position_ned_message(1, math.nan, 0, 0, 0, 0, 0), 0)
        is None
    )
    assert decoder.handle(mav.MAVLink_local_position_ned_message(2, 0, 0, 0, 50, 0, 0), 0) is None
    bad_q = mav.MAVLink_attitude_quaternion_message(3, 0.5, 0.0, 0.0, 0.0, 0, 0, 0)
    assert decoder.handle(bad_q, 0) is None
    assert not decoder.has_state
    assert sum(decoder.rejected.values()) == 3


def test_tank_readings_from_fuel_status_and_battery_monitor():
    decoder = TelemetryDecoder(tank_capacity_l=16.0, fuel_status_id=0, battery_id=1)
    fuel = MAVLink_fuel_status_message(0, 16000.0, 4000.0, 12000.0, 75, 100.0, math.nan, 1)
    assert decoder.handle(fuel, 1.0) == "tank"
    assert decoder.tank.liquid_volume_l == pytest.approx(12.0)
    battery = mav.MAVLink_battery_status_message(
        1, 0, 0, 32767, [1000] + [65535] * 9, -1, 5500, -1, -1
    )
    assert decoder.handle(battery, 2.0) == "tank"
    assert decoder.tank.liquid_volume_l == pytest.approx(10.5)
    other_battery = mav.MAVLink_battery_status_message(
        0, 0, 0, 32767, [48000] + [65535] * 9, 1000, 1234, -1, 80
    )
    assert decoder.handle(other_battery, 3.0) is None  # the propulsion battery


# --- flight plan -----------------------------------------------------------------------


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


# --- control step and the final guard --------------------------------------------------


class HoverPd:
    """A plain PD force law standing in for the controller library."""

    def reset(self) -> None:
        pass

    def step(self, inp):
        return self.update(
            inp.dt_s, inp.xi, inp.xi_ref, inp.accel_ref, inp.mass_kg, inp.mass_rate_kgps
        )

    def update(self, dt_s, xi, xi_ref, accel_ref, mass_kg, mass_rate_kgps, inertia_diag_kgm2=None):
        e = xi_ref - xi
        acc = 2.0 * e[0::2] + 3.0 * e[1::2] + accel_ref + np.array([0, 0, GRAVITY_MPS2])
        return mass_kg * acc


class Broken(HoverPd):
    def update(self, *args, **kwargs):
        return np.array([np.nan, 0.0, 300.0])


def make_step(controller=None, k_n=900.0, max_tilt_deg=30.0):
    return ControlStep(
        controller or HoverPd(),
        HoverThrustEstimator(HoverThrustConfig(max_thrust_n=k_n)),
        StepLimits(math.radians(max_tilt_deg), 0.05, 0.9, math.radians(200.0)),
    )


def state_at(position, velocity=(0, 0, 0), yaw=0.0):
    from offboard.autopilot.telemetry import VehicleState

    return VehicleState(
        0.0,
        0.0,
        np.array(position, float),
        np.array(velocity, float),
        quat_from_euler(0, 0, yaw),
        np.zeros(3),
        0.0,
    )


def mass_of(total_kg):
    est = TankMassEstimator(TankEstimatorConfig(capacity_l=16, dry_mass_kg=total_kg - 16.0))
    return est.estimate


def test_hover_equilibrium_gives_weight_over_thrust_scale_and_level_attitude():
    step = make_step()
    ref = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0]), yaw_rad=0.7).sample(0)
    command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    assert command.thrust_norm == pytest.approx(34.0 * GRAVITY_MPS2 / 900.0)
    roll, pitch, yaw = euler_from_quat(command.q_body_to_enu)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(0.7)


def test_position_error_tilts_towards_the_reference():
    step = make_step()
    ref = HoverReference(position_enu_m=np.array([1.0, 0.0, 3.0])).sample(0)
    command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    body_z = quat_to_rotation_matrix(command.q_body_to_enu)[:, 2]
    assert body_z[0] > 0.05  # thrust tilts east, where the reference is
    assert euler_from_quat(command.q_body_to_enu)[1] > 0  # positive pitch = nose down


def test_tilt_and_thrust_limits_hold_for_huge_errors():
    step = make_step(max_tilt_deg=20.0)
    ref = HoverReference(position_enu_m=np.array([500.0, -300.0, 100.0])).sample(0)
    for _ in range(50):
        command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    tilt = math.acos(quat_to_rotation_matrix(command.q_body_to_enu)[2, 2])
    assert tilt <= math.radians(20.0) + 1e-9
    assert command.thrust_norm <= 0.9
    q_ned = quat_enu_flu_to_ned_frd(command.q_body_to_enu)
    assert check_setpoint(q_ned, command.thrust_norm, math.radians(20.0), 0.9) is None


def test_attitude_slew_is_limited_per_tick():
    q0 = quat_from_euler(0, 0, 0)
    q1 = quat_from_euler(0, math.radians(30), 0)
    q, limited = slew_limit(q0, q1, math.radians(2.0))
    assert limited
    assert euler_from_quat(q)[1] == pytest.approx(math.radians(2.0))
    q, limited = slew_limit(q0, q1, math.radians(40.0))
    assert not limited


def test_non_finite_control_is_a_control_fault():
    step = make_step(Broken())
    ref = HoverReference().sample(0)
    with pytest.raises(ControlFault):
        step.compute(0.01, state_at([0, 0, 2.0]), ref, mass_of(34.0))


@pytest.mark.parametrize(
    ("q", "thrust", "why"),
    [
        ([math.nan, 0, 0, 0], 0.5, "non-finite"),
        ([0.9, 0, 0, 0], 0.5, "unit"),
        ([1, 0, 0, 0], math.nan, "non-finite thrust"),
        ([1, 0, 0, 0], 0.95, "outside"),
        (list(quat_from_euler(math.radians(40), 0, 0)), 0.5, "tilt"),
    ],
)
def test_final_guard_names_what_is_wrong(q, thrust, why):
    problem = check_setpoint(np.array(q, float), thrust, math.radians(30.0), 0.9)
    assert problem is not None and why in problem


# --- timing ----------------------------------------------------------------------------


def test_loop_stats_percentiles_and_overruns():
    stats = LoopStats(0.01)
    for i in range(100):
        stats.record(0.010 if i != 50 else 0.030, 0.002, 0.0001)
    s = stats.summary()
    assert s["period_ms_p50"] == pytest.approx(10.0)
    assert s["overruns"] == 1
    assert s["period_ms_max"] == pytest.approx(30.0)


# --- profiles ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["sim-px4", "sim-ardupilot", "field-px4", "field-ardupilot"])
def test_bundled_profiles_load(name):
    profile = load_profile(REPO / "configs" / name)
    assert profile.name == name
    if name.startswith("field"):
        assert profile.connection.signing.enabled
        assert profile.flight.arming == "pilot"
        assert profile.limits.max_tilt_deg <= 25.0


def test_profile_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n[limits]\nmax_tilt_deg = 80\n")
    with pytest.raises(ConfigError, match=r"limits\.max_tilt_deg"):
        load_profile(bad)
    bad.write_text('[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n[tank]\nsource = "mqtt"\n')
    with pytest.raises(ConfigError, match=r"tank.*mqtt"):
        load_profile(bad)
    bad.write_text("[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 100\n")
    with pytest.raises(ConfigError, match="vehicle"):
        load_profile(bad)
    bad.write_text('[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\ncolour = "red"\n')
    with pytest.raises(ConfigError, match=r"vehicle\.colour: unknown key"):
        load_profile(bad)


def test_profile_defaults_are_safe():
    profile = Profile.model_validate({"vehicle": {"dry_mass_kg": 18, "max_thrust_n": 900}})
    assert profile.failsafe.setpoint_watchdog_s < 1.0  # inside PX4's COM_OF_LOSS_T default
    assert profile.autopilot.guid_options_policy == "refuse"
    assert profile.autopilot.offboard_prestream_s > 1.0


# --- MQTT payload ----------------------------------------------------------------------


def test_tank_payload_round_trip_and_errors():
    reading = parse_tank_payload(format_tank_payload(8.2, 1712.5))
    assert (reading.liquid_volume_l, reading.sensor_time_s) == (8.2, 1712.5)
    assert parse_tank_payload(b'{"liquid_volume_l": 3, "extra": "x"}').sensor_time_s is None
    for raw in (
        b"nope",
        b"[1, 2]",
        b'{"t": 1}',
        b'{"liquid_volume_l": "full"}',
        b'{"liquid_volume_l": true}',
    ):
        with pytest.raises(PayloadError):
            parse_tank_payload(raw)
