"""The ``offboard`` command line end to end: one-line config errors, and a dry
run against a ``vehicle-mock`` process over a signed MAVLink 2 link."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.offboard.mock_harness import REPO, free_udp_port

KEY_HEX = "5a" * 32


def run_offboard(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "offboard.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, "COLUMNS": "200"},
    )


def write_profile(tmp_path: Path, key_file: Path, connect_timeout_s: float = 15.0) -> Path:
    text = (REPO / "configs" / "sim-px4.toml").read_text()
    gains = REPO / "configs" / "gains"
    text = text.replace('= "gains/', f'= "{gains}/')  # the profile is moved away
    text = text.replace(
        'url = "udp:127.0.0.1:14550"',
        f'url = "udp:127.0.0.1:14550"\nconnect_timeout_s = {connect_timeout_s}',
    )
    text += f'\n[connection.signing]\nenabled = true\nkey_file = "{key_file}"\n'
    path = tmp_path / "signed-px4.toml"
    path.write_text(text)
    return path


@contextlib.contextmanager
def mock_process(
    personality: str,
    tmp_path: Path,
    profile: str = "fast-test",
    params: dict | None = None,
    signing: bool = True,
) -> Iterator[str]:
    """``vehicle-mock`` on a free port, signing with KEY_HEX unless ``signing`` is False;
    ``params`` written to its parameter store first (the rest at their defaults). Yields
    offboard's URL."""
    port = free_udp_port()
    params_file = tmp_path / f"{personality}-params.json"
    params_file.write_text(json.dumps(params or {}))
    process = subprocess.Popen(
        [
            sys.executable, "-m", "vehicle_mock.cli", "--autopilot", personality,
            "--profile", str(REPO / "configs" / "mock" / profile),
            "--no-default-links", "--link", f"udpout://127.0.0.1:{port}",
            "--params-file", str(params_file), "--quiet",
            *(["--signing-key", KEY_HEX] if signing else []),
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        # not a pipe: nobody reads it, and a full pipe would stop the vehicle mid-test
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield f"udpin://127.0.0.1:{port}"
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture
def signed_mock(tmp_path):
    with mock_process("px4", tmp_path) as url:
        yield url


def test_bad_profile_is_one_line_naming_the_field_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n[control]\nrate_hz = 5000\n")
    result = run_offboard("--profile", str(bad))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "control.rate_hz" in lines[0]
    assert "Traceback" not in result.stderr


def test_bad_connection_url_exit_2(tmp_path):
    result = run_offboard("--profile", "configs/sim-px4", "--connect", "carrier-pigeon:1")
    assert result.returncode == 2 and "--connect" in result.stderr


@pytest.mark.parametrize(
    "overrides",
    [["flight.arming=offboard"], ["flight.takeoff=offboard"]],
)
def test_a_field_profile_that_arms_or_takes_off_by_itself_needs_the_operators_word(overrides):
    sets = [arg for item in overrides for arg in ("--set", item)]
    result = run_offboard("--profile", "configs/field-px4", *sets, "--quiet")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "--i-am-clear-of-the-vehicle" in lines[0]
    assert f"{overrides[0].replace('=', ' = ')}" in lines[0].replace("'", "")


def test_the_operators_word_lets_a_field_profile_arm():
    """With the flag the flight goes on to the link (here: nobody there, exit 3)."""
    port = free_udp_port()
    result = run_offboard(
        "--profile", "configs/field-px4", "--set", "flight.arming=offboard",
        "--set", "connection.connect_timeout_s=0.5", "--connect", f"udp:127.0.0.1:{port}",
        "--i-am-clear-of-the-vehicle", "--quiet", "--record-dir", "/nonexistent/records",
    )  # fmt: skip
    assert "--i-am-clear-of-the-vehicle" not in result.stderr
    assert result.returncode == 3, result.stdout + result.stderr
    assert "no autopilot HEARTBEAT" in result.stdout + result.stderr


@pytest.mark.slow
def test_signed_dry_run_against_the_mock(tmp_path, signed_mock):
    key = tmp_path / "key.hex"
    key.write_text(KEY_HEX)
    profile = write_profile(tmp_path, key)
    result = run_offboard(
        "--profile", str(profile), "--connect", signed_mock, "--dry-run", "--quiet",
        "--record-dir", str(tmp_path / "records"),
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "dry_run_ok" in result.stdout
    assert "flight record in" in result.stdout
    # the control law is compiled before the link opens, and the time is told
    assert result.stdout.index("control kernels ready in") < result.stdout.index("dry_run_ok")


@pytest.mark.slow
def test_wrong_signing_key_hears_no_autopilot(tmp_path, signed_mock):
    key = tmp_path / "key.hex"
    key.write_text("33" * 32)
    profile = write_profile(tmp_path, key, connect_timeout_s=3.0)
    result = run_offboard(
        "--profile", str(profile), "--connect", signed_mock, "--dry-run", "--quiet",
        "--record-dir", str(tmp_path / "records"),
    )  # fmt: skip
    assert result.returncode == 3
    assert "no autopilot HEARTBEAT" in result.stdout


# what docs/field-guide.md has the user set on an ArduCopter before the first flight
# (the field profile may not set them itself)
FIELD_ARDUPILOT_PARAMS = {
    "GUID_OPTIONS": 8,
    "MAV_GCS_SYSID": 1,
    "FS_GCS_ENABLE": 7,
    "FS_GCS_TIMEOUT": 0.5,
    "FS_OPTIONS": 24,
}
FIELD_PARAMS = {"px4": {}, "ardupilot": FIELD_ARDUPILOT_PARAMS}


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_field_profile_on_the_simulators_port_passes_a_dry_run(personality, tmp_path):
    """configs/field-<personality> as shipped, but for its connection (the serial port
    becomes the simulator's, the signing key a test key), checks out against the mock's
    30 kg sprayer set up as the field guide says; PX4 v1.16 does not sign, nor does its
    mock here. A field profile refuses any failed check: every one passes."""
    key = tmp_path / "key.hex"
    key.write_text(KEY_HEX)
    signs = personality == "ardupilot"
    params = FIELD_PARAMS[personality]
    with mock_process(personality, tmp_path, "sprayer-30kg", params, signing=signs) as url:
        text = (REPO / "configs" / f"field-{personality}.toml").read_text()
        connection = {
            'url = "serial:///dev/ttyTHS1:921600"': f'url = "{url}"',
            # the profile is moved away from configs/, where its gains are
            '= "gains/': f'= "{REPO / "configs" / "gains"}/',
        }
        if signs:
            connection['key_file = "/etc/sprayer/mavlink-signing.key"'] = f'key_file = "{key}"'
        for field, simulator in connection.items():
            assert field in text, field
            text = text.replace(field, simulator)
        profile = tmp_path / f"field-{personality}.toml"
        profile.write_text(text)
        result = run_offboard(
            "--profile", str(profile), "--dry-run", "--quiet",
            "--record-dir", str(tmp_path / "records"),
        )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "dry_run_ok: all checks passed; not armed (dry run)" in result.stdout
    assert "refused" not in result.stdout


def test_a_dry_run_with_a_finding_never_says_all_checks_passed(tmp_path):
    """A simulation profile flies with a failed check that does not refuse, and says so."""
    with mock_process("px4", tmp_path, signing=False) as url:
        result = run_offboard(
            "--profile", "configs/sim-px4", "--connect", url, "--dry-run", "--quiet",
            "--set", "tank.fuel_status_id=9", "--set", "tank.reading_timeout_s=1",
            "--record-dir", str(tmp_path / "records"),
        )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "all checks passed" not in result.stdout
    assert (
        "dry_run_ok: checks passed with 1 finding: tank: no fuel_status reading in 1 s; "
        "not armed (dry run)" in result.stdout
    )
