"""The setpoint stream to the autopilot and its watchdog.

The stream is on from the first pre-stream tick until a hand-back stops it; while it
is on, a setpoint must leave at least every ``limit_s`` of wall time, or the watchdog
hands the vehicle back itself (the loop may be the thing that hangs).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from offboard.app.tick import TickOutput
from offboard.autopilot import VehicleLink
from offboard.autopilot.setpoints import attitude_target_message, position_target_message

logger = logging.getLogger(__name__)


class SetpointStream:
    def __init__(self, link: VehicleLink) -> None:
        self.link = link
        self.on = False
        self.last_sent_s = math.nan  # time.monotonic() of the last setpoint sent
        self.stopped_reason: str | None = None  # the watchdog's, once it has handed back
        # position targets wait (the stack's own take-off is lifting the vehicle: a
        # target would end it); the loop is alive, so the watchdog sees it as sent
        self.holding_position_targets = False

    def hold_position_targets(self, on: bool) -> None:
        self.holding_position_targets = on

    def send(self, message: Any) -> None:
        """Send one setpoint while the stream is on (after a hand-back: nothing)."""
        if self.on:
            self.link.send(message)
            self.last_sent_s = time.monotonic()

    def send_output(self, out: TickOutput, vehicle_time_s: float) -> None:
        """The tick's setpoints: the attitude target, or the autopilot's own position."""
        system, component = self.link.target_system or 1, self.link.target_component
        if out.target is not None:
            self.send(attitude_target_message(out.target, vehicle_time_s, system, component))
        if (ref := out.position_target) is not None:
            if self.holding_position_targets:
                if self.on:
                    self.last_sent_s = time.monotonic()
                return
            a, v = ref.acceleration_enu_mps2, ref.velocity_enu_mps
            self.send(
                position_target_message(
                    ref.position_enu_m, v, a, ref.yaw_rad, system, component, vehicle_time_s
                )
            )

    async def watch(
        self,
        limit_s: float,
        armed: Callable[[], bool],
        hand_back: Callable[[str], Awaitable[None]],
        event: Callable[[str], None],
    ) -> None:
        """Until cancelled: a silence longer than ``limit_s`` on the ground only restarts
        the count (the loop's next tick restarts the pre-stream); in the air it stops
        the stream and awaits ``hand_back(reason)``."""
        while True:
            await asyncio.sleep(limit_s / 4)
            if not self.on or math.isnan(self.last_sent_s):
                continue
            silence = time.monotonic() - self.last_sent_s
            if silence <= limit_s:
                continue
            text = f"no setpoint for {silence * 1e3:.0f} ms"
            logger.error("setpoint watchdog: %s", text)
            event(text)
            if not armed():
                self.last_sent_s = math.nan
                continue
            self.stopped_reason = f"setpoint watchdog: {text}"
            self.on = False
            await hand_back(self.stopped_reason)
            return
