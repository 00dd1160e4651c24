"""The simulator interfaces without firmware: ArduPilot's JSON frames, the companion gate."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from vehicle_mock.firmware.airframe import FirmwareAirframe
from vehicle_mock.firmware.ardupilot_bridge import (
    ArduPilotBridgeSettings,
    ArduPilotJsonBridge,
    ServoFrame,
    motor_output_from_pwm,
    pack_servo_frame,
    parse_servo_frame,
    pump_fraction_from_pwm,
)
from vehicle_mock.firmware.companion import (
    CompanionGate,
    mavlink_message_ids,
    report_stamps,
    setpoint_stamps,
)
from vehicle_mock.firmware.launch import read_params
from vehicle_mock.plant import load_vehicle

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture
def bridge():
    airframe = FirmwareAirframe(load_vehicle(REPO / "configs/vehicles/sprayer-30kg.toml"))
    return ArduPilotJsonBridge(airframe, ArduPilotBridgeSettings(instance=3))


def _frame(count: int, motors: int = 1000, pump: int = 1000, rate: int = 400) -> ServoFrame:
    pwm = [motors] * 4 + [1000] * 4 + [pump] + [1000] * 7
    return ServoFrame(rate, count, tuple(pwm))


def test_servo_frames_round_trip_and_foreign_datagrams_are_ignored():
    frame = _frame(7, motors=1500)
    data = pack_servo_frame(frame)
    assert len(data) == 40  # what ArduCopter 4.7 sends with 16 channels
    assert parse_servo_frame(data) == frame
    assert parse_servo_frame(b"\x00" * 40) is None
    assert parse_servo_frame(data[:-2]) is None


def test_pwm_maps_to_motor_output_and_pump_fraction():
    np.testing.assert_allclose(motor_output_from_pwm([1000, 1500, 2000, 900]), [0, 0.5, 1, 0])
    assert pump_fraction_from_pwm(1100) == 0.0
    assert pump_fraction_from_pwm(1900) == 1.0
    assert pump_fraction_from_pwm(1500) == pytest.approx(0.5)
    assert pump_fraction_from_pwm(0) == 0.0


def test_each_new_frame_advances_the_plant_one_frame_period(bridge):
    first = json.loads(bridge._handle(_frame(1)))
    assert first["timestamp"] == 0.0
    # on the ground, level: specific force 1 g up (FRD -z); the plant's body x starts
    # along ENU x (east), which in NED is a yaw of +90 deg
    assert first["imu"]["accel_body"][2] == pytest.approx(-9.80665, abs=0.3)
    half = np.sqrt(0.5)
    np.testing.assert_allclose(first["quaternion"], [half, 0, 0, half], atol=1e-6)
    second = json.loads(bridge._handle(_frame(2)))
    # within half a 1 kHz physics step of the frame's own time (400 Hz frames)
    assert second["timestamp"] == pytest.approx(1 / 400, abs=0.0006)
    # a repeated frame (ArduPilot re-sends when an answer was lost) is answered again
    again = json.loads(bridge._handle(_frame(2)))
    assert again == second
    assert bridge.repeated_frames == 1
    bridge._handle(_frame(5))
    assert bridge.lost_frames == 2
    for count in range(6, 6 + 400):
        last = json.loads(bridge._handle(_frame(count)))
    # the rounding does not accumulate: 402 frame periods later, 402 / 400 s
    assert last["timestamp"] == pytest.approx(402 / 400, abs=0.0006)


def test_full_throttle_lifts_the_plant_and_the_pump_servo_drains_the_tank(bridge):
    bridge._handle(_frame(1))
    for count in range(2, 800):  # two seconds at 400 Hz
        reply = json.loads(bridge._handle(_frame(count, motors=1700, pump=1900)))
    assert bridge.armed
    assert reply["position"][2] < -0.5  # NED: up is negative
    assert reply["velocity"][2] < 0
    assert bridge.airframe.plant.state.liquid_volume_l < 16.0 - 0.1


def test_message_ids_are_read_from_mavlink_1_and_2_frames():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    attitude = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    v2 = attitude.pack(mav) + heartbeat.pack(mav)
    assert mavlink_message_ids(v2) == [82, 0]
    mav1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    mav1.WIRE_PROTOCOL_VERSION = "1.0"
    assert mavlink_message_ids(heartbeat.pack(mav1, force_mavlink1=True)) == [0]
    assert mavlink_message_ids(b"junk") == []


def test_the_gate_holds_the_plant_until_the_companion_answers():
    gate = CompanionGate(max_unanswered=2, min_lead_s=0.0, release_wall_s=5.0)
    gate.wait(1.0)  # no companion yet: never blocks
    gate.setpoint_seen()
    gate.position_sent()
    gate.position_sent()
    answered = threading.Timer(0.2, gate.setpoint_seen)
    answered.start()
    started = time.monotonic()
    gate.wait(1.1)
    assert time.monotonic() - started >= 0.15
    assert gate.waits == 1


def _held_for(gate: CompanionGate, sim_t_s: float, answer, after_s: float = 0.2) -> float:
    """Wall seconds ``gate.wait`` blocks when ``answer`` comes ``after_s`` later."""
    timer = threading.Timer(after_s, answer)
    timer.start()
    started = time.monotonic()
    gate.wait(sim_t_s)
    timer.cancel()
    return time.monotonic() - started


def test_a_companion_answering_old_reports_still_owes_the_new_ones():
    """A backlog in the companion's socket: its setpoints echo reports it was sent long
    ago. Counting setpoints alone would let the plant run on; the echo keeps it held
    until the companion has answered the latest reports."""
    gate = CompanionGate(max_unanswered=2, min_lead_s=0.0, release_wall_s=5.0)
    gate.setpoint_seen(1000)
    for stamp in range(1004, 1044, 4):  # ten reports, 4 ms apart
        gate.position_sent(stamp)
    gate.setpoint_seen(1008)  # behind: answers the second of them
    assert gate.echoed == 1
    # an answer to an older report at 0.2 s does not release it (stopped at 0.6 s)
    stop = threading.Event()
    stale = threading.Timer(0.2, lambda: gate.setpoint_seen(1016))
    ender = threading.Timer(0.6, stop.set)
    stale.start()
    ender.start()
    started = time.monotonic()
    gate.wait(1.0, stop)
    assert time.monotonic() - started >= 0.55
    # the echo of the latest report releases it at once
    held = _held_for(gate, 1.0, lambda: gate.setpoint_seen(1040))
    assert 0.15 <= held < 1.0
    assert gate.waits >= 1


def test_a_setpoint_without_an_echo_answers_every_report():
    gate = CompanionGate(max_unanswered=2, min_lead_s=0.0, release_wall_s=5.0)
    gate.setpoint_seen(0)
    for stamp in (1004, 1008, 1012):
        gate.position_sent(stamp)
    gate.setpoint_seen(0)  # no stamp given
    started = time.monotonic()
    gate.wait(1.0)
    assert time.monotonic() - started < 0.1
    for stamp in (1016, 1020):
        gate.position_sent(stamp)
    gate.setpoint_seen(123_456_789)  # another clock's stamp: not an echo
    started = time.monotonic()
    gate.wait(1.1)
    assert time.monotonic() - started < 0.1
    assert gate.echoed == 0


def test_the_relay_reads_report_and_setpoint_stamps():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    report = mavlink.MAVLink_local_position_ned_message(28776, 1, 2, 3, 0, 0, 0)
    assert report_stamps(report.pack(mav)) == [28776]
    attitude = mavlink.MAVLink_set_attitude_target_message(
        28776, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5
    )
    target = mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, *[0.0] * 11)
    datagram = attitude.pack(mav) + target.pack(mav)
    assert setpoint_stamps(datagram) == [28776, 0]  # all-zero payload cut to one byte
    assert report_stamps(datagram) == []


def test_a_companion_that_went_silent_releases_the_gate():
    gate = CompanionGate(max_unanswered=1, min_lead_s=0.0, release_wall_s=0.2)
    gate.setpoint_seen()
    gate.position_sent()
    started = time.monotonic()
    gate.wait(5.0)
    assert 0.15 <= time.monotonic() - started < 2.0
    assert not gate.active()


@pytest.mark.parametrize("name", ["px4-sprayer-30kg.params", "ardupilot-sprayer-30kg.parm"])
def test_the_sprayer_parameter_files_parse_and_drive_the_pump(name):
    params = read_params(REPO / "configs" / "firmware" / name)
    if name.startswith("px4"):
        assert params["PWM_MAIN_FUNC5"] == "301"  # DO_SET_ACTUATOR set 1 -> HIL control 5
        assert float(params["MPC_THR_HOVER"]) == pytest.approx(0.36, abs=0.03)
    else:
        assert params["SERVO9_FUNCTION"] == "22"  # SprayerPump -> frame channel 9
        assert float(params["MOT_THST_HOVER"]) == pytest.approx(0.36, abs=0.03)
