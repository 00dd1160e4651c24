"""The vehicle's own faults in the mock, injected the way the real stacks take them
(PX4: MAV_CMD_INJECT_FAILURE with SYS_FAILURE_EN; ArduCopter SITL: SIM_GPS1_ENABLE,
SIM_BATT_VOLTAGE, SIM_ENGINE_FAIL, SIM_RC_FAIL), and what each personality reports
and does about them (../shared/reference/autopilot-facts.md, faults section)."""

from __future__ import annotations

import pytest

from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import ready_ardupilot_guided, ready_px4_offboard
from vehicle_mock.autopilot import ardupilot as apm
from vehicle_mock.autopilot import px4

INJECT = mav.MAV_CMD_INJECT_FAILURE
SET_MODE = mav.MAV_CMD_DO_SET_MODE
GPS_BIT = mav.MAV_SYS_STATUS_SENSOR_GPS


def sys_status(h):
    return h.vehicle.build_messages(mav.MAVLINK_MSG_ID_SYS_STATUS)[0]


def battery(h):
    return h.vehicle.build_messages(mav.MAVLINK_MSG_ID_BATTERY_STATUS)[0]


def estimator_flags(h) -> int:
    return int(h.vehicle.build_messages(mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS)[0].flags)


def texts(h) -> list[str]:
    """The STATUSTEXTs the link carried since the last command."""
    sent = [m.text for m in h.link_endpoint.of_type("STATUSTEXT")]
    return sent + [t.text for t in h.ap.statustexts]


def px4_hovering(h):
    ready_px4_offboard(h, thrust=h.hover_fraction + 0.1)
    h.run(2.5, setpoint=lambda: h.attitude(thrust=h.hover_fraction + 0.08))
    assert h.height_m > 0.8


def set_param(h, name: str, value: float, kind: int | None = None) -> None:
    """The parameter set as a ground station sets it (PARAM_SET's listeners run)."""
    h.ap.params.set(name, value, persist=False)


def ardupilot_hovering(h, mode: int = apm.GUIDED):
    ready_ardupilot_guided(h)
    assert h.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == mav.MAV_RESULT_ACCEPTED
    h.run(6.0)
    assert h.height_m > 2.0
    if mode != apm.GUIDED:
        assert h.command(SET_MODE, 1, mode) == mav.MAV_RESULT_ACCEPTED


# --- PX4 ----------------------------------------------------------------------------


def test_px4_gps_injection_needs_sys_failure_en(px4):
    set_param(px4, "SYS_FAILURE_EN", 0)
    off = (mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF)
    assert px4.command(INJECT, *off) == mav.MAV_RESULT_DENIED
    set_param(px4, "SYS_FAILURE_EN", 1)
    assert px4.command(INJECT, *off) == mav.MAV_RESULT_ACCEPTED
    # as v1.16 SITL: SYS_STATUS keeps its GPS bit and nothing is said; the estimator
    # dead-reckons for EKF2_NOAID_TOUT, then drops the horizontal position (831 -> 805)
    assert sys_status(px4).onboard_control_sensors_health & GPS_BIT
    assert estimator_flags(px4) == 831
    px4.run(5.1)
    assert estimator_flags(px4) == 805
    assert px4.command(INJECT, mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OK) == 0
    px4.run(0.1)
    assert estimator_flags(px4) == 831


def test_px4_without_gps_offboard_flies_on_but_hold_lands_after_the_dead_reckoning(px4):
    px4_hovering(px4)
    px4.command(INJECT, mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF)
    px4.run(6.0, setpoint=lambda: px4.attitude(thrust=px4.hover_fraction))
    # attitude offboard needs no position: PX4 leaves it alone, the estimate drifted
    assert px4.ap.custom_mode == px4_mode("OFFBOARD")
    drift = px4.ap.estimate.position_enu_m - px4.vehicle.plant.state.position_enu_m
    assert float((drift[0] ** 2 + drift[1] ** 2) ** 0.5) > 1.0
    assert px4.command(SET_MODE, 1, 4, 3) == mav.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    px4.run(0.5)
    assert px4.ap.custom_mode == px4_mode("LAND")
    assert any("no valid position estimate" in t for t in texts(px4))


def px4_mode(name: str) -> int:
    return {"OFFBOARD": px4.OFFBOARD, "LAND": px4.LAND, "HOLD": px4.HOLD, "RTL": px4.RTL}[name]


@pytest.mark.parametrize(("action", "mode"), [(0, "OFFBOARD"), (3, "LAND")])
def test_px4_battery_off_is_the_emergency_level_and_com_low_bat_act_acts(px4, action, mode):
    set_param(px4, "COM_LOW_BAT_ACT", action)
    px4_hovering(px4)
    cmd = (mav.FAILURE_UNIT_SYSTEM_BATTERY, mav.FAILURE_TYPE_OFF)
    assert px4.command(INJECT, *cmd) == mav.MAV_RESULT_ACCEPTED
    px4.run(0.1, setpoint=lambda: px4.attitude(thrust=px4.hover_fraction))
    assert battery(px4).charge_state == mav.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    assert "Emergency battery level, land immediately" in texts(px4)
    assert px4.ap.custom_mode == px4_mode(mode)  # 0 warns only: offboard goes on


def test_px4_low_battery_warns_and_returns_at_critical_with_action_3(px4):
    set_param(px4, "COM_LOW_BAT_ACT", 3)
    px4_hovering(px4)
    px4.ap.inject("battery_low")
    px4.run(0.1, setpoint=lambda: px4.attitude(thrust=px4.hover_fraction))
    assert battery(px4).charge_state == mav.MAV_BATTERY_CHARGE_STATE_LOW
    assert "Low battery level, return advised" in texts(px4)
    assert px4.ap.custom_mode == px4_mode("OFFBOARD")
    px4.ap.inject("battery_critical")
    px4.run(0.1)
    assert px4.ap.custom_mode == px4_mode("RTL")


def test_px4_fence_breach_holds(px4):
    set_param(px4, "GF_MAX_HOR_DIST", 0.5, mav.MAV_PARAM_TYPE_REAL32)
    px4_hovering(px4)
    # fly sideways past the 0.5 m fence
    px4.run(3.0, setpoint=lambda: px4.attitude(roll=0.15, thrust=px4.hover_fraction * 1.02))
    assert px4.ap.custom_mode == px4_mode("HOLD")  # GF_ACTION 2
    status = sys_status(px4)
    assert status.onboard_control_sensors_present & mav.MAV_SYS_STATUS_GEOFENCE
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE


def test_a_cut_rotor_tips_the_vehicle_over(px4):
    px4_hovering(px4)
    px4.ap.inject("motor")
    px4.run(1.0, setpoint=lambda: px4.attitude(thrust=px4.hover_fraction))
    assert px4.tilt_rad > 1.0  # v1.16 does not report it: the attitude does


# --- ArduCopter ---------------------------------------------------------------------


def test_ardupilot_gps_off_is_an_ekf_failsafe_that_lands_guided(ardupilot):
    ardupilot_hovering(ardupilot)
    set_param(ardupilot, "SIM_GPS1_ENABLE", 0, mav.MAV_PARAM_TYPE_INT8)
    ardupilot.run(0.2)
    assert not sys_status(ardupilot).onboard_control_sensors_health & GPS_BIT
    ardupilot.run(1.0)
    assert "EKF variance" in texts(ardupilot)
    assert ardupilot.ap.custom_mode == apm.LAND  # GUIDED needs a position


def test_ardupilot_gps_off_in_guided_nogps_only_reports(ardupilot):
    ardupilot_hovering(ardupilot, apm.GUIDED_NOGPS)
    set_param(ardupilot, "SIM_GPS1_ENABLE", 0, mav.MAV_PARAM_TYPE_INT8)
    ardupilot.run(1.5)
    assert "EKF variance" in texts(ardupilot)
    assert ardupilot.ap.custom_mode == apm.GUIDED_NOGPS


def test_ardupilot_low_sim_batt_voltage_is_a_battery_failsafe_after_the_timer(ardupilot):
    set_param(ardupilot, "BATT_FS_LOW_ACT", 2, mav.MAV_PARAM_TYPE_INT8)
    set_param(ardupilot, "BATT_LOW_TIMER", 2, mav.MAV_PARAM_TYPE_INT8)
    ardupilot_hovering(ardupilot)
    low = ardupilot.ap.params["BATT_LOW_VOLT"] - 0.5
    set_param(ardupilot, "SIM_BATT_VOLTAGE", low, mav.MAV_PARAM_TYPE_REAL32)
    ardupilot.run(1.5)
    assert battery(ardupilot).charge_state == mav.MAV_BATTERY_CHARGE_STATE_OK
    ardupilot.run(1.0)
    assert battery(ardupilot).charge_state == mav.MAV_BATTERY_CHARGE_STATE_LOW
    assert any(t.startswith("Battery 1 is low") for t in texts(ardupilot))
    assert ardupilot.ap.custom_mode == apm.RTL


def test_ardupilot_rc_failure_is_the_radio_failsafe(ardupilot):
    ardupilot_hovering(ardupilot)
    set_param(ardupilot, "SIM_RC_FAIL", 1, mav.MAV_PARAM_TYPE_INT8)
    ardupilot.run(1.2)
    status = sys_status(ardupilot)
    rc = mav.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    assert status.onboard_control_sensors_present & rc
    assert not status.onboard_control_sensors_health & rc
    assert "Radio Failsafe" in texts(ardupilot)
    assert ardupilot.ap.custom_mode == apm.RTL  # FS_THR_ENABLE 1


def test_ardupilot_sim_engine_fail_cuts_the_motor(ardupilot):
    ardupilot_hovering(ardupilot)
    set_param(ardupilot, "SIM_ENGINE_MUL", 0.0, mav.MAV_PARAM_TYPE_REAL32)
    set_param(ardupilot, "SIM_ENGINE_FAIL", 1)
    ardupilot.run(1.0)
    assert ardupilot.tilt_rad > 1.0
