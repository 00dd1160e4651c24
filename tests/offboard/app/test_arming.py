"""Engage and arm: a temporarily rejected mode change is asked again within the patience."""

from __future__ import annotations

import pytest

from offboard.app.arming import EngageRefused, engage_and_arm, engage_with_patience
from offboard.autopilot import ArduPilotDriver, CommandResult, Px4Driver
from offboard.autopilot.telemetry import HeartbeatInfo
from offboard.profile import FlightConfig

R = CommandResult


class FakeClock:
    """Simulated seconds: ``sleep`` advances them, nothing waits."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    async def sleep(self, seconds: float) -> None:
        self.t += seconds


class FakeDecoder:
    def __init__(self) -> None:
        self.heartbeat: HeartbeatInfo | None = None
        self.prearm_ok: bool | None = None


def scripted(kind, engage_answers, arm_answers=(), decoder=None):
    """A real driver class whose engage()/arm() answer from a script."""
    driver = kind.__new__(kind)
    engage_answers, arm_answers = list(engage_answers), list(arm_answers)
    driver.engage_calls = 0
    driver.engaged = False

    async def engage():
        driver.engage_calls += 1
        answer = engage_answers.pop(0) if engage_answers else R.ACCEPTED
        driver.engaged = driver.engaged or answer.ok
        return answer

    async def arm(arm=True):
        answer = arm_answers.pop(0) if arm_answers else R.ACCEPTED
        if answer.ok and decoder is not None:
            decoder.heartbeat = _heartbeat(armed=True)
        return answer

    driver.engage = engage
    driver.arm = arm
    driver.is_engaged = lambda: driver.engaged
    return driver


def _heartbeat(armed: bool) -> HeartbeatInfo:
    return HeartbeatInfo(
        autopilot=12,
        vehicle_type=2,
        base_mode=128 if armed else 0,
        custom_mode=0x60000,
        system_status=4,
        system_id=1,
        component_id=1,
        received_s=0.0,
        vehicle_time_s=0.0,
    )


@pytest.mark.parametrize(
    ("kind", "transient"),
    [(Px4Driver, R.TEMPORARILY_REJECTED), (ArduPilotDriver, R.FAILED), (Px4Driver, R.TIMEOUT)],
)
async def test_a_transient_refusal_is_asked_again_until_accepted(kind, transient):
    clock = FakeClock()
    driver = scripted(kind, [transient] * 4)
    attempts = await engage_with_patience(driver, 10.0, clock=clock, sleep=clock.sleep)
    assert attempts == 5 and driver.engage_calls == 5
    assert clock.t < 10.0


async def test_the_refusal_names_the_last_answer_once_the_patience_is_spent():
    clock = FakeClock()
    driver = scripted(Px4Driver, [R.TEMPORARILY_REJECTED] * 100)
    with pytest.raises(EngageRefused, match=r"mode change refused \(temporarily_rejected\)"):
        await engage_with_patience(driver, 10.0, clock=clock, sleep=clock.sleep)
    assert clock.t >= 9.5  # it used (about) all of its patience, not one answer
    assert driver.engage_calls >= 19


@pytest.mark.parametrize(
    ("kind", "final"),
    [(Px4Driver, R.DENIED), (Px4Driver, R.UNSUPPORTED), (Px4Driver, R.FAILED)],
)
async def test_a_final_refusal_is_not_retried(kind, final):
    clock = FakeClock()
    driver = scripted(kind, [final])
    with pytest.raises(EngageRefused, match=final.value):
        await engage_with_patience(driver, 10.0, clock=clock, sleep=clock.sleep)
    assert driver.engage_calls == 1


async def test_engage_then_arm_with_the_stream_running():
    clock = FakeClock()
    decoder = FakeDecoder()
    driver = scripted(Px4Driver, [R.TEMPORARILY_REJECTED], [R.TEMPORARILY_REJECTED], decoder)
    await engage_and_arm(driver, decoder, FlightConfig(), 10.0, clock=clock, sleep=clock.sleep)
    assert driver.engage_calls == 2
    assert decoder.heartbeat is not None and decoder.heartbeat.armed


async def test_arming_refusal_beyond_its_timeout_names_the_answer():
    clock = FakeClock()
    decoder = FakeDecoder()
    driver = scripted(Px4Driver, [], [R.DENIED] * 1000, decoder)
    with pytest.raises(EngageRefused, match=r"arming refused \(denied\)"):
        await engage_and_arm(
            driver, decoder, FlightConfig(arm_timeout_s=5.0), 10.0, clock=clock, sleep=clock.sleep
        )
