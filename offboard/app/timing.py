"""Loop timing statistics and the two tick sources (wall clock, vehicle clock).

``LoopStats`` is pure. ``WallTicker`` is a drift-free fixed-rate scheduler:
deadlines are ``t0 + k * period`` (never ``sleep(period)`` after the work, which
accumulates the work time and the wake-up latency as drift); a late tick is run
at once, and when more than a whole period is lost the schedule skips ahead
rather than firing a burst. It waits by sleeping, never by spinning: on Linux on a
``timerfd`` armed at the absolute deadline (CLOCK_MONOTONIC, ``TFD_TIMER_ABSTIME``),
which the event loop waits on like any socket, so telemetry is still read while the
loop waits and the kernel's high-resolution timer wakes it at the deadline (asyncio's
own ``sleep`` rounds its epoll timeout up to whole milliseconds). Elsewhere, or on a
clock of the caller's, ``asyncio.sleep`` to ``fine_s`` before the deadline and a
blocking OS sleep (``time.sleep``: ``clock_nanosleep``) for the rest.
``VehicleTicker`` yields one tick per fresh LOCAL_POSITION_NED (lockstep with a
simulator that waits for our setpoint).
``LoopClock`` is the flight loop's one clock: whichever of the two the profile names.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import logging
import math
import os
import sys
import time
import weakref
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


CLOCK_MONOTONIC = 1
TFD_TIMER_ABSTIME = 1
TFD_NONBLOCK = os.O_NONBLOCK
TFD_CLOEXEC = os.O_CLOEXEC


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _ITimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class DeadlineTimer:
    """A Linux ``timerfd`` on CLOCK_MONOTONIC armed at absolute deadlines; the running
    event loop waits on it (``OSError`` where there is none)."""

    def __init__(self) -> None:
        if not sys.platform.startswith("linux"):
            raise OSError("timerfd is Linux only")
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        self._settime = libc.timerfd_settime
        self._settime.argtypes = [
            ctypes.c_int,
            ctypes.c_int,
            ctypes.POINTER(_ITimerspec),
            ctypes.c_void_p,
        ]
        fd = int(libc.timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC))
        if fd < 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"timerfd_create: {os.strerror(errno)}")
        self.fd = fd
        self._spec = _ITimerspec()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._woken: asyncio.Future[None] | None = None
        self._closer = weakref.finalize(self, os.close, fd)

    def _arm(self, deadline_s: float) -> None:
        seconds = math.floor(deadline_s)
        value = self._spec.it_value
        value.tv_sec = seconds
        value.tv_nsec = min(int((deadline_s - seconds) * 1e9), 999_999_999)
        if value.tv_sec == 0 and value.tv_nsec == 0:
            value.tv_nsec = 1  # an all-zero value would disarm the timer
        if self._settime(self.fd, TFD_TIMER_ABSTIME, ctypes.byref(self._spec), None) != 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"timerfd_settime: {os.strerror(errno)}")

    async def wait_until(self, deadline_s: float) -> None:
        """Return once CLOCK_MONOTONIC (``time.monotonic``) has reached ``deadline_s``."""
        loop = asyncio.get_running_loop()
        if self._loop is not loop:  # registered once per loop (not twice a tick)
            self._unregister()
            loop.add_reader(self.fd, self._expired)
            self._loop = loop
        woken = self._woken = loop.create_future()
        self._arm(deadline_s)
        try:
            await woken
        finally:
            self._woken = None

    def _expired(self) -> None:
        try:
            os.read(self.fd, 8)
        except BlockingIOError:
            return
        woken = self._woken
        if woken is not None and not woken.done():
            woken.set_result(None)

    def _unregister(self) -> None:
        loop, self._loop = self._loop, None
        if loop is not None and not loop.is_closed():
            loop.remove_reader(self.fd)

    def close(self) -> None:
        self._unregister()
        self._closer()


def _is_monotonic(clock: Callable[[], float]) -> bool:
    """``clock`` reads CLOCK_MONOTONIC (what the timerfd counts)."""
    if clock is time.monotonic:
        info = time.get_clock_info("monotonic")
    elif clock is time.perf_counter:
        info = time.get_clock_info("perf_counter")
    else:
        return False
    return bool(info.implementation == "clock_gettime(CLOCK_MONOTONIC)")


class WallTicker:
    """``await ticker.next()`` returns at ``t0 + k * period`` on the monotonic clock.

    The wait is a sleep: on the :class:`DeadlineTimer` when ``clock`` is the monotonic
    clock and Linux gives a timerfd, else ``asyncio.sleep`` to ``fine_s`` before the
    deadline and a blocking OS sleep for the rest."""

    def __init__(
        self,
        period_s: float,
        stats: LoopStats,
        fine_s: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period_s = period_s
        self.stats = stats
        self.fine_s = fine_s  # without a timerfd: the last stretch slept by the OS timer
        self.clock = clock
        self._deadline: float | None = None
        self._last_tick: float | None = None
        self._period: float | None = None
        self._timer: DeadlineTimer | None = None
        self.waits_on = "asyncio.sleep"
        if _is_monotonic(clock):
            try:
                self._timer = DeadlineTimer()
                self.waits_on = "timerfd"
            except (OSError, AttributeError) as exc:
                logger.info("no timerfd (%s): the ticker sleeps with asyncio", exc)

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
            if self._deadline > now:
                await self._sleep_until(self._deadline, now)
        tick = self.clock()
        period = None if self._last_tick is None else tick - self._last_tick
        self._last_tick = tick
        self._period = period
        return tick

    async def _sleep_until(self, deadline: float, now: float) -> None:
        if self._timer is not None:
            await self._timer.wait_until(deadline)
            return
        coarse = deadline - now - self.fine_s
        if coarse > 0:
            await asyncio.sleep(coarse)
        if self.fine_s > 0 and (rest := deadline - self.clock()) > 0:
            time.sleep(rest)  # the OS timer (clock_nanosleep), not a spin

    @property
    def last_period_s(self) -> float | None:
        return self._period

    def close(self) -> None:
        if self._timer is not None:
            self._timer.close()
            self._timer = None
            self.waits_on = "asyncio.sleep"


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
        self, period_s: float, stats: LoopStats, *, vehicle: bool, fine_s: float, wait_s: float
    ) -> None:
        self.vehicle_ticker = VehicleTicker(stats) if vehicle else None
        self._period_s = period_s
        self._stats = stats
        self._fine_s = fine_s
        self._wall: WallTicker | None = None  # made at the first wall tick (it holds a timer)
        self._wait_s = wait_s  # vehicle clock: the wall time to wait for a position

    def notify_position(self) -> None:
        if self.vehicle_ticker is not None:
            self.vehicle_ticker.notify()

    async def next(self, state_of: Callable[[], VehicleState]) -> ClockTick:
        ticker = self.vehicle_ticker
        if ticker is None:
            wall = self._wall
            if wall is None:
                wall = self._wall = WallTicker(self._period_s, self._stats, fine_s=self._fine_s)
            await wall.next()
            return ClockTick(True, time.monotonic(), wall.last_period_s, state_of())
        fresh = await ticker.next(self._wait_s)
        state = state_of()
        now = state.vehicle_time_s
        return ClockTick(fresh, now, ticker.vehicle_dt(now) if fresh else None, state)

    def close(self) -> None:
        if self._wall is not None:
            self._wall.close()


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for this process, as a companion computer runs its loop;
    what happened, for the record (refused without CAP_SYS_NICE)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        logger.warning("cannot get real-time priority %d: %s", priority, exc)
        return f"SCHED_FIFO {priority} refused: {exc}"
    return f"SCHED_FIFO priority {priority}"
