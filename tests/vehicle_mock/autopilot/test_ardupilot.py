"""ArduCopter personality on simulated time: climb-rate vs thrust, GUID_TIMEOUT,
ANGLE_MAX, quaternion checks, sprayer, streams on request, tank battery monitor."""

from __future__ import annotations

import math

import pytest

from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import ready_ardupilot_guided
from vehicle_mock.autopilot.ardupilot import GUIDED, LAND

ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mav.MAV_CMD_DO_SET_MODE


def _set_param(h, name: str, value: float, param_type=mav.MAV_PARAM_TYPE_INT32):
    h.deliver(mav.MAVLink_param_set_message(1, 1, name.encode(), value, param_type))


def _climb_to(h, metres: float) -> None:
    assert h.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, metres) == mav.MAV_RESULT_ACCEPTED
    h.run(8.0)
    assert h.height_m == pytest.approx(metres, abs=0.3)


def test_heartbeat_identity_and_modes(ardupilot):
    hb = ardupilot.heartbeat()
    assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
    ready_ardupilot_guided(ardupilot)
    hb = ardupilot.heartbeat()
    assert hb.custom_mode == GUIDED == 4 and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert ardupilot.command(SET_MODE, 1, 20) == mav.MAV_RESULT_ACCEPTED  # GUIDED_NOGPS
    assert ardupilot.command(SET_MODE, 1, 99) == mav.MAV_RESULT_FAILED


def test_prearm_failure_is_failed_and_force_arm_works(ardupilot):
    assert ardupilot.command(ARM, 1) == mav.MAV_RESULT_FAILED
    assert ardupilot.command(ARM, 1, 21196) == mav.MAV_RESULT_ACCEPTED


@pytest.mark.slow
def test_thrust_half_holds_altitude_and_above_climbs_at_wpnav_speed(ardupilot):
    """Default GUID_OPTIONS = 0: thrust is a climb-rate demand."""
    ready_ardupilot_guided(ardupilot)
    # on the ground, 0.5 (= climb 0) does not take off
    ardupilot.run(2.0, setpoint=lambda: ardupilot.attitude(thrust=0.5))
    assert ardupilot.height_m < 0.05
    # 1.0 climbs at WPNAV_SPEED_UP (2.5 m/s) whatever the mass
    ardupilot.run(4.0, setpoint=lambda: ardupilot.attitude(thrust=1.0))
    assert ardupilot.vz_mps == pytest.approx(2.5, abs=0.15)
    # 0.75 climbs at half of it
    ardupilot.run(3.0, setpoint=lambda: ardupilot.attitude(thrust=0.75))
    assert ardupilot.vz_mps == pytest.approx(1.25, abs=0.1)
    # 0.5 holds altitude
    ardupilot.run(3.0, setpoint=lambda: ardupilot.attitude(thrust=0.5))
    height = ardupilot.height_m
    ardupilot.run(3.0, setpoint=lambda: ardupilot.attitude(thrust=0.5))
    assert ardupilot.height_m == pytest.approx(height, abs=0.2)
    assert abs(ardupilot.vz_mps) < 0.1


@pytest.mark.slow
def test_guid_options_bit3_makes_thrust_real_thrust(ardupilot):
    _set_param(ardupilot, "GUID_OPTIONS", 8)
    assert ardupilot.ap.params["GUID_OPTIONS"] == 8
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 5.0)
    hover = ardupilot.hover_fraction
    # 0.5 is no longer "hold": it is 50 % of maximum thrust, above the hover fraction
    assert hover < 0.45
    ardupilot.run(0.5, setpoint=lambda: ardupilot.attitude(thrust=0.5))  # motors spool up
    v0 = ardupilot.vz_mps
    ardupilot.run(0.5, setpoint=lambda: ardupilot.attitude(thrust=0.5))
    v1 = ardupilot.vz_mps
    accel = (v1 - v0) / 0.5
    # Newton with the airframe's quadratic vertical drag at the mean speed
    mass = ardupilot.vehicle.plant.state.total_mass_kg
    drag_n = (
        ardupilot.vehicle.plant.params.airframe.drag_coefficients_body_n_per_mps2[2]
        * (0.5 * (v0 + v1)) ** 2
    )
    expected = ((0.5 - hover) * ardupilot.ap.thrust_max_n - drag_n) / mass
    assert accel == pytest.approx(expected, rel=0.1)


@pytest.mark.slow
def test_guid_timeout_levels_and_holds_altitude(ardupilot):
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 6.0)
    pitch = math.radians(8)
    ardupilot.run(1.0, setpoint=lambda: ardupilot.attitude(pitch=pitch, thrust=0.5))
    assert ardupilot.tilt_rad == pytest.approx(pitch, abs=math.radians(1.5))
    # stream stops: the last target stays in force until GUID_TIMEOUT (3 s) ...
    ardupilot.run(2.5)
    assert ardupilot.tilt_rad == pytest.approx(pitch, abs=math.radians(1.5))
    # ... then level attitude and zero climb rate, still in GUIDED
    ardupilot.run(3.0)
    assert ardupilot.tilt_rad < math.radians(1.0)
    assert abs(ardupilot.vz_mps) < 0.15
    assert ardupilot.heartbeat().custom_mode == GUIDED


@pytest.mark.slow
def test_lean_is_clamped_to_angle_max(ardupilot):
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 8.0)
    ardupilot.run(0.8, setpoint=lambda: ardupilot.attitude(roll=math.radians(60), thrust=0.5))
    assert ardupilot.tilt_rad == pytest.approx(math.radians(30), abs=math.radians(2))


@pytest.mark.slow
def test_non_unit_quaternion_rejected_and_throttle_ignored_reinitialises(ardupilot):
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 5.0)
    accepted = ardupilot.vehicle.stats.setpoints_accepted
    ardupilot.attitude(q=[1.01, 0.0, 0.0, 0.0], thrust=0.5)
    ardupilot.attitude(q=[math.nan, 0.0, 0.0, 0.0], thrust=0.5)
    ardupilot.attitude(thrust=math.nan)
    assert ardupilot.vehicle.stats.setpoints_accepted == accepted
    assert ardupilot.ap.counters.rejected["attitude_target_bad_quaternion"] == 2
    ardupilot.attitude(thrust=0.5, type_mask=7 | 64)
    assert ardupilot.ap.counters.rejected["attitude_target_throttle_ignored"] == 1
    ardupilot.run(3.0)
    assert abs(ardupilot.height_m - 5.0) < 0.3  # back to a guided position hold


def test_streams_only_after_request(ardupilot):
    ardupilot.run(1.0)
    sent = {m.get_type() for m in ardupilot.link_endpoint.sent}
    assert sent == {"HEARTBEAT"}
    ardupilot.deliver(
        mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1)
    )
    ardupilot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_BATTERY_STATUS, 200000)
    ardupilot.link_endpoint.clear()
    ardupilot.run(1.0)
    attitudes = ardupilot.link_endpoint.of_type("ATTITUDE")
    assert 9 <= len(attitudes) <= 11
    batteries = ardupilot.link_endpoint.of_type("BATTERY_STATUS")
    # 5 Hz, two monitors each time: the propulsion pack (id 0) and the tank (id 1)
    assert 8 <= len(batteries) <= 12
    tank = [b for b in batteries if b.id == 1][-1]
    assert tank.voltages[0] == 1000  # a fuel monitor reports 1.0 V
    assert tank.current_consumed == 0 and tank.battery_remaining == 100


def test_all_data_streams_leave_out_what_arducopter_sends_only_on_request(ardupilot):
    """As ArduCopter 4.7 SITL (test_differential.py): REQUEST_DATA_STREAM ALL brings no
    EXTENDED_SYS_STATE or HOME_POSITION; SET_MESSAGE_INTERVAL does."""
    ardupilot.deliver(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1))
    ardupilot.link_endpoint.clear()
    ardupilot.run(2.0)
    sent = {m.get_type() for m in ardupilot.link_endpoint.sent}
    assert {"SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "BATTERY_STATUS"} <= sent
    assert not sent & {"EXTENDED_SYS_STATE", "HOME_POSITION"}
    for msg_id in (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mav.MAVLINK_MSG_ID_HOME_POSITION):
        result = ardupilot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 500000)
        assert result == mav.MAV_RESULT_ACCEPTED
    ardupilot.link_endpoint.clear()
    ardupilot.run(2.0)
    assert len(ardupilot.link_endpoint.of_type("EXTENDED_SYS_STATE")) >= 3
    assert len(ardupilot.link_endpoint.of_type("HOME_POSITION")) >= 3


@pytest.mark.slow
def test_sprayer_flow_follows_ground_speed(ardupilot):
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 4.0)
    assert ardupilot.command(mav.MAV_CMD_DO_SPRAYER, 1) == mav.MAV_RESULT_ACCEPTED
    ardupilot.run(2.0)
    assert ardupilot.vehicle.plant.state.pump_flow_lpm < 0.05  # hovering: below SPRAY_SPEED_MIN
    vx_north = 4.0
    velocity = mav.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, vx_north, 0, 0, 0, 0, 0, 0, 0
    )
    ardupilot.run(6.0, setpoint=lambda: ardupilot.deliver(velocity))
    speed = abs(ardupilot.vehicle.plant.state.velocity_enu_mps[1])
    assert speed == pytest.approx(vx_north, abs=0.3)
    expected_lpm = min(1.0, 0.10 * speed) * ardupilot.ap.params["SIM_PUMP_MAX"]
    assert ardupilot.vehicle.plant.state.pump_flow_lpm == pytest.approx(expected_lpm, rel=0.1)
    assert ardupilot.command(mav.MAV_CMD_DO_SPRAYER, 0) == mav.MAV_RESULT_ACCEPTED
    ardupilot.run(3.0, setpoint=lambda: ardupilot.deliver(velocity))
    assert ardupilot.vehicle.plant.state.pump_flow_lpm < 0.1


@pytest.mark.slow
def test_land_mode_lands_and_disarms(ardupilot):
    ready_ardupilot_guided(ardupilot)
    _climb_to(ardupilot, 3.0)
    assert ardupilot.command(SET_MODE, 1, LAND) == mav.MAV_RESULT_ACCEPTED
    ardupilot.run(10.0)
    assert ardupilot.height_m < 0.1 and not ardupilot.ap.armed


def test_do_set_actuator_is_unsupported_and_sprayer_needs_enable(ardupilot):
    assert ardupilot.command(mav.MAV_CMD_DO_SET_ACTUATOR, 1) == mav.MAV_RESULT_UNSUPPORTED
    _set_param(ardupilot, "SPRAY_ENABLE", 0, mav.MAV_PARAM_TYPE_INT8)
    assert ardupilot.command(mav.MAV_CMD_DO_SPRAYER, 1) == mav.MAV_RESULT_FAILED


def test_a_position_target_leaves_a_landed_vehicle_on_the_ground_until_nav_takeoff(ardupilot):
    """ArduCopter's GUIDED keeps a landed vehicle on the ground whatever the position
    target (pos_control_run: make_safe_ground_handling); MAV_CMD_NAV_TAKEOFF lifts it."""
    ready_ardupilot_guided(ardupilot)

    def three_metres_up():
        ardupilot.deliver(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000, 0, 0, -3, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )

    ardupilot.run(3.0, three_metres_up)
    assert ardupilot.height_m < 0.05
    assert (
        ardupilot.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == mav.MAV_RESULT_ACCEPTED
    )
    ardupilot.run(8.0, three_metres_up)
    assert ardupilot.height_m == pytest.approx(3.0, abs=0.4)
