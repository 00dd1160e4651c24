"""The runner compiles the plant (or loads numba's cache) before it opens a link or
starts its clock: a cold cache costs start-up time, never a first tick that stalls
for seconds while a client counts its pre-stream."""

from __future__ import annotations

import numpy as np

from offboard.mavlink import MavlinkEndpoint
from tests.vehicle_mock.conftest import FAST_PROFILE, FakeEndpoint
from vehicle_mock.profile import LinkSettings, load_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle


def _vehicle() -> MockVehicle:
    profile, _ = load_profile(FAST_PROFILE)
    return MockVehicle("px4", profile)


async def test_the_plant_is_compiled_before_the_first_link_opens(monkeypatch):
    vehicle = _vehicle()
    events: list[str] = []
    monkeypatch.setattr(vehicle, "warm_up", lambda: events.append("warm up"))

    async def open_endpoint(url, **kwargs):
        events.append(f"open {url}")
        return FakeEndpoint()

    monkeypatch.setattr(MavlinkEndpoint, "open", open_endpoint)
    runner = VehicleRunner(vehicle)
    links = [
        LinkSettings(url="udpout://127.0.0.1:14550", mode="normal"),
        LinkSettings(url="udpout://127.0.0.1:14540", mode="onboard"),
    ]
    await runner.open_links(links)
    await runner.open_links(links[:1])
    assert events == [
        "warm up",
        "open udpout://127.0.0.1:14550",
        "open udpout://127.0.0.1:14540",
        "open udpout://127.0.0.1:14550",
    ]
    assert runner.warm_up_s is not None and runner.warm_up_s >= 0.0


async def test_the_plant_is_compiled_before_the_clock_starts(monkeypatch):
    vehicle = _vehicle()
    events: list[str] = []
    monkeypatch.setattr(vehicle, "warm_up", lambda: events.append("warm up"))
    advance = vehicle.advance

    def advance_and_note(duration_s=None):
        events.append("tick")
        advance(duration_s)

    monkeypatch.setattr(vehicle, "advance", advance_and_note)
    runner = VehicleRunner(vehicle, speedup=50.0)
    await runner.run(duration_s=3 * vehicle.tick_s)
    assert events[0] == "warm up" and events.count("warm up") == 1
    assert events[1:] == ["tick"] * 3


def test_warming_up_leaves_the_vehicle_where_it_was():
    warmed, cold = _vehicle(), _vehicle()
    VehicleRunner(warmed).warm_up()
    assert warmed.t_s == cold.t_s == 0.0
    for _ in range(50):
        warmed.advance()
        cold.advance()
    np.testing.assert_array_equal(
        warmed.plant.state.position_enu_m, cold.plant.state.position_enu_m
    )
    np.testing.assert_array_equal(
        warmed.ap.estimate.velocity_enu_mps, cold.ap.estimate.velocity_enu_mps
    )
