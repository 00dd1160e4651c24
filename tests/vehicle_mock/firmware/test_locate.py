"""Finding the SITL firmware and refusing to start it outside a private network."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from offboard.configuration import ConfigError
from vehicle_mock.firmware import locate


def _fake_build(root: Path, autopilot: str) -> Path:
    for relative in locate.REQUIRED[autopilot]:
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("#!/bin/sh\n")
    binary = root / locate.REQUIRED[autopilot][0]
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    return root


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_explicit_directory_wins_over_the_environment(tmp_path, monkeypatch, autopilot):
    build = _fake_build(tmp_path / "mine", autopilot)
    monkeypatch.setenv(locate.ENV_VARS[autopilot], str(tmp_path / "elsewhere"))
    assert locate.find_firmware(autopilot, build).root == build.resolve()


def test_environment_variable_names_the_build(tmp_path, monkeypatch):
    build = _fake_build(tmp_path / "px4", "px4")
    monkeypatch.setenv("SPRAYER_PX4_SITL", str(build))
    assert locate.find_firmware("px4").binary == build.resolve() / "bin" / "px4"


def test_a_sitl_folder_holding_the_default_build_name_is_accepted(tmp_path):
    _fake_build(tmp_path / "sitl" / locate.DEFAULT_DIRS["ardupilot"], "ardupilot")
    found = locate.find_firmware("ardupilot", tmp_path / "sitl")
    assert found.ardupilot_defaults.name == "copter.parm"


def test_missing_firmware_is_one_error_naming_the_variable_and_the_path(tmp_path, monkeypatch):
    monkeypatch.setenv("SPRAYER_ARDUPILOT_SITL", str(tmp_path / "nothing"))
    with pytest.raises(ConfigError) as error:
        locate.find_firmware("ardupilot")
    text = str(error.value)
    assert "SPRAYER_ARDUPILOT_SITL" in text
    assert str(tmp_path / "nothing") in text
    assert locate.firmware_missing_reason("ardupilot") == text


def test_a_binary_that_cannot_run_is_refused(tmp_path):
    build = _fake_build(tmp_path / "px4", "px4")
    (build / "bin" / "px4").chmod(0o444)
    if os.access(build / "bin" / "px4", os.X_OK):  # root may execute anything executable
        pytest.skip("the file system grants execute regardless of the mode")
    with pytest.raises(ConfigError, match="not executable"):
        locate.find_firmware("px4", build)


def test_unknown_autopilot_is_refused():
    with pytest.raises(ConfigError, match="px4 or ardupilot"):
        locate.find_firmware("betaflight")


def test_isolation_requires_loopback_alone(monkeypatch):
    monkeypatch.setattr(locate, "network_interfaces", lambda: ["lo", "eth0"])
    assert not locate.isolated_network()
    assert "eth0" in (locate.isolation_missing_reason() or "")
    with pytest.raises(ConfigError, match="unshare -n"):
        locate.require_isolated_network()


def test_interfaces_are_read_from_this_namespace():
    names = locate.network_interfaces()
    assert "lo" in names


def test_vehicle_mock_with_missing_firmware_exits_2_naming_it(tmp_path, capsys):
    from vehicle_mock.firmware.cli import run_firmware

    code = run_firmware("px4", tmp_path / "no-build", "configs/mock/sprayer-30kg", 19, None)
    assert code == 2
    assert str(tmp_path / "no-build") in capsys.readouterr().err
