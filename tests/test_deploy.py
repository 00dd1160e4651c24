"""deploy/: the systemd unit is well-formed and its ExecStart is a command offboard takes;
the udev rule gives the port the unit binds to, in the group the unit joins."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.app.service_state import MARKER
from offboard.cli import main
from offboard.profile import load_profile

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "deploy" / "offboard.service"
RULES = REPO / "deploy" / "99-autopilot.rules"
INSTALLED_PROFILES = "/etc/offboard/"  # where the unit's profile is installed from configs/


def unit_entries() -> dict[str, list[tuple[str, str]]]:
    """Section -> (key, value) in order; repeated keys kept (Environment=)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for number, raw in enumerate(UNIT.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
            continue
        assert current is not None and "=" in line, f"line {number}: {raw!r}"
        key, _, value = line.partition("=")
        current.append((key.strip(), value.strip()))
    return sections


def value(section: str, key: str) -> str:
    values = [v for k, v in unit_entries()[section] if k == key]
    assert len(values) == 1, f"[{section}] {key}: {values}"
    return values[0]


def exec_start_args() -> list[str]:
    return shlex.split(value("Service", "ExecStart"))


def test_the_unit_parses_and_keeps_the_service_safe():
    sections = unit_entries()
    assert set(sections) == {"Unit", "Service", "Install"}
    assert value("Service", "AmbientCapabilities") == "CAP_SYS_NICE"
    assert value("Service", "CapabilityBoundingSet") == "CAP_SYS_NICE"
    assert value("Service", "StandardOutput") == "journal"
    assert value("Service", "Restart") == "on-failure"
    assert "2" in value("Service", "RestartPreventExitStatus").split()  # a bad profile
    # the restart marker survives the service's restarts, not a stop or a reboot
    assert value("Service", "RuntimeDirectoryPreserve") == "restart"
    args = exec_start_args()
    assert args[args.index("--state-dir") + 1] == "${RUNTIME_DIRECTORY}"
    assert "--i-am-clear-of-the-vehicle" not in args and "--dry-run" not in args


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verifies_the_unit(tmp_path):
    # the installed binary is this environment's; everything else as shipped
    offboard = Path(sys.executable).with_name("offboard")
    text = UNIT.read_text().replace("/opt/sprayer-offboard/venv/bin/offboard", str(offboard))
    unit = tmp_path / "offboard.service"
    unit.write_text(text)
    result = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    ours = [line for line in result.stderr.splitlines() if "offboard.service" in line]
    assert result.returncode == 0 and not ours, result.stderr


def test_exec_start_is_a_command_offboard_takes(tmp_path, capsys):
    """Run as written (the profile from configs/, the state folder a temporary one): it
    loads, passes every argument check and stops only at the missing serial port."""
    args = exec_start_args()[1:]
    profile_at = args.index("--profile") + 1
    installed = args[profile_at]
    assert installed.startswith(INSTALLED_PROFILES)
    shipped = REPO / "configs" / installed.removeprefix(INSTALLED_PROFILES)
    profile = load_profile(shipped)
    assert profile.is_field and profile.engage.source != "none"
    args[profile_at] = str(shipped)
    state = tmp_path / "run"
    args = [a.replace("${RUNTIME_DIRECTORY}", str(state)) for a in args]
    args[args.index("--record-dir") + 1] = str(tmp_path / "records")
    key = tmp_path / "link.key"
    key.write_text("11" * 32)  # the installed key file stands in for /etc's
    args += ["--set", f"connection.signing.key_file='{key}'"]
    with pytest.raises(SystemExit) as ended:
        main(args)
    output = capsys.readouterr()
    assert ended.value.code == 3, output  # 2 would be a refused argument or profile
    assert "/dev/autopilot" in output.out + output.err
    assert not (state / MARKER).exists()  # an orderly end leaves no restart marker


def test_the_udev_rules_give_the_unit_its_device_and_group():
    device = value("Unit", "BindsTo")
    assert device == "dev-autopilot.device" and value("Unit", "After") == device
    group = value("Service", "SupplementaryGroups")
    url = exec_start_args()[exec_start_args().index("--connect") + 1]
    assert url.startswith("serial:///dev/autopilot:")
    rules = [
        line for line in RULES.read_text().splitlines() if line.strip() and not line.startswith("#")
    ]
    assert rules, "one active rule"
    for rule in rules:
        assert 'SYMLINK+="autopilot"' in rule and 'TAG+="systemd"' in rule, rule
        assert f'GROUP="{group}"' in rule and re.search(r'MODE="0660"', rule), rule
