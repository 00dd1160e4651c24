"""``offboard --connect URL`` with no profile: identify, pick, say so, fly; and every
shipped simulation profile passes ``--dry-run`` on the mock's matching personality."""

from __future__ import annotations

import subprocess
import sys

import pytest

from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.profile import load_profile
from tests.offboard.mock_harness import REPO, free_udp_port, running_mock
from tests.offboard.test_cli import run_offboard

# two 10 m lines at 4 m/s: every phase of the spray pass in a few seconds of flight
SHORT = [
    "--set", "mission.spray_pass.width_m=5",
    "--set", "mission.spray_pass.length_m=10",
    "--set", "mission.spray_pass.speed_mps=4",
    "--set", "mission.spray_pass.hold_s=1",
]  # fmt: skip
STACK = {"px4": "PX4 1.16.0", "ardupilot": "ArduPilot 4.7.0-dev"}
SITL_QUAD = {"px4": "sim-px4-sih", "ardupilot": "sim-ardupilot-quad"}


@pytest.fixture(params=["px4", "ardupilot"])
def lockstep_mock(request, tmp_path):
    """The vehicle-mock command in lockstep (sim time advances with our setpoints)."""
    port = free_udp_port()
    process = subprocess.Popen(
        [
            sys.executable, "-m", "vehicle_mock.cli", "--autopilot", request.param,
            "--profile", str(REPO / "configs" / "mock" / "fast-test"), "--lockstep",
            "--no-default-links", "--onboard-link", f"udpout://127.0.0.1:{port}",
            "--params-file", str(tmp_path / "params.json"), "--wipe-params", "--quiet",
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield request.param, f"udpin://127.0.0.1:{port}"
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.mark.slow
def test_bare_command_names_what_it_flies_and_completes(lockstep_mock, tmp_path):
    personality, url = lockstep_mock
    result = run_offboard(
        "--connect", url, "--clock", "vehicle", "--quiet",
        "--record-dir", str(tmp_path / "rec"), *SHORT,
        timeout_s=120.0,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    first = result.stdout.splitlines()[0]
    # stack, version, profile and the vehicle's sizing, on the first line
    assert first.startswith(f"offboard: {STACK[personality]} (vehicle mock), system 1;"), first
    assert f"profile sim-{personality}: 18 kg dry, 16 L tank" in first, first
    assert "completed: landed and disarmed" in result.stdout
    records = list((tmp_path / "rec").iterdir())
    assert [r.name.endswith(f"-sim-{personality}") for r in records] == [True]
    report = run_offboard("report", str(records[0]), "--no-png", timeout_s=60.0)
    assert report.returncode == 0, report.stderr
    assert f"autopilot {personality} {STACK[personality].split()[1]}" in report.stdout
    assert "mission.spray_pass.length_m" not in report.stdout  # one record: no comparison


def test_profile_option_still_overrides_the_pick(lockstep_mock, tmp_path):
    personality, url = lockstep_mock
    result = run_offboard(
        "--connect", url, "--profile", f"configs/{SITL_QUAD[personality]}",
        "--dry-run", "--quiet", "--record-dir", str(tmp_path / "rec"), timeout_s=120.0,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    first = result.stdout.splitlines()[0]
    assert first.startswith(f"offboard: profile {SITL_QUAD[personality]}:"), first
    assert ("1 kg dry" if personality == "px4" else "3 kg dry") in first, first
    assert "no tank, mass fixed without reading" in first, first


def test_no_autopilot_is_refused_with_exit_3_naming_the_wait(tmp_path):
    result = run_offboard(
        "--connect", f"udpin://127.0.0.1:{free_udp_port()}", "--dry-run", "--quiet",
        "--set", "connection.connect_timeout_s=2", timeout_s=60.0,
    )  # fmt: skip
    assert result.returncode == 3
    assert "no autopilot HEARTBEAT" in result.stderr and "within 2 s" in result.stderr


def test_a_bad_override_is_exit_2_naming_the_field(tmp_path):
    result = run_offboard(
        "--connect", f"udpin://127.0.0.1:{free_udp_port()}", "--profile", "configs/sim-px4",
        "--set", "mission.spray_pass.lenght_m=10", timeout_s=60.0,
    )  # fmt: skip
    assert result.returncode == 2
    assert "mission.spray_pass.lenght_m: unknown key" in result.stderr


@pytest.mark.parametrize(
    ("name", "personality"),
    [
        ("sim-px4", "px4"),
        ("sim-ardupilot", "ardupilot"),
        ("sim-px4-sih", "px4"),
        ("sim-ardupilot-quad", "ardupilot"),
    ],
)
async def test_every_simulation_profile_passes_a_dry_run_on_the_mock(name, personality, tmp_path):
    profile = load_profile(REPO / "configs" / name)
    async with running_mock(personality, tmp_path, lockstep=False) as (vehicle, _runner, url):
        options = FlightOptions(
            connect_url=url,
            dry_run=True,
            record_dir=tmp_path / "records",
            console=False,
            install_signal_handlers=False,
        )
        result = await Flight(profile, options).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.DRY_RUN_OK, result.reason
    assert result.exit_code == 0
    assert not armed
    assert result.summary["autopilot_identity"]["stack"] == personality
    refused = [c for c in result.summary["checks"] if not c["ok"] and c["fatal"]]
    assert refused == []
