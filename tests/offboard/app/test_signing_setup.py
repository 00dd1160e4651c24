"""``offboard signing``: the key file (mode 0600, never silently replaced), and the key
set on the mock's ArduPilot over MAVLink with both ends then signing."""

from __future__ import annotations

import stat

import pytest

from offboard.app.signing_setup import SigningRefused, read_key, set_key_on_autopilot, write_key
from offboard.cli import main
from offboard.mavlink import MavlinkEndpoint, SigningConfig
from tests.offboard.mock_harness import running_mock


def test_key_file_is_private_and_not_replaced_without_force(tmp_path):
    path = tmp_path / "keys" / "link.key"
    key = write_key(path)
    assert len(key) == 32 and read_key(path) == key
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(path.read_text().strip()) == 64
    with pytest.raises(FileExistsError):
        write_key(path)
    assert read_key(path) == key  # untouched
    replaced = write_key(path, force=True)
    assert replaced != key and read_key(path) == replaced
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_cli_refuses_an_existing_key_file(tmp_path, capsys):
    path = tmp_path / "link.key"
    with pytest.raises(SystemExit) as first:
        main(["signing", "--key-file", str(path)])
    assert first.value.code in (0, None) and path.is_file()
    key = path.read_text()
    with pytest.raises(SystemExit) as second:
        main(["signing", "--key-file", str(path)])
    assert second.value.code == 2
    assert "exists; --force replaces it" in capsys.readouterr().err
    assert path.read_text() == key


async def test_sets_the_key_on_ardupilot_and_both_ends_sign(tmp_path):
    key = write_key(tmp_path / "link.key")
    async with running_mock("ardupilot", tmp_path, lockstep=False) as (vehicle, _runner, url):
        result = await set_key_on_autopilot(url, key, timeout_s=10.0)
        assert result.autopilot_system == 1 and "signed HEARTBEAT" in result.proof
        assert vehicle.signing.key == key
        # afterwards the vehicle signs for anyone with the key and ignores the unsigned
        signed = await MavlinkEndpoint.open(
            url, source_system=1, source_component=191, signing=SigningConfig(key)
        )
        try:
            heartbeat = await signed.recv_match("HEARTBEAT", timeout_s=5.0)
            assert heartbeat is not None and heartbeat.get_signed()
        finally:
            await signed.close()
        assert vehicle.stats.handler_errors == 0


@pytest.mark.parametrize("personality", ["px4", "armed ardupilot"])
async def test_refused_by_px4_and_while_armed(personality, tmp_path):
    key = write_key(tmp_path / "link.key")
    mock = "px4" if personality == "px4" else "ardupilot"
    async with running_mock(mock, tmp_path, lockstep=False) as (vehicle, _runner, url):
        if personality != "px4":
            vehicle.ap.armed = True  # its HEARTBEAT says armed; nothing flies in this test
        with pytest.raises(SigningRefused, match=r"PX4 does not sign|armed") as refused:
            await set_key_on_autopilot(url, key, timeout_s=10.0)
        assert vehicle.signing.key is None
    assert ("PX4" in str(refused.value)) == (personality == "px4")
