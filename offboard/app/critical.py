"""The commands that end a flight (hand-back, pump off), asked until they take.

A flood on the link may eat COMMAND_ACKs: each is asked again until the autopilot
acknowledges it or is seen obeying, for ``CRITICAL_COMMAND_PATIENCE_S``.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable

from offboard.autopilot import AutopilotDriver, CommandResult

logger = logging.getLogger(__name__)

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


EventSink = Callable[[str, str], None]  # (kind, text) for the record and the ground station


async def switch_pump(driver: AutopilotDriver, on: bool, fraction: float, event: EventSink) -> None:
    """Pump on (asked once: a lost ACK is seen on the next switch), or off until
    acknowledged; what went wrong goes to ``event``."""
    if on:
        result = await driver.pump(True, fraction)
    else:
        result, attempts = await pump_off_until_confirmed(driver, fraction)
        if attempts > 1:
            event("pump_retry", f"off: {attempts} attempts")
    if not result.ok:
        logger.warning("pump %s: %s", "on" if on else "off", result.value)
        event("pump", f"{'on' if on else 'off'}: {result.value}")


async def hand_back(driver: AutopilotDriver, action: str, event: EventSink) -> None:
    """The autopilot to the hand-back ``action``'s mode until it is seen there."""
    result, attempts = await hand_back_until_confirmed(driver, action)
    if attempts > 1:
        event("hand_back_retry", f"{action}: {attempts} attempts")
    event("hand_back", f"{action}: {result.value}")


# the stack's own take-off has lifted the vehicle when it is this high (or half the
# lift-off height, if less) above where it started and its land detector agrees
LIFTED_HEIGHT_M = 0.5
LIFT_OFF_PATIENCE_S = 20.0  # wall: then our targets go on, whatever the take-off did


async def lift_off(
    driver: AutopilotDriver,
    height_m: float,
    event: EventSink,
    hold: Callable[[bool], None] | None = None,
) -> None:
    """Whatever the stack needs to leave the ground for position targets.

    ``hold`` (the stream's position-target hold) is released once the stack's own
    take-off has lifted the vehicle, where our targets would have ended it
    (:attr:`AutopilotDriver.takeoff_holds_targets`)."""
    try:
        result = await driver.lift_off(height_m)
        if not result.ok:
            logger.warning("take-off for position targets: %s", result.value)
        event("lift_off", f"{height_m:.1f} m: {result.value}")
        if hold is None or not result.ok:
            return
        decoder = driver.link.decoder
        start_z = decoder.state().position_enu_m[2] if decoder.has_state else None
        wanted = min(LIFTED_HEIGHT_M, 0.5 * height_m)
        deadline = time.monotonic() + LIFT_OFF_PATIENCE_S
        while time.monotonic() < deadline:
            if decoder.has_state and start_z is not None:
                climbed = decoder.state().position_enu_m[2] - start_z
                if climbed >= wanted and decoder.on_ground is not True:
                    event("lift_off", f"airborne ({climbed:.2f} m): position targets on")
                    return
            elif decoder.has_state:
                start_z = decoder.state().position_enu_m[2]
            await asyncio.sleep(0.02)
        event("lift_off", f"not airborne after {LIFT_OFF_PATIENCE_S:.0f} s: targets on")
    finally:
        if hold is not None:
            hold(False)
