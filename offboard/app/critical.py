"""The commands that end a flight (hand-back, pump off), asked until they take.

A flood on the link may eat COMMAND_ACKs: each is asked again until the autopilot
acknowledges it or is seen obeying, for ``CRITICAL_COMMAND_PATIENCE_S``.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable

from offboard.autopilot import AutopilotDriver, CommandResult

CRITICAL_COMMAND_PATIENCE_S = 10.0


async def until_confirmed(
    attempt: Callable[[], Awaitable[CommandResult]],
    observed: Callable[[], bool],
    patience_s: float = CRITICAL_COMMAND_PATIENCE_S,
    clock: Callable[[], float] = time.monotonic,
) -> tuple[CommandResult, int]:
    """Run ``attempt`` until it is acknowledged or ``observed()`` holds, within ``patience_s``.

    Returns the last result (ACCEPTED when the vehicle was seen obeying without an
    ACK) and how many attempts it took.
    """
    started = clock()
    attempts = 0
    result = CommandResult.TIMEOUT
    while True:
        if observed():
            return CommandResult.ACCEPTED, attempts
        attempts += 1
        result = await attempt()
        if result.ok or observed():
            return (result if result.ok else CommandResult.ACCEPTED), attempts
        if result in (CommandResult.DENIED, CommandResult.UNSUPPORTED):
            return result, attempts  # asking again will not change the answer
        if clock() - started >= patience_s:
            return result, attempts
        await asyncio.sleep(0.05)  # a refusal that comes back at once must not spin


async def hand_back_until_confirmed(
    driver: AutopilotDriver, action: str
) -> tuple[CommandResult, int]:
    """Switch the autopilot to the hand-back ``action``'s mode until it is seen there."""
    modes = driver.traits.hand_back_modes[action]
    return await until_confirmed(
        lambda: driver.hand_back(action), lambda: driver.mode_name() in modes
    )


async def pump_off_until_confirmed(
    driver: AutopilotDriver, fraction: float
) -> tuple[CommandResult, int]:
    """Pump off until acknowledged: no pump state on the wire to watch."""
    return await until_confirmed(lambda: driver.pump(False, fraction), lambda: False)
