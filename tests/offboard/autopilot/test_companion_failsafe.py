"""What the ArduPilot pre-flight check wants of the companion-loss failsafe (pure)."""

from __future__ import annotations

import pytest

from offboard.autopilot import PrepareReport
from offboard.autopilot.companion_failsafe import (
    CompanionLossPolicy,
    check_companion_failsafe,
    companion_failsafe_verdicts,
)

# ArduCopter 4.7-dev SITL with its defaults (read from its parameter list)
FIRMWARE_DEFAULTS = {
    "MAV_GCS_SYSID": 255.0,
    "FS_GCS_ENABLE": 0.0,
    "FS_GCS_TIMEOUT": 5.0,
    "FS_OPTIONS": 16.0,
}
CONFIGURED = {
    "MAV_GCS_SYSID": 1.0,
    "FS_GCS_ENABLE": 7.0,
    "FS_GCS_TIMEOUT": 1.0,
    "FS_OPTIONS": 24.0,
}


def verdicts(values, **policy):
    policy.setdefault("system_id", 1)
    result = companion_failsafe_verdicts(values, CompanionLossPolicy(**policy), "MAV_GCS_SYSID")
    return {v.name: v for v in result}


def test_firmware_defaults_leave_the_vehicle_drifting_and_every_gap_is_named():
    found = verdicts(FIRMWARE_DEFAULTS)
    failing = {name for name, v in found.items() if not v.ok}
    assert failing == {"MAV_GCS_SYSID", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS"}
    enable = found["FS_GCS_ENABLE"]
    assert enable.wanted == 7
    assert enable.describe().startswith("0, want 7: disabled")
    assert found["MAV_GCS_SYSID"].describe().startswith("255, want 1:")
    assert found["FS_GCS_TIMEOUT"].wanted == 1.0
    # bit 4 is already set by default: only bit 3 is added
    assert found["FS_OPTIONS"].wanted == 24


def test_the_shipped_configuration_passes():
    assert all(v.ok for v in verdicts(CONFIGURED).values())


@pytest.mark.parametrize(("action", "code"), [("hold", 7), ("land", 5), ("return", 1)])
def test_the_wanted_action_follows_the_profile(action, code):
    found = verdicts({**CONFIGURED, "FS_GCS_ENABLE": float(code)}, action=action)
    assert found["FS_GCS_ENABLE"].ok
    other = 5 if code != 5 else 7
    found = verdicts({**CONFIGURED, "FS_GCS_ENABLE": float(other)}, action=action)
    assert not found["FS_GCS_ENABLE"].ok and found["FS_GCS_ENABLE"].wanted == code


def test_the_failsafe_must_be_keyed_to_our_own_system_id():
    assert not verdicts(CONFIGURED, system_id=2)["MAV_GCS_SYSID"].ok
    assert verdicts({**CONFIGURED, "MAV_GCS_SYSID": 2.0}, system_id=2)["MAV_GCS_SYSID"].ok
    # the ground-station default id would let a GCS's HEARTBEAT hide our loss
    found = verdicts({**CONFIGURED, "MAV_GCS_SYSID": 255.0}, system_id=255)
    assert not found["MAV_GCS_SYSID"].ok
    assert "ground-station default" in found["MAV_GCS_SYSID"].why


def test_the_timeout_is_bounded_by_the_profile_and_by_our_heartbeat_rate():
    policy = CompanionLossPolicy(system_id=1, timeout_s=1.0)
    assert policy.heartbeat_period_s == pytest.approx(0.2)
    assert not verdicts({**CONFIGURED, "FS_GCS_TIMEOUT": 1.5})["FS_GCS_TIMEOUT"].ok
    assert verdicts({**CONFIGURED, "FS_GCS_TIMEOUT": 0.6})["FS_GCS_TIMEOUT"].ok
    too_short = verdicts({**CONFIGURED, "FS_GCS_TIMEOUT": 0.5})["FS_GCS_TIMEOUT"]
    assert not too_short.ok and "could trip it" in too_short.why
    # a slower profile keeps the 1 Hz HEARTBEAT
    assert CompanionLossPolicy(system_id=1, timeout_s=5.0).heartbeat_period_s == 1.0


def test_fs_options_needs_both_continue_bits_and_keeps_the_others():
    assert not verdicts({**CONFIGURED, "FS_OPTIONS": 8.0})["FS_OPTIONS"].ok
    found = verdicts({**CONFIGURED, "FS_OPTIONS": 1.0})["FS_OPTIONS"]
    assert not found.ok and found.wanted == 25
    assert verdicts({**CONFIGURED, "FS_OPTIONS": 57.0})["FS_OPTIONS"].ok


def test_an_unreadable_parameter_is_a_failure_not_a_pass():
    found = verdicts({**CONFIGURED, "FS_GCS_ENABLE": None})
    assert not found["FS_GCS_ENABLE"].ok
    assert found["FS_GCS_ENABLE"].describe().startswith("not readable")


class FakeLink:
    """Parameters in a dict; records the writes and the HEARTBEAT period at each."""

    def __init__(self, params: dict[str, float]) -> None:
        self.params = dict(params)
        self.writes: list[tuple[str, float, float]] = []
        self.heartbeat_period_s = 1.0

    async def read_param(self, name, retries=None):
        return self.params.get(name)

    async def set_param(self, name, value, integer=True):
        self.writes.append((name, value, self.heartbeat_period_s))
        self.params[name] = float(int(value)) if integer else float(value)
        return self.params[name]


async def test_a_profile_that_may_not_set_refuses_and_writes_nothing():
    link = FakeLink(FIRMWARE_DEFAULTS)
    report = PrepareReport()
    await check_companion_failsafe(link, CompanionLossPolicy(system_id=1), report)
    assert not link.writes
    refused = {c.name: c.detail for c in report.refused}
    assert set(refused) == {"MAV_GCS_SYSID", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS"}
    assert all(d.endswith("(or allow autopilot.set_companion_failsafe)") for d in refused.values())


async def test_a_sim_profile_sets_the_failsafe_with_fast_heartbeats_and_the_switch_last():
    link = FakeLink(FIRMWARE_DEFAULTS)
    report = PrepareReport()
    await check_companion_failsafe(link, CompanionLossPolicy(system_id=1, may_set=True), report)
    assert not report.refused
    assert [name for name, _, _ in link.writes] == [
        "FS_GCS_TIMEOUT",
        "FS_OPTIONS",
        "MAV_GCS_SYSID",
        "FS_GCS_ENABLE",
    ]
    assert all(period == pytest.approx(0.2) for _, _, period in link.writes)
    assert {k: link.params[k] for k in CONFIGURED} == CONFIGURED


async def test_firmware_before_4_7_is_read_through_sysid_mygcs():
    old = {**CONFIGURED, "SYSID_MYGCS": 1.0}
    del old["MAV_GCS_SYSID"]
    report = PrepareReport()
    await check_companion_failsafe(FakeLink(old), CompanionLossPolicy(system_id=1), report)
    assert not report.refused
    assert "SYSID_MYGCS" in {c.name for c in report.checks}
