"""MAVProxy (text mode, installed without GUI extras) finds the vehicle, is refused
MAVFTP and loads the full parameter list through the parameter protocol."""

from __future__ import annotations

import asyncio
import re
import shutil
import sys
from pathlib import Path

import pytest

from tests.vehicle_mock.conftest import FAST_PROFILE, free_udp_port
from vehicle_mock.profile import LinkSettings, load_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
pytestmark = [
    pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed"),
    pytest.mark.slow,
]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_mavproxy_loads_the_parameter_list(tmp_path, autopilot):
    port = free_udp_port()
    profile, _ = load_profile(FAST_PROFILE)
    vehicle = MockVehicle(autopilot, profile)
    runner = VehicleRunner(vehicle, speedup=1.0)
    await runner.open_links([LinkSettings(url=f"udpout://127.0.0.1:{port}")])
    task = asyncio.create_task(runner.run())
    process = await asyncio.create_subprocess_exec(
        MAVPROXY,
        f"--master=udpin:127.0.0.1:{port}",
        "--non-interactive",
        f"--state-basedir={tmp_path}",
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
        cwd=tmp_path,
    )
    lines: list[str] = []
    try:
        count = None

        async def read_until_loaded():
            nonlocal count
            while True:
                raw = await process.stdout.readline()
                if not raw:
                    return
                line = raw.decode(errors="replace").strip()
                lines.append(line)
                match = re.search(r"Received (\d+) parameters", line)
                if match:
                    count = int(match.group(1))
                    return

        await asyncio.wait_for(read_until_loaded(), 30)
        assert count == len(vehicle.ap.params.names), "\n".join(lines)
        assert any("Detected vehicle 1:1" in line for line in lines)
        assert vehicle.stats.handler_errors == 0
        # MAVProxy asked by MAVFTP first and fell back to PARAM_REQUEST_LIST
        by_type = vehicle.links[0].endpoint.stats.by_type
        assert by_type.get("FILE_TRANSFER_PROTOCOL", 0) >= 1
        assert by_type.get("PARAM_REQUEST_LIST", 0) >= 1
        await asyncio.sleep(0.5)
        saved = (tmp_path / "mav.parm").read_text()
        key = "SYS_AUTOSTART" if autopilot == "px4" else "GUID_TIMEOUT"
        value = "10040" if autopilot == "px4" else "3.0"
        assert re.search(rf"^{key}\s+{re.escape(value)}", saved, re.MULTILINE), saved
    finally:
        if process.returncode is None:
            process.terminate()
            try:
                await asyncio.wait_for(process.wait(), 5)
            except TimeoutError:
                process.kill()
                await process.wait()
        runner.stop()
        await asyncio.wait_for(task, 5)
        await runner.close()
