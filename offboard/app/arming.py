"""Engage (the stack's offboard / guided mode) and arm, as one side task of the flight.

Runs while the setpoint stream keeps going, so a slow or repeated COMMAND_ACK
never pauses it. A mode change the autopilot rejects for the moment (PX4
``TEMPORARILY_REJECTED`` while it is not ready for offboard, ArduPilot
``FAILED`` for a mode it cannot enter yet, no answer from firmware still
booting) is asked again until ``autopilot.engage_patience_s``; only then does
the refusal name the last answer.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable

from offboard.app.supervisor import EngageStatus
from offboard.autopilot import AutopilotDriver, CommandResult, TelemetryDecoder
from offboard.profile import FlightConfig

ENGAGE_RETRY_S = 0.5
ARM_RETRY_S = 0.5
# arming answers that may change while we wait (pre-arm checks settling)
_TRANSIENT_ARM = frozenset(
    {CommandResult.TEMPORARILY_REJECTED, CommandResult.DENIED, CommandResult.FAILED}
)

Clock = Callable[[], float]
Sleep = Callable[[float], Awaitable[None]]


class EngageRefused(RuntimeError):
    """The autopilot would not enter our mode, or not arm in it."""


async def engage_with_patience(
    driver: AutopilotDriver,
    patience_s: float,
    *,
    clock: Clock = time.monotonic,
    sleep: Sleep = asyncio.sleep,
    retry_s: float = ENGAGE_RETRY_S,
) -> int:
    """Ask for the mode until accepted; returns the number of requests it took."""
    deadline = clock() + patience_s
    attempts = 0
    while True:
        attempts += 1
        result = await driver.engage()
        if result.ok:
            return attempts
        if result not in driver.transient_engage_refusals or clock() + retry_s > deadline:
            raise EngageRefused(f"mode change refused ({result.value})")
        await sleep(retry_s)


async def engage_and_arm(
    driver: AutopilotDriver,
    decoder: TelemetryDecoder,
    flight: FlightConfig,
    engage_patience_s: float,
    *,
    clock: Clock = time.monotonic,
    sleep: Sleep = asyncio.sleep,
) -> None:
    """Mode first (PX4 wants the stream running), then arm (or wait for the pilot).

    Arming waits for the autopilot's pre-arm checks (SYS_STATUS pre-arm bit, where
    reported) and retries a temporary refusal until ``flight.arm_timeout_s``.
    """
    await engage_with_patience(driver, engage_patience_s, clock=clock, sleep=sleep)
    deadline = clock() + flight.arm_timeout_s
    if flight.arming == "offboard":
        while True:
            hb = decoder.heartbeat
            if hb is not None and hb.armed:
                break
            result: CommandResult | None = None
            if decoder.prearm_ok is not False:  # still failing: do not even ask
                result = await driver.arm(True)
                if result.ok:
                    break
                if result not in _TRANSIENT_ARM:
                    raise EngageRefused(f"arming refused ({result.value})")
            if clock() > deadline:
                why = "pre-arm checks failing" if result is None else result.value
                raise EngageRefused(f"arming refused ({why})")
            await sleep(ARM_RETRY_S)
            if not driver.is_engaged():
                await driver.engage()
    while True:
        hb = decoder.heartbeat
        if hb is not None and hb.armed and driver.is_engaged():
            return
        if clock() > deadline:
            raise EngageRefused("not armed in offboard mode in time")
        await sleep(0.02)


def engage_status(task: asyncio.Task[None] | None) -> EngageStatus:
    """Where the engage side task stands, for the supervisor."""
    if task is None:
        return EngageStatus.NOT_STARTED
    if not task.done():
        return EngageStatus.RUNNING
    if task.cancelled() or task.exception() is not None:
        return EngageStatus.FAILED
    return EngageStatus.DONE


def engage_error(task: asyncio.Task[None] | None) -> str | None:
    """Why the engage side task failed (None: it did not, or not yet)."""
    if task is None or not task.done() or task.cancelled():
        return None
    error = task.exception()
    return None if error is None else str(error)
