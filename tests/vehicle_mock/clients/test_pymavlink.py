"""pymavlink's own ``mavutil`` connection (blocking, run in a worker thread) flies both
personalities by hand over UDP, including ArduPilot's thrust-as-climb-rate and both
stream-loss failsafes."""

from __future__ import annotations

import asyncio
import time

import pytest
from pymavlink import mavutil

from tests.vehicle_mock.conftest import FAST_PROFILE, free_udp_port
from vehicle_mock.profile import LinkSettings, load_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

SPEEDUP = 4.0


async def _vehicle(autopilot: str, port: int):
    profile, _ = load_profile(FAST_PROFILE)
    vehicle = MockVehicle(autopilot, profile)
    runner = VehicleRunner(vehicle, speedup=SPEEDUP)
    await runner.open_links([LinkSettings(url=f"udpout://127.0.0.1:{port}", mode="onboard")])
    return vehicle, runner, asyncio.create_task(runner.run())


def _connect(port: int):
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    assert link.wait_heartbeat(timeout=5) is not None
    return link


def _command(link, command: int, *params: float) -> int:
    """COMMAND_LONG with a GCS's retries (a busy reader thread may lose a datagram)."""
    values = [*params] + [0.0] * (7 - len(params))
    for confirmation in range(3):
        link.mav.command_long_send(link.target_system, 1, command, confirmation, *values)
        ack = link.recv_match(
            type="COMMAND_ACK",
            blocking=True,
            timeout=1.5,
            condition=f"COMMAND_ACK.command=={command}",
        )
        if ack is not None:
            return ack.result
    raise AssertionError(f"no ack for {command}")


def _attitude(link, thrust: float, type_mask: int = 7) -> None:
    link.mav.set_attitude_target_send(
        0, link.target_system, 1, type_mask, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust
    )


def _stream(link, thrust: float | None, sim_seconds: float):
    """For ``sim_seconds`` of the vehicle's own clock (``time_boot_ms``, so a loaded
    host only slows the test down), send setpoints every 50 ms of sim time (none
    if ``thrust`` is None); return the newest LOCAL_POSITION_NED."""
    last = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
    end_ms = last.time_boot_ms + sim_seconds * 1000.0
    next_send_ms = last.time_boot_ms
    give_up = time.monotonic() + 60.0
    while last.time_boot_ms < end_ms and time.monotonic() < give_up:
        if thrust is not None and last.time_boot_ms >= next_send_ms:
            _attitude(link, thrust)
            next_send_ms = last.time_boot_ms + 50
        msg = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        last = msg or last
    return last


def _wait_mode(link, custom_mode: int, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        beat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if beat is not None and beat.custom_mode == custom_mode:
            return True
    return False


def _ardupilot_flight(port: int) -> dict:
    link = _connect(port)
    link.mav.request_data_stream_send(
        link.target_system, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1
    )
    _stream(link, None, 1.2)  # past the pre-arm delay
    out = {"guided": _command(link, 176, 1, 4)}
    out["arm"] = _command(link, 400, 1)
    out["takeoff"] = _command(link, 22, 0, 0, 0, 0, 0, 0, 5.0)
    _stream(link, None, 8.0)
    hold = _stream(link, 0.5, 2.0)
    out["z_hold_start"] = hold.z
    hold = _stream(link, 0.5, 2.0)
    out["z_hold_end"], out["vz_hold"] = hold.z, hold.vz
    climb = _stream(link, 0.9, 3.0)  # (0.9 - 0.5) * 2 * 2.5 m/s = 2.0 m/s up
    out["vz_climb"] = climb.vz
    # GUID_TIMEOUT: stream stops, after 3 s the vehicle levels and holds altitude
    out["vz_after_timeout"] = _stream(link, None, 5.0).vz
    beat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    out["mode_after_timeout"] = beat.custom_mode
    link.close()
    return out


def _px4_flight(port: int) -> dict:
    link = _connect(port)
    _stream(link, None, 1.2)
    _stream(link, 0.5, 1.5)
    out = {"offboard": _command(link, 176, 1, 6, 0), "arm": _command(link, 400, 1)}
    climb = _stream(link, 0.5, 2.0)  # 0.5 > this vehicle's hover fraction: climbs
    out["vz_climb"] = climb.vz
    _stream(link, 0.36, 1.0)
    # COM_OF_LOSS_T = 1 s, COM_OBL_RC_ACT default 0: POSCTL in the heartbeat
    out["failsafe_mode_seen"] = _wait_mode(link, 0x00030000, 10.0)
    text = link.recv_match(type="STATUSTEXT", blocking=True, timeout=1)
    out["text"] = text.text if text else ""
    out["vz_after"] = _stream(link, None, 1.0).vz
    link.close()
    return out


async def test_ardupilot_by_hand_thrust_is_climb_rate_and_guid_timeout():
    port = free_udp_port()
    _, runner, task = await _vehicle("ardupilot", port)
    try:
        out = await asyncio.to_thread(_ardupilot_flight, port)
    finally:
        runner.stop()
        await task
        await runner.close()
    assert out["guided"] == out["arm"] == out["takeoff"] == 0
    assert out["z_hold_start"] == pytest.approx(-5.0, abs=0.4)  # NED: 5 m up
    assert out["z_hold_end"] == pytest.approx(out["z_hold_start"], abs=0.3)
    assert abs(out["vz_hold"]) < 0.2
    assert out["vz_climb"] == pytest.approx(-2.0, abs=0.25)  # NED down is positive
    assert abs(out["vz_after_timeout"]) < 0.3
    assert out["mode_after_timeout"] == 4  # still GUIDED


async def test_px4_by_hand_offboard_then_stream_loss_failsafe():
    port = free_udp_port()
    vehicle, runner, task = await _vehicle("px4", port)
    try:
        out = await asyncio.to_thread(_px4_flight, port)
    finally:
        runner.stop()
        await task
        await runner.close()
    assert out["offboard"] == 0 and out["arm"] == 0
    assert out["vz_climb"] < -1.0
    assert out["failsafe_mode_seen"]
    assert vehicle.ap.failsafe_active
    # no RC: "POSCTL" is an emergency descent, the climb has been turned round
    assert out["vz_after"] > -1.0
