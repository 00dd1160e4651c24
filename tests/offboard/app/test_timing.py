"""Loop timing: the fixed-rate scheduler on a simulated clock (deadlines never drift) and
the loop statistics."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from offboard.app import timing
from offboard.app.timing import LoopStats, WallTicker


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def fake_sleep(monkeypatch):
    clock = FakeClock()

    async def sleep(delay: float) -> None:
        clock.now += max(delay, 0.0) + 0.0003  # the OS wakes us a little late

    monkeypatch.setattr(timing.asyncio, "sleep", sleep)
    return clock


async def test_deadlines_do_not_drift_with_work_and_late_wakeups(fake_sleep):
    clock = fake_sleep
    stats = LoopStats(0.01)
    ticker = WallTicker(0.01, stats, fine_s=0.0, clock=clock)
    rng = np.random.default_rng(0)
    ticks = []
    for _ in range(1000):
        ticks.append(await ticker.next())
        clock.now += rng.uniform(0.001, 0.006)  # the tick's work
    # each tick is at t0 + k T plus only the last wake-up latency, never accumulated
    lateness = np.array(ticks) - (ticks[0] + 0.01 * np.arange(1000))
    assert np.all(lateness[1:] >= 0.0)
    assert np.max(lateness) < 0.0004
    assert stats.skipped == 0


async def test_a_long_stall_skips_periods_instead_of_bursting(fake_sleep):
    clock = fake_sleep
    stats = LoopStats(0.01)
    ticker = WallTicker(0.01, stats, fine_s=0.0, clock=clock)
    t0 = await ticker.next()
    clock.now += 0.055  # a 55 ms stall
    late = await ticker.next()
    following = [await ticker.next() for _ in range(5)]
    assert stats.skipped == 4
    assert late == pytest.approx(t0 + 0.055)  # run at once, late
    # then back on the original grid t0 + k T: no burst of catch-up ticks
    grid = t0 + 0.01 * np.arange(6, 11)
    np.testing.assert_allclose(following, grid, atol=0.0004)


def test_loop_stats_percentiles_and_overruns():
    stats = LoopStats(0.01)
    for i in range(100):
        stats.record(0.010 if i != 50 else 0.030, 0.002, 0.0001)
    s = stats.summary()
    assert s["period_ms_p50"] == pytest.approx(10.0)
    assert s["overruns"] == 1
    assert s["period_ms_max"] == pytest.approx(30.0)


async def test_the_wall_ticker_sleeps_on_a_timerfd_to_each_deadline_without_spinning():
    stats = LoopStats(0.01)
    ticker = WallTicker(0.01, stats)
    assert ticker.waits_on == "timerfd"
    cpu0 = time.process_time()
    ticks, deadlines = [], []
    for _ in range(31):
        ticks.append(await ticker.next())
        deadlines.append(ticker._deadline)
    cpu_s = time.process_time() - cpu0
    ticker.close()
    # the kernel's timer never fires before the absolute deadline, and each deadline is
    # t0 + k T whatever the wake-up latency of the ticks before (a descheduled process
    # may skip whole periods, never drift off the grid)
    assert np.all(np.array(ticks) >= np.array(deadlines))
    periods = (np.array(deadlines) - deadlines[0]) / 0.01
    np.testing.assert_allclose(periods, np.round(periods), atol=1e-6)
    # 0.3 s of ticking costs far less than 0.3 s of CPU (a spin would cost ~all of it)
    assert cpu_s < 0.1


async def test_the_timerfd_wait_lets_the_event_loop_run_meanwhile():
    ticker = WallTicker(0.02, LoopStats(0.02))
    await ticker.next()
    ran: list[float] = []
    asyncio.get_running_loop().call_later(0.005, lambda: ran.append(time.monotonic()))
    tick = await ticker.next()
    ticker.close()
    assert ran and ran[0] < tick  # the callback ran while the ticker waited


async def test_without_a_timerfd_the_ticker_falls_back_to_sleeping(monkeypatch):
    def no_timerfd() -> None:
        raise OSError("no timerfd here")

    monkeypatch.setattr(timing, "DeadlineTimer", no_timerfd)
    ticker = WallTicker(0.01, LoopStats(0.01), fine_s=0.002)
    assert ticker.waits_on == "asyncio.sleep"
    cpu0 = time.process_time()
    ticks, deadlines = [], []
    for _ in range(21):
        ticks.append(await ticker.next())
        deadlines.append(ticker._deadline)
    assert time.process_time() - cpu0 < 0.1
    assert np.all(np.array(ticks) >= np.array(deadlines))
