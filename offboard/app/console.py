"""The live one-line status on the terminal (rich), refreshed a few times a second.

Not on a terminal (a log file, a service), waiting for the vehicle is still
visible: the waiting line goes to stderr every ``PLAIN_WAITING_EVERY_S``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from offboard.app.tick import TickOutput
from offboard.app.timing import LoopStats
from offboard.state import VehicleState

PLAIN_WAITING_EVERY_S = 10.0
PLAIN_FIRST_AFTER_S = 2.0


class ConsoleStatus:
    """Shows one line on a terminal; does nothing when disabled or not a terminal."""

    def __init__(self, enabled: bool) -> None:
        self._live: Any = None
        self._text: Any = None
        self._last = 0.0
        self._enabled = enabled
        self._last_plain = -math.inf
        self._waiting_since: float | None = None
        if enabled:
            from rich.console import Console
            from rich.live import Live
            from rich.text import Text

            self._text = Text
            console = Console(stderr=True)
            if console.is_terminal:
                self._live = Live(Text(""), console=console, refresh_per_second=4, transient=False)
                self._live.start()

    def due(self) -> bool:
        return self._live is not None and time.monotonic() - self._last > 0.25

    def update(self, line: str) -> None:
        if self._live is None:
            return
        self._last = time.monotonic()
        self._live.update(self._text(line))

    def update_waiting(self, line: str) -> None:
        """A line about what the flight waits for: live on a terminal, else now and then."""
        if self._live is not None:
            if self.due():
                self.update(line)
            return
        now = time.monotonic()
        if self._waiting_since is None:
            self._waiting_since = now
        # a short wait (the first telemetry of a running vehicle) is not worth a line
        if (
            self._enabled
            and now - self._waiting_since >= PLAIN_FIRST_AFTER_S
            and now - self._last_plain >= PLAIN_WAITING_EVERY_S
        ):
            self._last_plain = now
            print(f"offboard: {line}", file=sys.stderr, flush=True)

    def stop(self) -> None:
        if self._live is not None:
            self._live.stop()


def status_line(mode_name: str, out: TickOutput, state: VehicleState, stats: LoopStats) -> str:
    """One flying tick: mode, phase, time, height, error, tank, thrust, the loop's p99."""
    ref, mass, command = out.reference, out.mass, out.command
    head = f"{mode_name} {out.phase} t={out.flight_time_s:.0f}s"
    if ref is None or mass is None:
        return head
    err = float(np.linalg.norm(state.position_enu_m - ref.position_enu_m))
    thrust = "-" if command is None else f"{command.thrust_norm:.2f}"
    recent = stats.periods_s[-500:]
    p99_ms = float(np.percentile(recent, 99)) * 1e3 if recent else math.nan
    return (
        f"{head} z={state.position_enu_m[2]:.1f}m "
        f"err={err:.2f}m tank={mass.liquid_volume_l:.1f}L"
        f"{'' if mass.healthy else '(' + mass.fault.value + ')'} "
        f"thr={thrust} p99={p99_ms:.1f}ms"
    )
