"""Hand-back and pump-off are asked again until acknowledged or seen obeyed."""

from __future__ import annotations

from offboard.app.critical import until_confirmed
from offboard.autopilot import CommandResult
from offboard.wire import PX4


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _attempts(results, clock=None, on_attempt=None):
    calls = []

    async def attempt():
        calls.append(1)
        if clock is not None:
            clock.t += 2.0  # each unanswered attempt costs its ACK timeouts
        if on_attempt is not None:
            on_attempt(len(calls))
        return results[min(len(calls), len(results)) - 1]

    return attempt, calls


async def test_lost_acks_are_retried_until_one_arrives():
    clock = FakeClock()
    attempt, calls = _attempts([CommandResult.TIMEOUT] * 3 + [CommandResult.ACCEPTED], clock=clock)
    result, attempts = await until_confirmed(attempt, lambda: False, 10.0, clock)
    assert result is CommandResult.ACCEPTED and attempts == 4 == len(calls)


async def test_the_vehicle_seen_in_the_mode_counts_as_done_without_an_ack():
    seen = {"mode": "OFFBOARD"}

    def switch(n):
        if n == 2:
            seen["mode"] = "AUTO.LAND"

    attempt, _calls = _attempts([CommandResult.TIMEOUT], on_attempt=switch)
    result, attempts = await until_confirmed(
        attempt, lambda: seen["mode"] in PX4.hand_back_modes["land"], 10.0, FakeClock()
    )
    assert result is CommandResult.ACCEPTED and attempts == 2


async def test_gives_up_after_its_patience_and_says_so():
    clock = FakeClock()
    attempt, _calls = _attempts([CommandResult.TIMEOUT], clock=clock)
    result, attempts = await until_confirmed(attempt, lambda: False, 10.0, clock)
    assert result is CommandResult.TIMEOUT and attempts == 5


async def test_a_denial_is_final():
    attempt, _calls = _attempts([CommandResult.DENIED])
    result, attempts = await until_confirmed(attempt, lambda: False, 10.0, FakeClock())
    assert result is CommandResult.DENIED and attempts == 1


async def test_already_in_the_mode_sends_nothing():
    attempt, calls = _attempts([CommandResult.TIMEOUT])
    result, attempts = await until_confirmed(attempt, lambda: True, 10.0, FakeClock())
    assert result is CommandResult.ACCEPTED and attempts == 0 and not calls
