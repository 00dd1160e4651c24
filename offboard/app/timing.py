"""Loop timing statistics and the two tick sources (wall clock, vehicle clock).

``LoopStats`` is pure. ``WallTicker`` is a drift-free fixed-rate scheduler:
deadlines are ``t0 + k * period`` (never ``sleep(period)`` after the work, which
accumulates the work time and the wake-up latency as drift); a late tick is run
at once, and when more than a whole period is lost the schedule skips ahead
rather than firing a burst. ``VehicleTicker`` yields one tick per fresh
LOCAL_POSITION_NED (lockstep with a simulator that waits for our setpoint).
``LoopClock`` is the flight loop's one clock: whichever of the two the profile names.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from offboard.state import VehicleState

logger = logging.getLogger(__name__)


@dataclass
class LoopStats:
    nominal_period_s: float
    periods_s: list[float] = field(default_factory=list)
    state_ages_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    overruns: int = 0  # ticks that came more than half a period late
    skipped: int = 0  # whole periods lost

    def record(self, period_s: float | None, state_age_s: float, compute_s: float) -> None:
        if period_s is not None:
            self.periods_s.append(period_s)
            if period_s > 1.5 * self.nominal_period_s:
                self.overruns += 1
        self.state_ages_s.append(state_age_s)
        self.compute_s.append(compute_s)

    @staticmethod
    def _pct(values: list[float], q: float) -> float:
        return float(np.percentile(values, q)) * 1e3 if values else math.nan

    def summary(self) -> dict[str, float]:
        return {
            "nominal_period_ms": self.nominal_period_s * 1e3,
            "ticks": len(self.compute_s),
            "period_ms_p50": self._pct(self.periods_s, 50),
            "period_ms_p99": self._pct(self.periods_s, 99),
            "period_ms_max": max(self.periods_s) * 1e3 if self.periods_s else math.nan,
            "overruns": self.overruns,
            "skipped_periods": self.skipped,
            "state_age_ms_p50": self._pct(self.state_ages_s, 50),
            "state_age_ms_p99": self._pct(self.state_ages_s, 99),
            "compute_ms_p99": self._pct(self.compute_s, 99),
        }


class WallTicker:
    """``await ticker.next()`` returns at ``t0 + k * period`` on the monotonic clock."""

    def __init__(
        self,
        period_s: float,
        stats: LoopStats,
        spin_s: float = 0.0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.period_s = period_s
        self.stats = stats
        self.spin_s = spin_s  # busy-wait this long before the deadline (sleep wakes late)
        self.clock = clock
        self._deadline: float | None = None
        self._last_tick: float | None = None
        self._period: float | None = None

    async def next(self) -> float:
        now = self.clock()
        if self._deadline is None:
            self._deadline = now
        else:
            self._deadline += self.period_s
            if now - self._deadline > self.period_s:
                lost = int((now - self._deadline) / self.period_s)
                self.stats.skipped += lost
                self._deadline += lost * self.period_s
            delay = self._deadline - now - self.spin_s
            if delay > 0:
                await asyncio.sleep(delay)
            while self.clock() < self._deadline:
                pass  # spin the last fraction of a millisecond
        tick = self.clock()
        period = None if self._last_tick is None else tick - self._last_tick
        self._last_tick = tick
        self._period = period
        return tick

    @property
    def last_period_s(self) -> float | None:
        return self._period


class VehicleTicker:
    """One tick per fresh position message; dt from the vehicle's ``time_boot_ms``."""

    def __init__(self, stats: LoopStats) -> None:
        self.stats = stats
        self.fresh = asyncio.Event()
        self._last_vehicle_time_s: float | None = None
        self.last_period_s: float | None = None

    def notify(self) -> None:
        self.fresh.set()

    async def next(self, timeout_s: float) -> bool:
        """False when no fresh state arrived within ``timeout_s`` of wall time."""
        # asyncio.timeout, not wait_for: on Python 3.11 wait_for can swallow a
        # cancellation that arrives as the event fires, and the loop would run on
        try:
            async with asyncio.timeout(timeout_s):
                await self.fresh.wait()
        except TimeoutError:
            return False
        self.fresh.clear()
        return True

    def vehicle_dt(self, vehicle_time_s: float) -> float | None:
        last = self._last_vehicle_time_s
        self._last_vehicle_time_s = vehicle_time_s
        self.last_period_s = None if last is None else vehicle_time_s - last
        return self.last_period_s


@dataclass(frozen=True)
class ClockTick:
    fresh: bool  # False: the vehicle clock waited its timeout for a position in vain
    now: float  # the loop clock: monotonic seconds, or the vehicle's own
    period_s: float | None  # since the previous tick (None on the first)
    state: VehicleState


class LoopClock:
    """The flight loop's clock: the wall ticker, or the vehicle's position timestamps."""

    def __init__(
        self, period_s: float, stats: LoopStats, *, vehicle: bool, spin_s: float, wait_s: float
    ) -> None:
        self.vehicle_ticker = VehicleTicker(stats) if vehicle else None
        self._wall = WallTicker(period_s, stats, spin_s=spin_s)
        self._wait_s = wait_s  # vehicle clock: the wall time to wait for a position

    def notify_position(self) -> None:
        if self.vehicle_ticker is not None:
            self.vehicle_ticker.notify()

    async def next(self, state_of: Callable[[], VehicleState]) -> ClockTick:
        ticker = self.vehicle_ticker
        if ticker is None:
            await self._wall.next()
            return ClockTick(True, time.monotonic(), self._wall.last_period_s, state_of())
        fresh = await ticker.next(self._wait_s)
        state = state_of()
        now = state.vehicle_time_s
        return ClockTick(fresh, now, ticker.vehicle_dt(now) if fresh else None, state)


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for this process, as a companion computer runs its loop;
    what happened, for the record (refused without CAP_SYS_NICE)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        logger.warning("cannot get real-time priority %d: %s", priority, exc)
        return f"SCHED_FIFO {priority} refused: {exc}"
    return f"SCHED_FIFO priority {priority}"
