"""Pre-flight verdicts: what refuses on a field profile, what a dry run says, why no
autopilot was heard."""

from __future__ import annotations

import asyncio
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from offboard.app.preflight import connect_driver, publish_checks, tank_check
from offboard.autopilot import PreflightRefused, PrepareReport
from offboard.profile import apply_overrides, load_profile

REPO = Path(__file__).resolve().parents[3]


class Recorder:
    def __init__(self) -> None:
        self.summary: dict[str, Any] = {}
        self.events: list[str] = []

    def event(self, t_s: float, kind: str, text: str) -> None:
        self.events.append(f"{kind}: {text}")

    def check_writable(self) -> str | None:
        return None


class GroundStation:
    def __init__(self) -> None:
        self.events: list[tuple[str, str]] = []

    def event(self, kind: str, text: str) -> None:
        self.events.append((kind, text))


def _report(findings_refuse: bool, waived: frozenset[str] = frozenset()) -> PrepareReport:
    report = PrepareReport(findings_refuse=findings_refuse, waived=waived)
    report.add("telemetry", True, "position [0, 0, 0] m ENU")
    report.add("tank", False, "no fuel_status reading in 5 s", fatal=False)
    report.add("GPS", False, "SYS_STATUS: GPS not healthy", fatal=False)
    return report


def test_on_a_simulation_profile_findings_fly_and_the_verdict_names_them():
    report = _report(findings_refuse=False)
    assert report.refused == []
    assert report.verdict() == (
        "checks passed with 2 findings: tank: no fuel_status reading in 5 s; "
        "GPS: SYS_STATUS: GPS not healthy"
    )


def test_on_a_field_profile_every_failed_check_refuses_unless_waived():
    report = _report(findings_refuse=True, waived=frozenset({"tank"}))
    assert [c.name for c in report.refused] == ["GPS"]
    with pytest.raises(PreflightRefused, match="GPS: SYS_STATUS: GPS not healthy"):
        publish_checks(report, Recorder(), GroundStation(), "PX4")

    waived_all = _report(findings_refuse=True, waived=frozenset({"tank", "GPS"}))
    recorder = Recorder()
    publish_checks(waived_all, recorder, GroundStation(), "PX4")
    assert recorder.summary["checks_verdict"].startswith("checks passed with 2 waived findings:")
    assert "all checks passed" not in recorder.summary["checks_verdict"]


def test_a_waiver_never_lifts_a_check_that_refuses_everywhere():
    report = PrepareReport(findings_refuse=True, waived=frozenset({"COM_OBL_RC_ACT"}))
    report.add("COM_OBL_RC_ACT", False, "6 (6/7 refused)")
    assert [c.name for c in report.refused] == ["COM_OBL_RC_ACT"]


def test_all_checks_passed_only_when_none_failed():
    report = PrepareReport(findings_refuse=True)
    report.add("telemetry", True, "position [0, 0, 0] m ENU")
    recorder = Recorder()
    publish_checks(report, recorder, GroundStation(), "PX4")
    assert recorder.summary["checks_verdict"] == "all checks passed"


@pytest.mark.parametrize(
    ("volume_l", "ok"),
    [(None, False), (8.0, True), (0.0, True), (16.3, True), (17.0, False), (-2.0, False)],
)
def test_a_silent_or_implausible_tank_is_a_failed_check(volume_l, ok):
    report = PrepareReport(findings_refuse=True)
    tank_check(report, "fuel_status", 5.0, 16.0, volume_l)
    (check,) = report.checks
    assert check.name == "tank" and check.ok is ok
    # a field profile refuses it (unless preflight.waive names "tank")
    assert bool(report.refused) is (not ok)


def test_a_nan_tank_reading_is_implausible():
    report = PrepareReport()
    tank_check(report, "battery", 5.0, 16.0, float("nan"))
    assert not report.checks[0].ok and "outside 0..16 L" in report.checks[0].detail


class SilentLink:
    """A link that never hears a HEARTBEAT; its endpoint dropped unsigned frames."""

    def __init__(self, unsigned_rejected: dict[int, int]) -> None:
        self.autopilot_heartbeat = asyncio.Event()
        self.endpoint = SimpleNamespace(stats=SimpleNamespace(unsigned_rejected=unsigned_rejected))


async def test_no_heartbeat_with_unsigned_frames_dropped_says_the_autopilot_does_not_sign():
    profile = apply_overrides(
        load_profile(REPO / "configs" / "sim-px4"), ["connection.connect_timeout_s=0.2"]
    )
    link: Any = SilentLink({1: 23, 42: 2})
    with pytest.raises(PreflightRefused) as refused:
        await connect_driver(link, profile, "serial:///dev/ttyTHS1:921600", False)
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith("no autopilot HEARTBEAT on serial:///dev/ttyTHS1:921600 within")
    assert "23 unsigned frames from system 1 dropped: this autopilot does not sign" in message
    assert "connection.signing.enabled = false" in message


async def test_no_heartbeat_and_nothing_dropped_is_just_silence():
    profile = apply_overrides(
        load_profile(REPO / "configs" / "sim-px4"), ["connection.connect_timeout_s=0.2"]
    )
    link: Any = SilentLink({})
    with pytest.raises(PreflightRefused) as refused:
        await connect_driver(link, profile, "udp:127.0.0.1:14550", False)
    assert "unsigned" not in str(refused.value)
