"""Sensor models against physics: what an IMU, magnetometer, barometer and GPS on the
plant must read."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.frames import quat_from_euler
from vehicle_mock.firmware.airframe import FirmwareAirframe, rotor_speed_from_output
from vehicle_mock.firmware.sensors import (
    GEAR_DECELERATION_MPS2,
    GRAVITY_MPS2,
    Home,
    NoiseFigures,
    SensorSuite,
    isa_pressure_hpa,
)
from vehicle_mock.plant import load_vehicle

REPO = Path(__file__).resolve().parents[3]

QUIET = NoiseFigures(
    gyro_noise_radps=0.0,
    gyro_bias_radps=0.0,
    accel_noise_mps2=0.0,
    accel_bias_mps2=0.0,
    mag_noise_gauss=0.0,
    baro_noise_m=0.0,
    gps_horizontal_noise_m=0.0,
    gps_vertical_noise_m=0.0,
    gps_wander_m=0.0,
    gps_velocity_noise_mps=0.0,
)


@pytest.fixture
def airframe():
    return FirmwareAirframe(load_vehicle(REPO / "configs/vehicles/sprayer-30kg.toml"), noise=QUIET)


def test_at_rest_on_the_ground_the_accelerometer_reads_one_g_up(airframe):
    imu = airframe.sensors.imu(airframe.plant.state)
    # FRD: the specific force of a vehicle held against gravity points up, -z
    np.testing.assert_allclose(imu.accel_frd_mps2, [0.0, 0.0, -GRAVITY_MPS2], atol=1e-9)
    np.testing.assert_allclose(imu.gyro_frd_radps, 0.0, atol=1e-12)


def test_climbing_the_accelerometer_adds_the_climb_acceleration(airframe):
    airframe.set_motor_outputs(np.full(4, 0.6))
    airframe.step(1.0)
    state = airframe.plant.state
    assert state.position_enu_m[2] > 0.2
    imu = airframe.sensors.imu(state)
    expected_up = state.acceleration_enu_mps2[2] + GRAVITY_MPS2
    assert imu.accel_frd_mps2[2] == pytest.approx(-expected_up, rel=1e-3)
    # and the climb acceleration is what the velocity shows
    v0 = state.velocity_enu_mps[2]
    airframe.step(0.01)
    rate = (airframe.plant.state.velocity_enu_mps[2] - v0) / 0.01
    assert rate == pytest.approx(state.acceleration_enu_mps2[2], rel=0.05)


def test_a_tilted_vehicle_feels_gravity_in_its_body_axes(airframe):
    roll = math.radians(20.0)
    airframe.plant.reset(position_enu_m=(0, 0, 10), q_body_to_enu=quat_from_euler(roll, 0, 0))
    suite = SensorSuite(noise=QUIET)
    # free fall (motors stopped, drag negligible at rest): no specific force at all
    airframe.step(0.002)
    free = suite.imu(airframe.plant.state).accel_frd_mps2
    assert np.linalg.norm(free) < 0.05
    # hovering thrust along the tilted body z: the reading stays on body -z, not on world up
    airframe.plant.reset(position_enu_m=(0, 0, 10), q_body_to_enu=quat_from_euler(roll, 0, 0))
    airframe.set_motor_outputs(np.full(4, airframe.hover_output))
    airframe.plant.reset(
        position_enu_m=(0, 0, 10),
        q_body_to_enu=quat_from_euler(roll, 0, 0),
        rotor_speed_radps=np.full(4, airframe.plant.hover_rotor_speed_radps()),
    )
    airframe.step(0.002)
    reading = suite.imu(airframe.plant.state).accel_frd_mps2
    assert abs(reading[1]) < 0.3  # no sideways specific force in the body frame
    assert reading[2] == pytest.approx(-GRAVITY_MPS2, rel=0.05)


def test_magnetometer_points_north_and_down_when_level_facing_north(airframe):
    home = Home()
    suite = SensorSuite(home, QUIET)
    airframe.plant.reset(q_body_to_enu=quat_from_euler(0.0, 0.0, math.pi / 2))  # nose north
    field = suite.mag_frd_gauss(airframe.plant.state)
    assert np.linalg.norm(field) == pytest.approx(home.mag_strength_gauss, rel=1e-9)
    inclination = math.degrees(math.atan2(field[2], math.hypot(field[0], field[1])))
    assert inclination == pytest.approx(home.mag_inclination_deg, abs=1e-6)
    declination = math.degrees(math.atan2(field[1], field[0]))
    assert declination == pytest.approx(home.mag_declination_deg, abs=1e-6)


def test_barometer_follows_the_standard_atmosphere(airframe):
    suite = SensorSuite(noise=QUIET)
    pressure, altitude, _ = suite.baro(airframe.plant.state)
    assert altitude == pytest.approx(Home().alt_amsl_m)
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    # ~0.12 hPa per metre near the ground
    airframe.plant.reset(position_enu_m=(0, 0, 10))
    higher, _, _ = suite.baro(airframe.plant.state)
    assert (pressure - higher) / 10.0 == pytest.approx(0.115, rel=0.1)


def test_gps_reports_a_fix_after_its_delay_at_the_right_place(airframe):
    noise = NoiseFigures(**{**QUIET.__dict__, "gps_delay_s": 0.1})
    suite = SensorSuite(noise=noise)
    airframe.plant.reset(position_enu_m=(100.0, 200.0, 5.0))
    assert suite.gps(airframe.plant.state) is None  # not yet: still in flight to the receiver
    airframe.plant.reset(position_enu_m=(100.0, 200.0, 5.0), t_s=0.1)
    fix = suite.gps(airframe.plant.state)
    assert fix is not None
    home = Home()
    north_m = math.radians(fix.lat_deg - home.lat_deg) * 6_378_137.0
    east_m = (
        math.radians(fix.lon_deg - home.lon_deg)
        * 6_378_137.0
        * math.cos(math.radians(home.lat_deg))
    )
    assert (east_m, north_m) == pytest.approx((100.0, 200.0), abs=1e-3)
    assert fix.alt_amsl_m == pytest.approx(home.alt_amsl_m + 5.0)


def test_gps_noise_is_bounded_and_seeded():
    figures = NoiseFigures()
    a, b = SensorSuite(noise=figures, seed=3), SensorSuite(noise=figures, seed=3)

    class _State:
        position_enu_m = np.zeros(3)
        velocity_enu_mps = np.zeros(3)
        t_s = 0.0

    errors = []
    for k in range(600):
        _State.t_s = k * 0.1
        fa, fb = a.gps(_State), b.gps(_State)
        if fa is not None:
            assert (fa.lat_deg, fa.alt_amsl_m) == (fb.lat_deg, fb.alt_amsl_m)
            errors.append(fa.alt_amsl_m - Home().alt_amsl_m)
    assert 0.02 < float(np.std(errors)) < 1.5


def test_thrust_is_linear_in_the_motor_output():
    w = rotor_speed_from_output(np.array([0.0, 0.25, 0.5, 1.0]), 60.0, 600.0)
    assert w[0] == 0.0 and w[3] == pytest.approx(600.0)
    thrust = w[1:] ** 2
    # thrust (~ w^2) rises by the same amount per unit of output: linear from idle to full
    np.testing.assert_allclose(np.diff(np.array([60.0**2, *thrust])) / [0.25, 0.25, 0.5], 356400.0)


def test_hover_output_carries_the_full_tank(airframe):
    hover = airframe.hover_output
    airframe.set_motor_outputs(np.full(4, hover))
    wrench = airframe.plant.mixer.wrench(rotor_speed_from_output(np.full(4, hover), 60.0, 600.0))
    assert wrench[0] == pytest.approx(34.0 * GRAVITY_MPS2, rel=1e-6)
    assert 0.3 < hover < 0.4  # MPC_THR_HOVER / MOT_THST_HOVER 0.36 in configs/firmware


def test_a_touchdown_shows_in_the_accelerometer_as_the_jolt_that_stops_the_descent(airframe):
    """The plant stops a falling vehicle within one step; the IMU's mean acceleration over
    its sample interval must carry that stop, or an estimator keeps descending."""
    suite = SensorSuite(noise=QUIET)
    airframe.plant.reset(position_enu_m=(0, 0, 0.2))
    up_total = 0.0
    period = 0.004
    suite.imu(airframe.plant.state)
    peak = 0.0
    for _ in range(100):
        airframe.step(period)
        reading = suite.imu(airframe.plant.state)
        # body FRD z is down: the specific force upwards is -z
        up_total += (-reading.accel_frd_mps2[2] - GRAVITY_MPS2) * period
        peak = max(peak, float(np.linalg.norm(reading.accel_frd_mps2)))
    assert airframe.plant.state.on_ground
    # integrated over the fall and the stop: the velocity change is zero, as it is
    assert abs(up_total) < 0.02
    # ~2 m/s stopped within the gear's stroke, not as one 50 g sample an IMU clips
    assert peak <= GEAR_DECELERATION_MPS2 + GRAVITY_MPS2 + 0.5
    assert peak > 2.0 * GRAVITY_MPS2
