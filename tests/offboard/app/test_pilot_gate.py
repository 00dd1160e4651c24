"""The pilot's engage and abort: the RC switch and the ground station's command."""

from __future__ import annotations

import math

import pytest

from offboard.app.pilot_gate import GCS_ABORT, GCS_ENGAGE, PilotGate, PilotInput, Verdict
from offboard.configuration import ConfigError
from offboard.profile import EngageConfig, apply_overrides, load_profile
from tests.offboard.mock_harness import REPO

OFF, MIDDLE, ON = 1000, 1500, 1900


def rc(gate: PilotGate, t: float, pwm: int | None, age_s: float = 0.05) -> Verdict:
    return gate.update(PilotInput(t, pwm, age_s if pwm is not None else math.inf)).verdict


def gcs(gate: PilotGate, t: float, request: int, pwm: int | None = None) -> Verdict:
    age = 0.05 if pwm is not None else math.inf
    return gate.update(PilotInput(t, pwm, age, request)).verdict


def test_no_switch_engages_at_once_and_never_aborts():
    gate = PilotGate(EngageConfig())
    assert rc(gate, 0.0, None) is Verdict.ENGAGE
    assert rc(gate, 0.1, OFF) is Verdict.ENGAGED
    assert gcs(gate, 0.2, GCS_ABORT) is Verdict.ENGAGED  # nobody named the GCS


def test_switch_seen_off_then_on_engages_and_off_aborts():
    gate = PilotGate(EngageConfig(source="rc", rc_channel=7))
    assert rc(gate, 0.0, None) is Verdict.WAIT
    assert rc(gate, 0.1, OFF) is Verdict.WAIT
    assert rc(gate, 0.2, MIDDLE) is Verdict.WAIT  # between the thresholds: nothing
    decision = gate.update(PilotInput(0.3, ON, 0.05))
    assert decision.verdict is Verdict.ENGAGE and "RC7" in decision.reason
    assert rc(gate, 0.4, MIDDLE) is Verdict.ENGAGED  # hysteresis: not yet off
    decision = gate.update(PilotInput(0.5, OFF, 0.05))
    assert decision.verdict is Verdict.ABORT and "switched off" in decision.reason
    assert rc(gate, 0.6, ON) is Verdict.ABORT  # an abort is final for this flight


def test_a_switch_already_on_never_engages_until_cycled():
    """After a restart the switch may still be on: the process comes back idle."""
    gate = PilotGate(EngageConfig(source="rc"))
    for t in range(20):
        assert rc(gate, t * 0.1, ON) is Verdict.WAIT
    assert "off, then on" in gate.update(PilotInput(2.0, ON, 0.05)).reason
    assert rc(gate, 2.1, OFF) is Verdict.WAIT
    assert rc(gate, 2.2, ON) is Verdict.ENGAGE


def test_stale_rc_neither_engages_nor_counts_as_off():
    gate = PilotGate(EngageConfig(source="rc", rc_timeout_s=1.0))
    assert rc(gate, 0.0, OFF, age_s=1.5) is Verdict.WAIT  # too old to be the switch now
    assert rc(gate, 0.1, ON) is Verdict.WAIT  # off was never seen fresh
    assert rc(gate, 0.2, OFF) is Verdict.WAIT
    assert rc(gate, 0.3, ON, age_s=1.5) is Verdict.WAIT


def test_engaged_by_the_switch_a_silent_rc_aborts():
    gate = PilotGate(EngageConfig(source="rc", rc_timeout_s=1.0))
    rc(gate, 0.0, OFF)
    assert rc(gate, 0.1, ON) is Verdict.ENGAGE
    assert rc(gate, 1.0, ON, age_s=0.9) is Verdict.ENGAGED
    decision = gate.update(PilotInput(1.2, ON, 1.1))
    assert decision.verdict is Verdict.ABORT and "cannot be read" in decision.reason


def test_ground_station_engages_and_aborts():
    gate = PilotGate(EngageConfig(source="gcs"))
    assert rc(gate, 0.0, ON) is Verdict.WAIT  # the switch is not named
    assert gcs(gate, 0.1, GCS_ABORT) is Verdict.WAIT  # nothing to abort yet
    assert gcs(gate, 0.2, GCS_ENGAGE) is Verdict.ENGAGE
    assert rc(gate, 0.3, OFF) is Verdict.ENGAGED
    assert rc(gate, 5.0, None) is Verdict.ENGAGED  # no RC at all is fine for the GCS
    decision = gate.update(PilotInput(5.1, None, math.inf, GCS_ABORT))
    assert decision.verdict is Verdict.ABORT and "ground station" in decision.reason


def test_rc_or_gcs_a_gcs_engage_with_the_switch_off_is_not_aborted_until_it_moves():
    gate = PilotGate(EngageConfig(source="rc_or_gcs"))
    assert rc(gate, 0.0, OFF) is Verdict.WAIT
    assert gcs(gate, 0.1, GCS_ENGAGE, OFF) is Verdict.ENGAGE
    assert rc(gate, 0.2, OFF) is Verdict.ENGAGED  # lying off: no edge
    assert rc(gate, 0.3, None) is Verdict.ENGAGED  # the GCS engaged: RC loss is not ours
    assert rc(gate, 0.4, ON) is Verdict.ENGAGED
    assert rc(gate, 0.5, OFF) is Verdict.ABORT


def test_waiting_gives_up_after_wait_s():
    gate = PilotGate(EngageConfig(source="gcs", wait_s=10.0))
    assert rc(gate, 100.0, None) is Verdict.WAIT
    assert rc(gate, 109.9, None) is Verdict.WAIT
    decision = gate.update(PilotInput(110.1))
    assert decision.verdict is Verdict.GIVE_UP and "10 s" in decision.reason


def test_thresholds_must_leave_a_gap():
    profile = load_profile(REPO / "configs" / "sim-px4")
    with pytest.raises(ConfigError, match=r"engage\.rc_abort_pwm"):
        apply_overrides(profile, ["engage.source=rc", "engage.rc_abort_pwm=1800"])
    with pytest.raises(ConfigError, match=r"engage\.source"):
        apply_overrides(profile, ["engage.source=switch"])
    assert apply_overrides(profile, ["engage.source=rc"]).engage.uses_rc
