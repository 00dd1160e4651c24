"""The mock's ArduPilot personality when ``offboard`` dies mid-pass, as the firmware.

The same scenario as the real-firmware test
(tests/vehicle_mock/firmware/test_ardupilot_companion_loss.py), in lockstep:
offboard flies the spray pass in GUIDED_NOGPS and, on a spray line, stops dead
(the mock is stepped on its own from that instant, so not one more message of
offboard's is heard). With the GCS failsafe keyed to offboard's HEARTBEAT the
autopilot brakes and holds; without it, it flies on the last attitude for
``GUID_TIMEOUT``, levels, and coasts away (ArduCopter 4.7 SITL: 18-28 m).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass

import numpy as np
import pytest

from offboard.app.flight import Flight, Outcome
from offboard.missions import SprayPassConfig
from tests.offboard.mock_harness import running_mock, sim_profile, vehicle_clock_options, wait_for

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

BRAKE, GUIDED_NOGPS = 17, 20
PASS = SprayPassConfig(
    width_m=10.0, length_m=30.0, line_spacing_m=5.0, speed_mps=2.5, altitude_m=4.0, hold_s=1.0
)
STEP_S = 0.05


async def fly_until_a_spray_line(vehicle, flight: Flight) -> asyncio.Task:
    task = asyncio.create_task(flight.run())
    start = vehicle.plant.state.position_enu_m.copy()

    def on_a_spray_line() -> bool:
        if task.done():
            raise AssertionError(f"offboard ended first: {task.result().reason}")
        state = vehicle.plant.state
        east, north = state.position_enu_m[:2] - start[:2]
        speed = float(np.hypot(*state.velocity_enu_mps[:2]))
        in_field = 3.0 < east < 27.0 and 0.0 < north < 10.0
        return vehicle.ap.custom_mode == GUIDED_NOGPS and in_field and speed > 0.85 * 2.5

    await wait_for(on_a_spray_line, timeout_s=120.0, poll_s=0.005)
    return task


@dataclass
class Sample:
    t_s: float
    position_enu_m: np.ndarray
    speed_mps: float
    mode: int
    tilt_rad: float


def coast(vehicle, runner, duration_s: float) -> list[Sample]:
    """Stop hearing offboard (the runner stops) and step the mock alone for
    ``duration_s``, sampling the plant's truth every STEP_S."""
    runner.stop()
    track = []
    for _ in range(round(duration_s / STEP_S)):
        vehicle.advance(STEP_S)
        state = vehicle.plant.state
        _w, x, y, _z = state.q_body_to_enu
        track.append(
            Sample(
                vehicle.ap.t_s,
                state.position_enu_m.copy(),
                float(np.hypot(*state.velocity_enu_mps[:2])),
                vehicle.ap.custom_mode,
                math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))),
            )
        )
    return track


def horizontal_m(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.hypot(*(a - b)[:2]))


async def finish(task: asyncio.Task) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def test_killed_offboard_ends_in_brake_held_by_the_mock(tmp_path):
    profile = sim_profile("ardupilot", mission={"kind": "spray_pass", "spray_pass": PASS})
    assert profile.autopilot.set_companion_failsafe
    async with running_mock("ardupilot", tmp_path, liquid_l=0.0) as (vehicle, runner, url):
        task = await fly_until_a_spray_line(
            vehicle, Flight(profile, vehicle_clock_options(tmp_path, url))
        )
        params = vehicle.ap.params
        assert params.int("MAV_GCS_SYSID") == profile.connection.source_system
        assert params.int("FS_GCS_ENABLE") == 7 and params["FS_GCS_TIMEOUT"] == 1.0
        t_kill = vehicle.ap.t_s
        died = vehicle.plant.state.position_enu_m.copy()
        track = coast(vehicle, runner, 45.0)
        await finish(task)
        armed = vehicle.ap.armed
    t_hold = next(s.t_s for s in track if s.mode == BRAKE)
    assert t_hold - t_kill <= 2.0
    stop = next(s for s in track if s.t_s > t_hold and s.speed_mps < 0.2)
    assert horizontal_m(stop.position_enu_m, died) <= 10.0
    window = [s for s in track if stop.t_s <= s.t_s <= stop.t_s + 30.0]
    assert window[-1].t_s - stop.t_s >= 29.9
    assert max(horizontal_m(s.position_enu_m, stop.position_enu_m) for s in window) <= 2.0
    assert all(s.mode == BRAKE for s in track if s.t_s >= t_hold)
    assert armed


async def test_without_the_failsafe_the_mock_levels_and_coasts_away(tmp_path):
    """What ArduCopter 4.7 SITL does: no mode change; after GUID_TIMEOUT level at
    the same altitude, and nothing holds the position."""
    profile = sim_profile(
        "ardupilot",
        mission={"kind": "spray_pass", "spray_pass": PASS},
        autopilot={"set_companion_failsafe": False, "check_failsafe_params": False},
    )
    async with running_mock("ardupilot", tmp_path, liquid_l=0.0) as (vehicle, runner, url):
        task = await fly_until_a_spray_line(
            vehicle, Flight(profile, vehicle_clock_options(tmp_path, url))
        )
        assert vehicle.ap.params.int("FS_GCS_ENABLE") == 0
        t_kill = vehicle.ap.t_s
        died = vehicle.plant.state.position_enu_m.copy()
        guid_timeout_s = vehicle.ap.params["GUID_TIMEOUT"]
        track = coast(vehicle, runner, 30.0)
        await finish(task)
    assert all(s.mode == GUIDED_NOGPS for s in track)
    levelled = [s for s in track if s.t_s >= t_kill + guid_timeout_s + 1.0]
    assert max(s.tilt_rad for s in levelled) < math.radians(1.0)
    assert max(abs(s.position_enu_m[2] - died[2]) for s in levelled) < 1.0
    end = track[-1]
    assert end.t_s - t_kill >= 29.9
    assert horizontal_m(end.position_enu_m, died) > 10.0  # firmware: 18-28 m
    assert end.speed_mps > 0.05  # still creeping


async def test_offboard_refuses_the_mock_without_the_companion_failsafe(tmp_path):
    profile = sim_profile("ardupilot", autopilot={"set_companion_failsafe": False})
    async with running_mock("ardupilot", tmp_path) as (vehicle, _runner, url):
        result = await Flight(profile, vehicle_clock_options(tmp_path, url)).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.REFUSED
    assert "FS_GCS_ENABLE: 0, want 7" in result.reason
    assert "MAV_GCS_SYSID: 255, want 1" in result.reason
    assert not armed
