"""Real ArduCopter SITL: ``offboard signing`` makes the key, sets it with SETUP_SIGNING on
the companion's port (SERIAL2) and both ends then sign; and again with the key kept, after
the firmware rebooted with it stored (its signing clock then runs ahead of ours).

No physics is flown (``--model quad``, nothing armed). Skipped without the firmware or
outside a private network namespace (SITL binds 0.0.0.0).
"""

from __future__ import annotations

import contextlib
import socket
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from vehicle_mock.firmware.locate import find_firmware

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

INSTANCE = 27  # SITL's own ports (SERIAL0 TCP 5760 + 10 x I) apart from the other tests'


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextlib.contextmanager
def arducopter(workdir: Path, port: int) -> Iterator[subprocess.Popen[bytes]]:
    firmware = find_firmware("ardupilot")
    command = [
        str(firmware.binary), "--model", "quad", "--speedup", "1",
        "--defaults", str(firmware.ardupilot_defaults),
        f"-I{INSTANCE}", "--serial0", "tcp:0", "--serial2", f"udpclient:127.0.0.1:{port}",
    ]  # fmt: skip
    log = (workdir / "sitl.log").open("wb")
    process = subprocess.Popen(command, cwd=workdir, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield process
    finally:
        process.terminate()
        try:
            process.wait(10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5.0)
        log.close()


def offboard_signing(*args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "offboard.cli", "signing", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=60.0, check=False)


def test_offboard_signing_sets_the_key_and_both_ends_sign(ardupilot_available, tmp_path):
    key_file = tmp_path / "keys" / "link.key"
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    with arducopter(tmp_path, port):
        first = offboard_signing("--key-file", str(key_file), "--connect", url, "--timeout", "20")
    assert first.returncode == 0, first.stdout + first.stderr
    assert "both ends sign" in first.stdout
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    key = key_file.read_text()
    # rebooted: the key is in its storage (eeprom.bin), its signing clock ahead of ours
    with arducopter(tmp_path, port):
        kept = offboard_signing(
            "--key-file", str(key_file), "--keep", "--connect", url, "--timeout", "20"
        )
    assert key_file.read_text() == key
    assert kept.returncode == 0, kept.stdout + kept.stderr
    assert "signed HEARTBEAT came back" in kept.stdout
