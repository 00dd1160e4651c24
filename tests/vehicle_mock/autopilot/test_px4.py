"""PX4 personality on simulated time: arming, modes, thrust semantics, failsafes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import ready_px4_offboard
from vehicle_mock.autopilot.px4 import HOLD, LAND, OFFBOARD, POSCTL, RTL

ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mav.MAV_CMD_DO_SET_MODE


def test_heartbeat_identity_and_boot_mode(px4):
    hb = px4.heartbeat()
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == 0x03040000  # AUTO.LOITER: main 4 in bits 16-23, sub 3 above
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_prearm_delay_then_arm_and_force_arm(px4):
    assert px4.command(ARM, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    status = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_SYS_STATUS)[0]
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    # the force-arm magic bypasses the pre-arm checks
    assert px4.command(ARM, 1, 21196) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(ARM, 0) == mav.MAV_RESULT_ACCEPTED
    px4.run(1.2)
    status = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_SYS_STATUS)[0]
    assert status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert px4.command(ARM, 1) == mav.MAV_RESULT_ACCEPTED
    # an immediate HEARTBEAT follows the arming
    beats = px4.link_endpoint.of_type("HEARTBEAT")
    assert beats and beats[-1].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_offboard_needs_a_running_stream(px4):
    px4.run(1.2)
    assert px4.command(SET_MODE, 1, 6, 0) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    px4.run(0.3, setpoint=lambda: px4.attitude(thrust=0.4))  # too short
    assert px4.command(SET_MODE, 1, 6, 0) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    px4.run(1.0, setpoint=lambda: px4.attitude(thrust=0.4))
    assert px4.command(SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert px4.heartbeat().custom_mode == OFFBOARD == 0x00060000


def test_thrust_without_throttle_is_not_proof_of_life(px4):
    px4.run(1.2)
    px4.run(1.5, setpoint=lambda: px4.attitude(thrust=0.4, type_mask=7 | 64))
    assert px4.command(SET_MODE, 1, 6, 0) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_normalised_thrust_maps_linearly_to_force(px4):
    """thrust = weight / max thrust hovers; more accelerates up by (T - mg)/m."""
    hover = px4.hover_fraction
    ready_px4_offboard(px4, thrust=hover)
    px4.run(2.0, setpoint=lambda: px4.attitude(thrust=hover))
    assert px4.height_m < 0.05  # exactly hover thrust cannot lift off the ground
    climb = hover + 0.1
    px4.run(1.0, setpoint=lambda: px4.attitude(thrust=climb))
    v0 = px4.vz_mps
    px4.run(0.5, setpoint=lambda: px4.attitude(thrust=climb))
    accel = (px4.vz_mps - v0) / 0.5
    expected = 0.1 * px4.ap.thrust_max_n / px4.vehicle.plant.state.total_mass_kg
    assert accel == pytest.approx(expected, rel=0.1)  # drag at ~2 m/s is small


def test_offboard_attitude_is_tracked(px4):
    hover = px4.hover_fraction
    ready_px4_offboard(px4, thrust=hover + 0.08)
    px4.run(2.0, setpoint=lambda: px4.attitude(thrust=hover + 0.02))
    roll = math.radians(10)
    px4.run(2.0, setpoint=lambda: px4.attitude(roll=roll, thrust=hover / math.cos(roll)))
    assert px4.ap.estimate.roll_rad == pytest.approx(roll, abs=math.radians(1.5))
    # positive roll is right wing down: the vehicle accelerates to its right (body -y)
    velocity = px4.vehicle.plant.state.velocity_enu_mps
    yaw = px4.ap.estimate.yaw_rad
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    assert velocity @ right > 0.5


@pytest.mark.slow
@pytest.mark.parametrize(("action", "mode"), [(5, HOLD), (4, LAND), (3, RTL), (0, POSCTL)])
def test_offboard_loss_failsafe_after_com_of_loss_t(px4, action, mode):
    px4.deliver(
        mav.MAVLink_param_set_message(
            1, 1, b"COM_OBL_RC_ACT", _int_bytes(action), mav.MAV_PARAM_TYPE_INT32
        )
    )
    hover = px4.hover_fraction
    ready_px4_offboard(px4, thrust=hover + 0.1)
    px4.run(2.5, setpoint=lambda: px4.attitude(thrust=hover + 0.03))
    assert px4.heartbeat().custom_mode == OFFBOARD
    height_at_loss = px4.height_m
    px4.run(0.95)  # COM_OF_LOSS_T is 1.0 s: not yet
    assert px4.heartbeat().custom_mode == OFFBOARD
    px4.link_endpoint.clear()
    px4.run(0.15)
    assert px4.heartbeat().custom_mode == mode
    texts = [t.text for t in px4.link_endpoint.of_type("STATUSTEXT")]
    assert any("Failsafe activated" in text for text in texts)
    px4.run(3.0)
    if mode == HOLD:
        assert abs(px4.vz_mps) < 0.3  # holding
    if mode in (LAND, POSCTL):
        # POSCTL without RC really is an emergency descent
        assert px4.vz_mps < -0.3 or px4.height_m < height_at_loss - 1.0


@pytest.mark.slow
def test_takeoff_hold_land_and_auto_disarm(px4):
    px4.run(1.2)
    # PX4 takes the takeoff as a mode change even disarmed; the climb starts on arming
    assert (
        px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        == mav.MAV_RESULT_ACCEPTED
    )
    assert px4.heartbeat().custom_mode == 0x02040000  # AUTO.TAKEOFF
    px4.run(0.5)
    assert px4.height_m < 0.05
    assert px4.command(ARM, 1) == mav.MAV_RESULT_ACCEPTED
    px4.run(5.0)
    assert px4.heartbeat().custom_mode == HOLD
    assert px4.height_m == pytest.approx(2.5, abs=0.25)  # MIS_TAKEOFF_ALT
    assert px4.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    px4.run(8.0)
    assert px4.height_m < 0.1
    assert not px4.ap.armed  # COM_DISARM_LAND after touchdown


def test_set_actuator_drives_the_pump_and_tank_drains(px4):
    px4.run(1.0)
    before = px4.vehicle.plant.state.liquid_volume_l
    assert px4.command(mav.MAV_CMD_DO_SET_ACTUATOR, 1.0) == mav.MAV_RESULT_ACCEPTED
    px4.run(6.0)
    flow = px4.vehicle.plant.state.pump_flow_lpm
    assert flow == pytest.approx(px4.vehicle.plant.params.discharge.pump_max_flow_lpm, rel=0.02)
    drained = before - px4.vehicle.plant.state.liquid_volume_l
    assert 0.5 * flow * 6.0 / 60.0 < drained < flow * 6.0 / 60.0
    fuel = px4.vehicle.build_messages(371)[0]
    assert fuel.remaining_fuel == pytest.approx(px4.vehicle.plant.state.liquid_volume_l * 1000)
    assert fuel.flow_rate == pytest.approx(flow * 1000 / 60, rel=1e-3)
    assert px4.command(mav.MAV_CMD_DO_SET_ACTUATOR, 0.0) == mav.MAV_RESULT_ACCEPTED
    px4.run(4.0)
    assert px4.vehicle.plant.state.pump_flow_lpm < 0.1


def test_bad_setpoints_rejected_and_counted(px4):
    hover = px4.hover_fraction
    ready_px4_offboard(px4, thrust=hover + 0.1)
    px4.run(2.0, setpoint=lambda: px4.attitude(thrust=hover + 0.02))
    accepted = px4.vehicle.stats.setpoints_accepted
    px4.attitude(q=[math.nan, 0, 0, 0], thrust=0.5)
    px4.attitude(thrust=math.nan)
    px4.attitude(q=[0.0, 0.0, 0.0, 0.0], thrust=0.5)
    assert px4.vehicle.stats.setpoints_accepted == accepted
    rejected = px4.ap.counters.rejected
    assert rejected["attitude_target_bad_quaternion"] == 2
    assert rejected["attitude_target_nan_thrust"] == 1
    # a non-unit quaternion is normalised, as PX4 does
    px4.attitude(q=[2.0, 0.0, 0.0, 0.0], thrust=hover)
    assert px4.vehicle.stats.setpoints_accepted == accepted + 1
    assert np.linalg.norm(px4.ap.setpoint.q_body_to_enu) == pytest.approx(1.0)
    px4.run(1.0, setpoint=lambda: px4.attitude(thrust=hover + 0.02))
    assert px4.heartbeat().custom_mode == OFFBOARD and px4.height_m > 0.5


def test_commands_for_another_system_are_ignored(px4):
    px4.run(1.2)
    assert px4.command(ARM, 1, target_system=7) is None  # no ack at all
    assert not px4.ap.armed
    assert px4.vehicle.stats.foreign_target == 1


def test_unknown_command_gets_unsupported(px4):
    assert px4.command(mav.MAV_CMD_DO_SPRAYER, 1) == mav.MAV_RESULT_UNSUPPORTED
    assert px4.command(31999) == mav.MAV_RESULT_UNSUPPORTED


def _int_bytes(value: int) -> float:
    import struct

    return struct.unpack("<f", struct.pack("<i", value))[0]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_random_extreme_setpoints_never_break_the_physics(tmp_path, autopilot):
    """Fuzz: finite-but-absurd and non-finite fields, every type_mask; the loops must
    stay finite and the handler must never raise."""
    from tests.vehicle_mock.conftest import Harness

    h = Harness(autopilot, tmp_path)
    h.run(1.2)
    if autopilot == "px4":
        ready_px4_offboard(h, thrust=h.hover_fraction + 0.1)
    else:
        h.command(SET_MODE, 1, 4)
        h.command(ARM, 1)
    rng = np.random.default_rng(3)
    specials = [0.0, -0.0, 1e-30, 1e30, -1e30, math.inf, -math.inf, math.nan, 3.4e38]

    def value():
        return float(rng.choice(specials)) if rng.random() < 0.3 else float(rng.normal(0, 10))

    for _ in range(400):
        if rng.random() < 0.5:
            h.deliver(
                mav.MAVLink_set_attitude_target_message(
                    0,
                    1,
                    1,
                    int(rng.integers(0, 256)),
                    [value() for _ in range(4)],
                    value(),
                    value(),
                    value(),
                    value(),
                )
            )
        else:
            h.deliver(
                mav.MAVLink_set_position_target_local_ned_message(
                    0,
                    1,
                    1,
                    mav.MAV_FRAME_LOCAL_NED,
                    int(rng.integers(0, 4096)),
                    *[value() for _ in range(11)],
                )
            )
        h.vehicle.advance()
        state = h.vehicle.plant.state
        assert np.all(np.isfinite(state.position_enu_m))
        assert np.all(np.isfinite(state.q_body_to_enu))
    assert h.vehicle.stats.handler_errors == 0
    assert sum(h.ap.counters.rejected.values()) > 50


@pytest.mark.slow
def test_command_int_path_and_flight_termination(px4):
    # PX4 refuses termination while disarmed
    assert px4.command(mav.MAV_CMD_DO_FLIGHTTERMINATION, 1) == mav.MAV_RESULT_DENIED
    px4.run(1.2)
    px4.link_endpoint.clear()
    px4.deliver(
        mav.MAVLink_command_int_message(
            1, 1, 0, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0
        )
    )
    (ack,) = px4.link_endpoint.of_type("COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and px4.ap.armed
    assert (
        px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        == mav.MAV_RESULT_ACCEPTED
    )
    px4.run(5.0)
    assert px4.command(mav.MAV_CMD_DO_FLIGHTTERMINATION, 1) == mav.MAV_RESULT_ACCEPTED
    assert px4.heartbeat().system_status == mav.MAV_STATE_FLIGHT_TERMINATION
    assert not px4.heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    px4.run(0.5)
    assert px4.vz_mps < -2.0  # motors off: it falls
    assert px4.command(ARM, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.slow
def test_rtl_returns_home_and_lands(px4):
    px4.deliver(
        mav.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 6.0, mav.MAV_PARAM_TYPE_REAL32)
    )
    px4.run(1.2)
    assert px4.command(ARM, 1) == mav.MAV_RESULT_ACCEPTED
    px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    px4.run(5.0)
    # go 15 m north (MAVSDK's goto_location), keeping the altitude
    latitude = 47.397742 + math.degrees(15.0 / 6378137.0)
    assert (
        px4.command(mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, latitude, 8.545594, math.nan)
        == mav.MAV_RESULT_ACCEPTED
    )
    px4.run(10.0)
    assert px4.vehicle.plant.state.position_enu_m[1] == pytest.approx(15.0, abs=0.5)
    assert px4.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    peak = 0.0
    for _ in range(30):
        px4.run(1.0)
        peak = max(peak, px4.height_m)
    position = px4.vehicle.plant.state.position_enu_m
    assert peak == pytest.approx(6.0, abs=0.5)  # climbed to RTL_RETURN_ALT first
    assert np.hypot(position[0], position[1]) < 1.0
    assert px4.height_m < 0.1 and not px4.ap.armed


@pytest.mark.slow
def test_offboard_position_target_flies_to_the_point_and_yaw(px4):
    """SET_POSITION_TARGET_LOCAL_NED (NED, yaw from north) flown by the mock's own cascade."""
    target = mav.MAVLink_set_position_target_local_ned_message(
        0,
        1,
        1,
        mav.MAV_FRAME_LOCAL_NED,
        0b100111111000,  # position + yaw
        10.0,
        5.0,
        -4.0,
        0,
        0,
        0,
        0,
        0,
        0,
        math.radians(90.0),
        0,
    )
    px4.run(1.2)
    px4.run(1.5, setpoint=lambda: px4.deliver(target))
    assert px4.command(SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(ARM, 1) == mav.MAV_RESULT_ACCEPTED
    px4.run(15.0, setpoint=lambda: px4.deliver(target))
    position = px4.vehicle.plant.state.position_enu_m - px4.ap.home_origin_enu_m
    # NED (10 north, 5 east, 4 up) is ENU (5, 10, 4)
    assert position == pytest.approx([5.0, 10.0, 4.0], abs=0.3)
    # yaw 90 deg in NED (facing east) is 0 in ENU
    assert abs(px4.ap.estimate.yaw_rad) < math.radians(3)
