"""Whole flights against the mock (lockstep) with a full disk and with the signals an
operator's session ends with: the hand-back and the record survive both."""

from __future__ import annotations

import asyncio
import json
import os
import signal

import pytest

from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.app.results import RECORD_INCOMPLETE_EXIT_CODE
from offboard.mavlink import MavlinkEndpoint, TlogWriter
from offboard.profile import HoverMission
from tests.offboard.faults.disk import FullDisk
from tests.offboard.mock_harness import SHORT_PASS, running_mock, sim_profile, wait_for

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

HOVER = HoverMission(position_enu_m=(0.0, 0.0, 1.5), duration_s=3.0)


def _options(tmp_path, url, **kw) -> FlightOptions:
    defaults = {"install_signal_handlers": False}
    defaults.update(kw)
    return FlightOptions(
        clock="vehicle", record_dir=tmp_path / "records", console=False, connect_url=url,
        **defaults,
    )  # fmt: skip


async def test_a_disk_that_fills_mid_flight_costs_the_rows_not_the_flight(tmp_path):
    profile = sim_profile("px4", mission={"kind": "hover", "hover": HOVER})
    csv_disk = FullDisk(budget_bytes=150_000)
    tlog_disk = FullDisk(budget_bytes=200_000, fail=("flight.tlog",))

    async def open_endpoint(url, **kwargs):
        path = kwargs.pop("tlog")
        kwargs["tlog"] = None if path is None else TlogWriter(path, opener=tlog_disk)
        return await MavlinkEndpoint.open(url, **kwargs)

    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        flight = Flight(
            profile, _options(tmp_path, url), open_endpoint=open_endpoint,
            open_record_file=csv_disk,
        )  # fmt: skip
        result = await flight.run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert not armed
    assert csv_disk.errors >= 1 and tlog_disk.errors >= 1
    assert result.exit_code == RECORD_INCOMPLETE_EXIT_CODE
    summary = json.loads((result.record_dir / "summary.json").read_text())
    problems = " ".join(summary["record"]["problems"])
    assert "recording stopped" in problems and "tlog stopped" in problems
    assert summary["record"]["rows_written"] > 0
    assert summary["files"]["report"] == "report.png"
    assert (result.record_dir / "report.png").stat().st_size > 10_000


async def test_sighup_then_two_ctrl_c_hand_back_and_keep_the_whole_record(tmp_path):
    profile = sim_profile("px4", mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        flight = Flight(profile, _options(tmp_path, url, install_signal_handlers=True))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 4.0, timeout_s=60.0)
        for sig in (signal.SIGHUP, signal.SIGINT, signal.SIGINT):
            os.kill(os.getpid(), sig)
            await asyncio.sleep(0)
        result = await task
        await wait_for(lambda: vehicle.ap.mode.name == "AUTO.LOITER", timeout_s=10.0)
        airborne = vehicle.plant.state.position_enu_m[2] > 1.0
        pump_flow = vehicle.plant.state.pump_flow_lpm
    assert result.outcome is Outcome.HANDED_BACK and "SIGHUP" in result.reason
    assert result.exit_code == Outcome.HANDED_BACK.exit_code
    assert airborne and pump_flow < 1e-6
    assert flight.signals_received == ["SIGHUP", "SIGINT", "SIGINT"]
    summary = json.loads((result.record_dir / "summary.json").read_text())
    assert summary["files"]["report"] == "report.png"
    assert (result.record_dir / "report.png").is_file()
    assert (result.record_dir / "flight.csv").stat().st_size > 10_000
    assert summary["record"]["problems"] == []
