"""Telemetry decoding at the MAVLink boundary: NED/FRD in, ENU/FLU out, bad data dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.frames import (
    euler_from_quat,
    quat_from_euler,
)
from offboard.mavlink import MAVLink_fuel_status_message, mavlink_dialect

mav = mavlink_dialect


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


def test_rc_channels_give_each_reported_channel_and_none_for_the_rest():
    decoder = TelemetryDecoder()
    assert decoder.rc_channel_pwm(7) is None  # nothing heard yet
    pwm = [1500] * 18
    pwm[6], pwm[7] = 1900, 65535  # channel 8: the receiver does not have it
    msg = mav.MAVLink_rc_channels_message(2000, 8, *pwm, 255)
    assert decoder.handle(msg, received_s=4.0) == "rc"
    assert decoder.rc_channel_pwm(7) == 1900
    assert decoder.rc_channel_pwm(8) is None
    assert decoder.rc_channel_pwm(9) is None  # beyond chancount
    assert decoder.rc_stamp.received_s == 4.0 and decoder.rc_stamp.vehicle_time_s == 2.0
