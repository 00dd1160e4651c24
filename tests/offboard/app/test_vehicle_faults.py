"""The vehicle fails under us: what the autopilot reports (SYS_STATUS, BATTERY_STATUS,
ESTIMATOR_STATUS, HEARTBEAT, STATUSTEXT) is classified into a reason class, and the
supervisor ends the flight with that class's outcome and exit code: handed back with
the profile's action while the vehicle is still ours, with nothing sent once the
autopilot has taken over for its own reason. Pure: no vehicle, no clock."""

from __future__ import annotations

import dataclasses

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.app.supervisor import FAULT_OUTCOMES, Do, EngageStatus, Outcome
from offboard.app.vehicle_faults import (
    VehicleFault,
    VehicleFaultMonitor,
    classify_text,
)
from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.state import StatusText, VehicleHealth
from tests.offboard.app.test_supervisor import FLYING, PRESTREAM_S, snap, supervisor

GPS = mav.MAV_SYS_STATUS_SENSOR_GPS
RC = mav.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
FENCE = mav.MAV_SYS_STATUS_GEOFENCE
MOTORS = mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
ALL = GPS | RC | FENCE | MOTORS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
POSITION_OK = mav.ESTIMATOR_POS_HORIZ_REL | mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_ATTITUDE
HEALTHY = VehicleHealth(
    sensors_present=ALL, sensors_health=ALL, battery_charge_state=1, estimator_flags=POSITION_OK
)


def unhealthy(bit: int, **fields) -> VehicleHealth:
    return dataclasses.replace(HEALTHY, sensors_health=ALL & ~bit, **fields)


def said(text: str, at: float = 11.0, severity: int = mav.MAV_SEVERITY_CRITICAL) -> VehicleHealth:
    return dataclasses.replace(HEALTHY, texts=(StatusText(at, severity, text),))


CASES = {
    "gps_lost": (unhealthy(GPS), VehicleFault.NAVIGATION),
    "position_invalid": (
        dataclasses.replace(HEALTHY, estimator_flags=mav.ESTIMATOR_ATTITUDE),
        VehicleFault.NAVIGATION,
    ),
    "ekf_text": (said("EKF3 IMU0 lost aiding"), VehicleFault.NAVIGATION),
    "battery_low": (dataclasses.replace(HEALTHY, battery_charge_state=2), VehicleFault.BATTERY_LOW),
    "battery_critical": (
        dataclasses.replace(HEALTHY, battery_charge_state=3),
        VehicleFault.BATTERY_CRITICAL,
    ),
    "battery_text": (said("Low battery level! Return advised"), VehicleFault.BATTERY_LOW),
    "critical_battery_text": (said("Critical battery level!"), VehicleFault.BATTERY_CRITICAL),
    "rc_lost": (unhealthy(RC), VehicleFault.RC_LOST),
    "rc_text": (said("Radio Failsafe"), VehicleFault.RC_LOST),
    "fence": (unhealthy(FENCE), VehicleFault.FENCE),
    "fence_text": (said("Geofence breached"), VehicleFault.FENCE),
    "motor": (unhealthy(MOTORS), VehicleFault.MOTOR),
    "motor_text": (said("Failure detector: motor failure"), VehicleFault.MOTOR),
    "failsafe_text": (said("Failsafe activated"), VehicleFault.FAILSAFE),
}


def armed_monitor(health: VehicleHealth = HEALTHY) -> VehicleFaultMonitor:
    monitor = VehicleFaultMonitor()
    monitor.take_off(health, 10.0)
    return monitor


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_report_of_the_autopilot_is_classified(case):
    health, fault = CASES[case]
    assert armed_monitor().check(HEALTHY) is None
    report = armed_monitor().check(health)
    assert report is not None and report.fault is fault
    assert report.detail  # the autopilot's words or the bit that said it


def test_what_held_at_take_off_is_the_vehicle_as_it_is():
    """A SITL without an RC receiver reports RC unhealthy from boot: not a fault."""
    no_rc = unhealthy(RC)
    monitor = armed_monitor(no_rc)
    assert monitor.check(no_rc) is None
    report = monitor.check(unhealthy(RC | GPS))
    assert report is not None and report.fault is VehicleFault.NAVIGATION


def test_old_and_informational_texts_do_not_count():
    monitor = armed_monitor()
    assert monitor.check(said("GPS lost", at=9.0)) is None  # before take-off
    assert monitor.check(said("EKF3 IMU0 is using GPS", severity=mav.MAV_SEVERITY_INFO)) is None


def test_the_most_urgent_of_several_is_reported():
    health = dataclasses.replace(unhealthy(GPS | MOTORS), battery_charge_state=2)
    report = armed_monitor().check(health)
    assert report is not None and report.fault is VehicleFault.MOTOR


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ("GPS 1: lost", VehicleFault.NAVIGATION),
        ("Battery 1 is critical 10.0V", VehicleFault.BATTERY_CRITICAL),
        ("Battery 1 is low 10.50V used 0 mAh", VehicleFault.BATTERY_LOW),
        ("Dangerously low battery! Landing", VehicleFault.BATTERY_CRITICAL),
        ("Potential Thrust Loss (3)", VehicleFault.MOTOR),
        ("Armed by external command", None),
    ],
)
def test_texts(text, fault):
    assert classify_text(text) is fault


def test_every_fault_has_its_own_outcome_and_exit_code():
    codes = {o.exit_code for o in FAULT_OUTCOMES.values()}
    assert len(codes) == len(VehicleFault)
    others = {o.exit_code for o in Outcome if o not in FAULT_OUTCOMES.values()}
    assert not codes & others


def in_flight(health: VehicleHealth = HEALTHY):
    sup = supervisor()
    t = 10.0
    sup.step(snap(t - 2.0, health=health))
    sup.step(snap(t - 2.0 + PRESTREAM_S, health=health))
    sup.step(snap(t - 0.1, engage=EngageStatus.RUNNING, health=health))
    d = sup.step(snap(t, engage=EngageStatus.DONE, armed=True, engaged=True, health=health))
    assert d.do is Do.TAKE_OFF
    assert sup.step(snap(t + 0.01, **FLYING, health=health)).do is Do.FLY
    return sup


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_fault_while_ours_hands_back_at_once_with_the_class_action(case):
    health, fault = CASES[case]
    sup = in_flight()
    decision = sup.step(snap(11.0, **FLYING, health=health))
    assert decision.do is Do.HAND_BACK
    assert decision.outcome is FAULT_OUTCOMES[fault]
    assert decision.action in ("hold", "land", "return")
    assert fault.value in decision.reason


def test_the_class_actions_come_from_the_profile():
    sup = in_flight()
    failsafe = sup.profile.failsafe
    d = sup.step(snap(11.0, **FLYING, health=CASES["battery_low"][0]))
    assert d.action == failsafe.on_battery_low
    sup = in_flight()
    d = sup.step(snap(11.0, **FLYING, health=CASES["gps_lost"][0]))
    assert d.action == failsafe.on_vehicle_navigation


def test_the_autopilot_taking_over_for_its_reason_gets_nothing_sent():
    """Battery low -> the autopilot switches to RTL itself: no mode command from us
    (never fight it), the outcome says why."""
    sup = in_flight()
    low = CASES["battery_low"][0]
    taken = {**FLYING, "engaged": False, "mode_name": "AUTO.RTL"}
    # the mode change first, then the reason: a blip is forgiven for the grace (wall
    # time), a reason ends the flight at once
    first = sup.step(snap(11.0, **taken, health=HEALTHY))
    assert first.do is Do.FLY
    decision = sup.step(snap(11.01, **taken, health=low))
    assert decision.do is Do.HAND_BACK
    assert decision.action is None
    assert decision.outcome is Outcome.VEHICLE_BATTERY_LOW
    assert "AUTO.RTL" in decision.reason


def test_a_mode_change_without_a_reason_is_still_the_pilot():
    sup = in_flight()
    taken = {**FLYING, "engaged": False, "mode_name": "POSCTL"}
    sup.step(snap(11.0, **taken, health=HEALTHY))
    decision = sup.step(snap(11.2, **taken, health=HEALTHY))
    assert decision.outcome is Outcome.PILOT_TOOK_OVER and decision.action is None


def test_the_decoder_reads_what_the_autopilot_reports():
    dec = TelemetryDecoder()
    dec.handle(
        mav.MAVLink_sys_status_message(ALL, ALL, ALL & ~GPS, 0, 12000, -1, 40, 0, 0, 0, 0, 0, 0),
        1.0,
    )
    dec.handle(
        mav.MAVLink_estimator_status_message(0, mav.ESTIMATOR_ATTITUDE, 0, 0, 0, 0, 0, 0, 0, 0), 1.0
    )
    battery = mav.MAVLink_battery_status_message(
        0, 0, 0, 0, [12000] + [65535] * 9, -1, -1, -1, 30, time_remaining=0, charge_state=3
    )
    dec.handle(battery, 1.0)
    dec.handle(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_CRITICAL, b"GPS lost"), 1.5)
    health = dec.health()
    assert health.sensors_health == ALL & ~GPS
    assert health.battery_remaining_pct == 40
    assert health.estimator_flags == mav.ESTIMATOR_ATTITUDE
    assert health.battery_charge_state == 3
    assert health.texts == (StatusText(1.5, mav.MAV_SEVERITY_CRITICAL, "GPS lost"),)


def test_a_failsafe_the_heartbeat_announces_waits_a_moment_for_its_reason():
    """The mode change and MAV_STATE_CRITICAL come in the immediate HEARTBEAT, the
    reason (SYS_STATUS, STATUSTEXT) just after: the outcome names the reason."""
    sup = in_flight()
    taken = {**FLYING, "engaged": False, "mode_name": "AUTO.LOITER"}
    critical = dataclasses.replace(HEALTHY, system_status=mav.MAV_STATE_CRITICAL)
    assert sup.step(snap(11.0, **taken, health=critical)).do is Do.FLY
    fence = dataclasses.replace(CASES["fence"][0], system_status=mav.MAV_STATE_CRITICAL)
    decision = sup.step(snap(11.05, **taken, health=fence))
    assert decision.outcome is Outcome.VEHICLE_FENCE and decision.action is None


def test_a_failsafe_that_never_says_why_ends_after_the_grace():
    sup = in_flight()
    taken = {**FLYING, "engaged": False, "mode_name": "AUTO.LOITER"}
    critical = dataclasses.replace(HEALTHY, system_status=mav.MAV_STATE_CRITICAL)
    assert sup.step(snap(11.0, **taken, health=critical)).do is Do.FLY
    decision = sup.step(snap(11.2, **taken, health=critical))
    assert decision.outcome is Outcome.AUTOPILOT_FAILSAFE and decision.action is None


def test_the_decoder_keeps_the_attitude_the_autopilot_flies():
    dec = TelemetryDecoder()
    q_ned = [0.9238795, 0.3826834, 0.0, 0.0]  # 45 degrees of roll, FRD in NED
    dec.handle(mav.MAVLink_attitude_target_message(0, 0, q_ned, 0, 0, 0, 0.5), 1.0)
    q = dec.attitude_target_q_enu
    assert q is not None
    # the same body z axis tilt in ENU/FLU: 45 degrees from up
    assert 1 - 2 * (q[1] ** 2 + q[2] ** 2) == pytest.approx(0.5**0.5, abs=1e-6)
    ignored = mav.MAVLink_attitude_target_message(0, 128, [1, 0, 0, 0], 0, 0, 0, 0.5)
    dec.handle(ignored, 2.0)
    assert dec.attitude_target_q_enu is q  # an attitude-ignored target does not replace it
