"""A first boot flies: slow starts on either side cost time, never the flight.

The mock runs in lockstep; the slow parts are simulated the way they look on the
wire: a PX4 that wants a longer stream than we pre-stream (it answers
TEMPORARILY_REJECTED to the first mode change), and a telemetry gap before
take-off (a process stalled while it compiles).
"""

from __future__ import annotations

import time

import pytest

from offboard.app.flight import Flight, Outcome
from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink import read_tlog
from offboard.profile import HoverMission
from tests.offboard.faulty_endpoint import FaultInjector
from tests.offboard.mock_harness import running_mock, sim_profile, vehicle_clock_options

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

HOVER = {"kind": "hover", "hover": HoverMission(position_enu_m=(0.0, 0.0, 2.0), duration_s=2.0)}


def set_mode_answers(record_dir) -> list[int]:
    return [
        int(m.result)
        for _, m in read_tlog(record_dir / "flight.tlog")
        if m.get_type() == "COMMAND_ACK" and int(m.command) == mav.MAV_CMD_DO_SET_MODE
    ]


async def test_temporarily_rejected_engage_is_retried_with_the_stream_running(tmp_path):
    profile = sim_profile("px4", mission=HOVER)
    slow_px4 = {"px4": {"offboard_stream_min_s": 3.0}}  # we pre-stream 1.5 s
    async with running_mock("px4", tmp_path, mock_sections=slow_px4) as (vehicle, _r, url):
        flight = Flight(profile, vehicle_clock_options(tmp_path, url))
        result = await flight.run()
        setpoints = vehicle.stats.setpoints_received
    assert result.outcome is Outcome.COMPLETED, result.reason
    answers = set_mode_answers(result.record_dir)
    assert answers[0] == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert mav.MAV_RESULT_ACCEPTED in answers
    assert setpoints > 0


async def test_engage_refusal_names_the_last_answer_when_the_patience_is_spent(tmp_path):
    profile = sim_profile("px4", mission=HOVER, autopilot={"engage_patience_s": 1.0})
    never = {"px4": {"offboard_stream_min_s": 1e6}}
    async with running_mock("px4", tmp_path, mock_sections=never) as (vehicle, _r, url):
        result = await Flight(profile, vehicle_clock_options(tmp_path, url)).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.REFUSED
    assert result.reason == "engage failed: mode change refused (temporarily_rejected)"
    assert len(set_mode_answers(result.record_dir)) >= 2  # asked again before giving up
    assert not armed


async def test_telemetry_gap_before_take_off_restarts_the_prestream(tmp_path):
    profile = sim_profile("px4", mission=HOVER)
    async with running_mock("px4", tmp_path) as (_vehicle, _r, url):
        faults = FaultInjector()
        flight = Flight(profile, vehicle_clock_options(tmp_path, url), open_endpoint=faults.open)
        gap = {"positions": 0, "until": None}

        def stalled() -> bool:
            # after 50 positions on the ground, nothing for 2.5 s of wall time
            gap["positions"] += 1
            if gap["positions"] < 50 or flight.supervisor.armed_once:
                return False
            if gap["until"] is None:
                gap["until"] = time.monotonic() + 2.5
            return time.monotonic() < gap["until"]

        faults.drop({"LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION"}, when=stalled)
        result = await flight.run()
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert faults.dropped > 0
    restarts = [e for e in result.summary["events"] if e["kind"] == "prestream"]
    assert restarts and restarts[0]["text"].startswith("restarted: telemetry")


async def test_kernels_are_compiled_before_the_link_opens(tmp_path):
    profile = sim_profile("px4")
    seen: list[float | None] = []
    flight: Flight

    async def opener(url, **kwargs):
        seen.append(flight.kernels_compile_s)
        raise OSError("no link in this test")

    flight = Flight(
        profile, vehicle_clock_options(tmp_path, "udpin://127.0.0.1:1"), open_endpoint=opener
    )
    result = await flight.run()
    assert result.outcome is Outcome.REFUSED and "no link" in result.reason
    assert seen and seen[0] is not None and seen[0] >= 0.0
    assert result.summary["compile_s"] >= 0.0
    assert any(e["kind"] == "compile" for e in result.summary["events"])
