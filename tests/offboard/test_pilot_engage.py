"""Engage and abort from the pilot's hands, on the mock: offboard waits idle until the
pilot's RC switch (RC_CHANNELS) or the ground station's command (MAV_CMD_USER_1 to
our component, routed by the autopilot) engages; the other one aborts it: the stream
stops, the pump goes off and the vehicle is handed back in Hold. A start after a crash
(the service's restart) says so to the ground station and waits idle all the same."""

from __future__ import annotations

import asyncio
import os

import pytest

from offboard.app.flight import Flight, Outcome
from offboard.mavlink import mavlink_dialect as mav
from offboard.profile import PILOT_COMMAND
from tests.offboard.ground_station import GroundStation
from tests.offboard.mock_harness import (
    SHORT_PASS,
    free_udp_port,
    running_mock,
    sim_profile,
    vehicle_clock_options,
    wait_for,
)

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

SWITCH = 7
OFF, ON = 1000, 1900
IDLE_S = 1.0  # wall seconds the flight must stay idle with the switch left on


def ground_station_command(gcs: GroundStation, param1: float) -> int:
    """MAV_CMD_USER_1 to the companion (component 191), as QGC's MAVLink Actions sends it.
    Its COMMAND_ACK may drown here: the lockstep mock floods this ground station's socket
    with telemetry faster than a loaded machine reads it."""
    previous = gcs.conn.target_component
    gcs.conn.target_component = mav.MAV_COMP_ID_ONBOARD_COMPUTER
    try:
        return gcs.command(PILOT_COMMAND, param1, timeout_s=9.0)  # a loaded machine
    finally:
        gcs.conn.target_component = previous


def rc_override(gcs: GroundStation, pwm: int) -> None:
    channels = [65535] * 8  # leave every other channel alone
    channels[SWITCH - 1] = pwm
    gcs.conn.mav.rc_channels_override_send(1, 1, *channels)


def idle_events(flight: Flight) -> list[str]:
    events = [] if flight.recorder is None else flight.recorder.events
    return [e["text"] for e in events if e["kind"] == "pilot"]


# ArduPilot: the ground station engages, the switch (RC_CHANNELS_OVERRIDE through the
# autopilot) aborts. Out of the suite's time budget (a flight costs about 10 s); run it
# with SPRAYER_ENGAGE_BOTH_WAYS=1 pytest tests/offboard/test_pilot_engage.py
PERSONALITIES = ["px4", "ardupilot"] if os.environ.get("SPRAYER_ENGAGE_BOTH_WAYS") else ["px4"]


@pytest.mark.parametrize("personality", PERSONALITIES)
async def test_offboard_waits_for_the_pilot_and_the_pilot_aborts(personality, tmp_path):
    # PX4: the switch engages, the ground station aborts (and it is a restart after a
    # crash); ArduPilot (PERSONALITIES) the other way round
    gcs_port = free_udp_port()
    engage = {"source": "rc_or_gcs", "rc_channel": SWITCH}
    tank = {"pump_flow_lpm": 4.0}
    profile = sim_profile(personality, mission={"spray_pass": SHORT_PASS}, engage=engage, tank=tank)
    async with running_mock(personality, tmp_path, ground_station_port=gcs_port, forward=True) as (
        vehicle,
        _runner,
        url,
    ):
        gcs = GroundStation(f"udpin:127.0.0.1:{gcs_port}")
        try:
            await asyncio.to_thread(gcs.wait_heartbeat, 20.0)
            gcs.start_heartbeat()
            vehicle.rc.set(SWITCH, ON)  # left on (a restart): must not engage by itself
            options = vehicle_clock_options(tmp_path, url)
            if personality == "px4":  # as systemd starts it again after a crash
                options.restarted = "restarted: the previous run did not end in order"
            flight = Flight(profile, options)
            task = asyncio.create_task(flight.run())
            await wait_for(lambda: idle_events(flight) or task.done(), 60.0)
            assert not task.done(), task.result().reason
            await asyncio.sleep(IDLE_S)
            assert not vehicle.ap.armed and not task.done()
            assert vehicle.stats.setpoints_received == 0  # idle: nothing streamed
            assert "off, then on" in idle_events(flight)[0]
            # what the ground station is told (the mock routes it there)
            told = flight.session.ground_station.sent_texts
            assert told[-1].startswith("pilot: ") and "waiting for" in told[-1], told
            assert ("restarted after a crash" in told[-1]) == (personality == "px4")
            if personality == "px4":
                vehicle.rc.set(SWITCH, OFF)
                await asyncio.sleep(0.5)
                vehicle.rc.set(SWITCH, ON)
            else:
                await asyncio.to_thread(ground_station_command, gcs, 1)
            height = lambda: vehicle.plant.state.position_enu_m[2] - vehicle.ap.home_enu_m[2]  # noqa: E731
            await wait_for(
                lambda: (flight.supervisor.flying and height() > 1.0) or task.done(), 60.0
            )
            assert not task.done(), task.result().reason
            if personality == "px4":
                await asyncio.to_thread(ground_station_command, gcs, 0)
            else:
                await asyncio.to_thread(rc_override, gcs, ON)
                await asyncio.sleep(0.3)
                await asyncio.to_thread(rc_override, gcs, OFF)
            result = await asyncio.wait_for(task, 30.0)
            await asyncio.to_thread(gcs.listen, 2.0)
            in_hold = gcs.mode_is_hold(personality)
        finally:
            gcs.close()
        armed, height_m, pump = vehicle.ap.armed, height(), vehicle.ap.pump_flow_demand_lpm()
    assert result.outcome is Outcome.HANDED_BACK, result.reason
    assert result.exit_code == 4
    expected = "ground station's abort" if personality == "px4" else f"RC{SWITCH} switched off"
    assert result.reason.startswith("pilot abort: ") and expected in result.reason
    # handed back in the air, in Hold
    assert in_hold and armed and height_m > 0.8, (in_hold, gcs.modes, armed, height_m)
    assert pump == 0.0
    kinds = [e["kind"] for e in result.summary["events"]]
    texts = " | ".join(e["text"] for e in result.summary["events"] if e["kind"] == "pilot")
    assert "engaged: " in texts and kinds.index("pilot") < kinds.index("engaged"), texts
    assert ("restart" in kinds) == (personality == "px4")
    # the command went through the autopilot to us (its COMMAND_ACK: test_pilot_command)
    commands = [e["text"] for e in result.summary["events"] if e["kind"] == "pilot_command"]
    expected_command = "abort taken" if personality == "px4" else "engage taken"
    assert any(expected_command in text for text in commands), commands
    checks = {c["name"]: c for c in result.summary["checks"]}
    switch = checks["engage switch"]
    assert switch["ok"] and switch["detail"].startswith(f"RC{SWITCH} 1900 us (on;"), switch
