"""The ``vehicle-mock`` command: config errors exit 2 with one line; a run talks
MAVLink on the configured link and writes its statistics."""

from __future__ import annotations

import asyncio
import json
import sys

import pytest

from offboard.mavlink import MavlinkEndpoint
from offboard.mavlink import mavlink_dialect as mav

CLI = [sys.executable, "-m", "vehicle_mock.cli"]


async def _run(*args: str, timeout_s: float = 30.0):
    process = await asyncio.create_subprocess_exec(
        *CLI, *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    out, err = await asyncio.wait_for(process.communicate(), timeout_s)
    return process.returncode, out.decode(), err.decode()


async def test_missing_profile_is_one_line_exit_2():
    code, _, err = await _run("--autopilot", "px4", "--profile", "no-such-vehicle")
    assert code == 2
    assert "no-such-vehicle" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


async def test_invalid_profile_field_names_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('vehicle = "configs/vehicles/sprayer-30kg.toml"\n[sim]\nphysics_hz = -5\n')
    code, _, err = await _run("--autopilot", "px4", "--profile", str(bad))
    assert code == 2 and "sim.physics_hz" in err and "Traceback" not in err


async def test_bad_link_url_exit_2(tmp_path):
    code, _, err = await _run(
        "--autopilot",
        "px4",
        "--profile",
        "fast-test",
        "--no-default-links",
        "--link",
        "udpin://:14540",
        "--params-file",
        str(tmp_path / "p.json"),
    )
    assert code == 2 and "connection url" in err and "Traceback" not in err


@pytest.mark.slow
async def test_run_talks_mavlink_and_writes_stats(tmp_path):
    gcs = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    port = gcs.local_address[1]
    stats = tmp_path / "stats.json"
    params = tmp_path / "params.json"
    try:
        run = asyncio.create_task(
            _run(
                "--autopilot",
                "ardupilot",
                "--profile",
                "fast-test",
                "--sysid",
                "7",
                "--no-default-links",
                "--link",
                f"udpout://127.0.0.1:{port}",
                "--duration",
                "6",
                "--speedup",
                "3",
                "--params-file",
                str(params),
                "--stats-json",
                str(stats),
                "--tlog",
                str(tmp_path / "run.tlog"),
            )
        )
        beat = await gcs.recv_match("HEARTBEAT", timeout_s=20)
        assert beat.get_srcSystem() == 7 and beat.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        gcs.send(
            mav.MAVLink_param_set_message(7, 1, b"GUID_OPTIONS", 8.0, mav.MAV_PARAM_TYPE_INT32)
        )
        echo = await gcs.recv_match("PARAM_VALUE", timeout_s=5)
        assert echo.param_id == "GUID_OPTIONS" and echo.param_value == 8.0
        code, _, err = await run
    finally:
        await gcs.close()
    assert code == 0, err
    data = json.loads(stats.read_text())
    assert data["autopilot"] == "ardupilot" and data["sysid"] == 7
    assert abs(data["sim_time_s"] - 6.0) < 0.05
    # the parameter survived the run in the parameter file
    assert json.loads(params.read_text())["GUID_OPTIONS"] == 8.0
    assert (tmp_path / "run.tlog").stat().st_size > 0


async def test_bad_signing_key_exit_2(tmp_path):
    code, _, err = await _run(
        "--autopilot",
        "px4",
        "--profile",
        "fast-test",
        "--signing-key",
        "abcd",
        "--params-file",
        str(tmp_path / "p.json"),
    )
    assert code == 2 and "--signing-key" in err and "Traceback" not in err
