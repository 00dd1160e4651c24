"""The README's main command on a fresh machine: an empty numba cache costs time, never
a flight.

Each personality flies ``scripts/fly`` three times in a row against one initially
empty ``NUMBA_CACHE_DIR``: the first run compiles the plant and the control laws
(both processes at once, as on a fresh clone whose install step was skipped), the
next two load that cache. Every run must end ``completed`` with exit 0. The spray
pass is shortened (same profile otherwise): the cold-start failures this guards
against happen before and just after take-off, not along the lines.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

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
        r'"control/': f'"{REPO / "configs" / "control"}/',
    }
    for pattern, replacement in replacements.items():
        text, count = re.subn(pattern, replacement, text)
        assert count >= 1, f"{source.name} no longer matches {pattern!r}"
    profile = folder / f"sim-{autopilot}-short.toml"
    profile.write_text(text)
    return profile


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_scripts_fly_completes_three_times_from_an_empty_numba_cache(autopilot, tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    profile = short_pass_profile(autopilot, tmp_path)
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    for attempt in range(1, 4):
        records = tmp_path / f"records-{attempt}"
        command = [str(REPO / "scripts" / "fly"), "--autopilot", autopilot, "--quiet"]
        command += ["--profile", str(profile), "--record-dir", str(records)]
        if attempt == 1:
            # what a fresh clone's first run meets when nothing filled the cache
            environment["SPRAYER_SKIP_KERNEL_CACHE"] = "1"
        else:
            environment.pop("SPRAYER_SKIP_KERNEL_CACHE", None)
        run = subprocess.run(
            command, cwd=REPO, env=environment, capture_output=True, text=True, timeout=600
        )
        output = run.stdout + run.stderr
        assert run.returncode == 0, f"run {attempt} exited {run.returncode}:\n{output[-3000:]}"
        assert "completed: landed and disarmed" in output, f"run {attempt}:\n{output[-3000:]}"
        assert any(cache.rglob("*.nbi")), "numba wrote no cache into NUMBA_CACHE_DIR"
