"""Link quality is a failsafe input: loss and round trip measured, sustained excess acted on."""

from __future__ import annotations

import asyncio
import math

import pytest

from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.autopilot.link import LinkMonitor, LinkQuality
from tests.offboard.faults.relay import UdpRelay
from tests.offboard.mock_harness import (
    SHORT_PASS,
    free_udp_port,
    running_mock,
    sim_profile,
    wait_for,
)

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier


def test_loss_is_the_share_of_missing_sequence_numbers_over_the_window():
    quality = LinkQuality(window_s=2.0)
    received = lost = 0
    for tick in range(400):  # 100 Hz, every tenth frame lost
        received += 1 if tick % 10 else 0
        lost += 0 if tick % 10 else 1
        quality.count(tick * 0.01, received, lost)
    assert quality.loss_fraction == pytest.approx(0.1, abs=0.01)
    for tick in range(400, 800):  # then clean: the window forgets the old losses
        received += 1
        quality.count(tick * 0.01, received, lost)
    assert quality.loss_fraction == pytest.approx(0.0, abs=0.01)


def test_too_few_frames_give_no_verdict():
    quality = LinkQuality()
    quality.count(0.0, 0, 0)
    quality.count(1.0, 3, 2)
    assert math.isnan(quality.loss_fraction)


def test_round_trip_counts_the_wait_of_an_unanswered_request():
    quality = LinkQuality()
    assert math.isnan(quality.round_trip_s(0.0))  # never answered: the autopilot may not know it
    quality.request_sent(1, 0.0)
    assert quality.reply(1, 0.02)
    assert quality.round_trip_s(0.5) == pytest.approx(0.02)
    quality.request_sent(2, 1.0)
    assert quality.round_trip_s(1.3) == pytest.approx(0.3)  # still waiting
    assert not quality.reply(99, 1.4)  # not ours


def test_the_monitor_acts_only_on_sustained_degradation():
    monitor = LinkMonitor(max_loss=0.2, max_round_trip_s=0.25, persist_s=1.0)
    assert monitor.check(0.0, 0.3, 0.01) is None
    assert monitor.check(0.5, 0.3, 0.01) is None
    assert monitor.check(0.7, 0.05, 0.01) is None  # recovered: the clock starts again
    assert monitor.check(1.0, 0.05, 0.4) is None
    reason = monitor.check(2.1, 0.05, 0.4)
    assert reason is not None and "round trip 400 ms" in reason


async def test_30_percent_loss_and_100_ms_in_the_air_ends_in_a_hand_back(tmp_path):
    profile = sim_profile("px4", mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    companion_port = free_udp_port()
    relay = await UdpRelay.open(companion_port)
    try:
        async with running_mock("px4", tmp_path, port=relay.vehicle_port) as (vehicle, _r, _u):
            options = FlightOptions(
                clock="vehicle", record_dir=tmp_path / "records", console=False,
                install_signal_handlers=False, connect_url=f"udpin://127.0.0.1:{companion_port}",
            )  # fmt: skip
            flight = Flight(profile, options)
            task = asyncio.create_task(flight.run())
            await wait_for(lambda: flight.flight_time_s > 5.0, timeout_s=90.0)
            loop = asyncio.get_running_loop()
            impaired_at = loop.time()
            relay.impair(drop=0.3, delay_s=0.1)
            result = await asyncio.wait_for(task, 60.0)
            ended_after_s = loop.time() - impaired_at
            relay.impair()
            await wait_for(lambda: vehicle.ap.mode.name == "AUTO.LAND", timeout_s=20.0)
    finally:
        relay.close()
    assert result.outcome is Outcome.HANDED_BACK, result.reason
    assert result.reason.startswith("link degraded"), result.reason
    # a few seconds of wall time, not the 36 s the heartbeat check took
    assert ended_after_s < 15.0
    assert relay.dropped > 0
    assert any(e["kind"] == "link_quality" for e in result.summary["events"])
