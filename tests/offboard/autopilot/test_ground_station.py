"""STATUSTEXT and NAMED_VALUE_FLOAT as the ground station receives them."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from offboard.autopilot.ground_station import (
    GroundStationReporter,
    named_values,
    statustext_messages,
)


def text_of(messages) -> str:
    return b"".join(
        m.text if isinstance(m.text, bytes) else m.text.encode() for m in messages
    ).decode()


def test_short_text_is_one_statustext():
    (msg,) = statustext_messages(mav.MAV_SEVERITY_INFO, "phase mission", 7)
    assert msg.id == 0 and msg.severity == mav.MAV_SEVERITY_INFO
    assert text_of([msg]) == "offboard: phase mission"


def test_long_text_is_chunked_with_one_id_and_survives_the_wire():
    reason = "setpoint guard: tilt 30.3 deg above max_tilt_deg 30.0 while descending " * 2
    messages = statustext_messages(mav.MAV_SEVERITY_CRITICAL, reason, 3)
    assert len(messages) > 1 and len({m.id for m in messages}) == 1
    assert [m.chunk_seq for m in messages] == list(range(len(messages)))
    encoder = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    decoder = mav.MAVLink(None)
    received = [decoder.decode(bytearray(m.pack(encoder))) for m in messages]
    assert text_of(received).startswith("offboard: setpoint guard: tilt 30.3 deg")


def test_values_skip_non_finite_and_keep_names_short():
    messages = named_values(1500, 19.2, 8.5, 0.12, math.nan)
    names = [m.name.decode() if isinstance(m.name, bytes) else m.name for m in messages]
    assert names == ["OB_MASS", "OB_TANK", "OB_ERR"]
    assert all(len(n) <= 10 for n in names)
    assert messages[0].value == 19.2 and messages[0].time_boot_ms == 1500


def test_reporter_rate_limits_values_and_announces_each_phase_once():
    sent = []
    reporter = GroundStationReporter([sent.append], values_rate_hz=4.0)
    ticks = [reporter.values(t * 0.01, t * 10, 19.0, 8.0, 0.1, 0.0) for t in range(100)]
    assert sum(ticks) == 4  # 1 s of 100 Hz ticks at 4 Hz
    for phase in ["climb", "climb", "mission", "mission", "land"]:
        reporter.phase(phase)
    reporter.event("failsafe", "telemetry lost")
    reporter.event("check", "not for the pilot")
    texts = [text_of([m]) for m in sent if m.get_type() == "STATUSTEXT"]
    assert texts == [
        "offboard: phase climb",
        "offboard: phase mission",
        "offboard: phase land",
        "offboard: failsafe: telemetry lost",
    ]
    failsafe = [m for m in sent if m.get_type() == "STATUSTEXT"][-1]
    assert failsafe.severity == mav.MAV_SEVERITY_CRITICAL


def test_a_sender_that_fails_costs_nothing_but_its_messages():
    heard: list = []

    def broken(msg):
        raise OSError("gone")

    reporter = GroundStationReporter([broken, heard.append])
    reporter.event("failsafe", "telemetry lost")
    assert reporter.send_failures == 1
    assert [m.get_type() for m in heard] == ["STATUSTEXT"]
