"""The README's main command on a fresh machine: an empty numba cache costs time, never
a flight.

Each personality flies ``scripts/fly`` twice in a row against one initially empty
``NUMBA_CACHE_DIR``: the first run compiles the plant and the control laws (both
processes at once, as on a fresh clone whose install step was skipped), the rerun
loads the cache that run wrote. Both runs must end ``completed`` with exit 0. The
spray pass is shortened (same profile otherwise): the cold-start failures this
guards against happen before and just after take-off, not along the lines.
"""

from __future__ import annotations

import concurrent.futures
import os
import re
from pathlib import Path

import pytest

from tests.offboard.mock_harness import free_udp_port
from vehicle_mock.firmware.launch import run_in_own_group

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def short_pass_profile(autopilot: str, folder: Path) -> Path:
    """``configs/sim-<autopilot>.toml`` with a 2-line, 10 m spray pass."""
    source = REPO / "configs" / f"sim-{autopilot}.toml"
    text = source.read_text()
    replacements = {
        r"(?m)^width_m = .*$": "width_m = 5.0",
        r"(?m)^length_m = .*$": "length_m = 10.0",
        # the profile's relative paths resolve against its own folder
        r'"gains/': f'"{REPO / "configs" / "gains"}/',
    }
    for pattern, replacement in replacements.items():
        text, count = re.subn(pattern, replacement, text)
        assert count >= 1, f"{source.name} no longer matches {pattern!r}"
    profile = folder / f"sim-{autopilot}-short.toml"
    profile.write_text(text)
    return profile


def fly_twice(autopilot: str, folder: Path, port: int) -> list[str]:
    """``scripts/fly`` twice in a row against one initially empty numba cache: cold,
    then warm; what went wrong, run by run (empty: both completed)."""
    cache = folder / "numba-cache"
    cache.mkdir(parents=True)
    profile = short_pass_profile(autopilot, folder)
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    problems = []
    for attempt in range(1, 3):
        records = folder / f"records-{attempt}"
        command = [str(REPO / "scripts" / "fly"), "--autopilot", autopilot, "--quiet"]
        command += ["--profile", str(profile), "--record-dir", str(records)]
        command += ["--port", str(port)]
        if attempt == 1:
            # what a fresh clone's first run meets when nothing filled the cache
            environment["SPRAYER_SKIP_KERNEL_CACHE"] = "1"
        else:
            environment.pop("SPRAYER_SKIP_KERNEL_CACHE", None)
        # scripts/fly starts the mock and offboard as its children: the whole group goes
        returncode, output = run_in_own_group(
            command, folder / f"fly-{attempt}.log", 600, REPO, environment
        )
        if returncode is None:
            output = f"timed out after 600 s\n{output}"
        if returncode != 0 or "completed: landed and disarmed" not in output:
            problems.append(f"{autopilot} run {attempt} exited {returncode}:\n{output[-3000:]}")
        if not any(cache.rglob("*.nbi")):
            problems.append(f"{autopilot} run {attempt}: numba wrote no cache into NUMBA_CACHE_DIR")
    return problems


def test_scripts_fly_completes_cold_then_warm_from_an_empty_numba_cache(tmp_path):
    # both personalities at once, each on its own port and cache: the same flights in
    # about half the time on two cores (lockstep keeps each deterministic)
    ports = {"px4": free_udp_port(), "ardupilot": free_udp_port()}
    while ports["ardupilot"] == ports["px4"]:
        ports["ardupilot"] = free_udp_port()
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {
            autopilot: pool.submit(fly_twice, autopilot, tmp_path / autopilot, port)
            for autopilot, port in ports.items()
        }
        problems = [p for future in futures.values() for p in future.result()]
    assert not problems, "\n\n".join(problems)
