"""Drive a :class:`MockVehicle` on an asyncio loop: real time, faster, or lockstep.

Real time (``speedup`` 1) and faster: one tick (``[sim] tick_s``, 2 ms by
default) of simulated time per ``tick_s / speedup`` of wall time on a drift-free
schedule (deadlines from a fixed anchor, never from "now"). A setpoint that
arrives while the runner sleeps acts from the next tick, and the ATTITUDE of that
tick goes out as soon as it is computed. If the host falls behind by more than
half a second the anchor is moved (counted in ``overruns``) rather than racing
to catch up.

Lockstep (the setpoint-driven protocol): after each lockstep period (``[sim]
lockstep_period_s``, 10 ms) the runner waits for the next SET_ATTITUDE_TARGET and
then advances one period at once; if none arrives within ``lockstep_timeout_s``
of wall time it free-runs at ``speedup``, still in whole lockstep periods
(heartbeats flow, failsafes fire on sim time), and re-enters lockstep at the
next setpoint.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from pathlib import Path
from typing import Any

from offboard.mavlink import MavlinkEndpoint, SigningConfig, TlogWriter
from vehicle_mock.profile import LinkSettings
from vehicle_mock.vehicle import MockVehicle


def default_links(autopilot: str, instance: int = 0) -> list[LinkSettings]:
    """The links SITL would open for ``instance`` (0-based)."""
    if autopilot == "px4":
        # PX4 SITL: GCS link to 14550, API ("onboard") link to 14540 + instance
        return [
            LinkSettings(url="udpout://127.0.0.1:14550", mode="normal"),
            LinkSettings(url=f"udpout://127.0.0.1:{14540 + instance}", mode="onboard"),
        ]
    # ArduPilot SITL: SERIAL0 on TCP 5760 + 10 * instance, and a GCS output on 14550
    return [
        LinkSettings(url="udpout://127.0.0.1:14550", mode="normal"),
        LinkSettings(url=f"tcpin://0.0.0.0:{5760 + 10 * instance}", mode="normal"),
    ]


def _centred_timer_delay(delay_s: float) -> float:
    """The sleep that lands closest to ``delay_s`` from now.

    asyncio's epoll wait counts whole milliseconds, rounded up, so a plain sleep wakes
    0..1 ms late: with a 2 ms tick that is a quarter of a tick of extra latency on
    average. Sleeping the nearest whole number of milliseconds (just under, so the
    rounding up lands on it) centres the wake-ups on the deadlines, +-0.5 ms; the
    schedule itself stays anchored, so nothing drifts.
    """
    whole_ms = round(delay_s * 1000.0)
    return max(0.0, whole_ms * 1e-3 - 1e-6)


class VehicleRunner:
    def __init__(
        self,
        vehicle: MockVehicle,
        *,
        speedup: float = 1.0,
        lockstep: bool = False,
        lockstep_timeout_s: float = 0.2,
        tlog_path: str | Path | None = None,
        signing: SigningConfig | None = None,
    ) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be positive")
        self.vehicle = vehicle
        self.speedup = float(speedup)
        self.lockstep = lockstep
        vehicle.lockstep = lockstep
        self.lockstep_timeout_s = lockstep_timeout_s
        self.tlog = TlogWriter(tlog_path) if tlog_path else None
        # MAVLink 2 signing on every link (unsigned input is then rejected and counted)
        self.signing = signing
        self.endpoints: list[MavlinkEndpoint] = []
        self._stop = asyncio.Event()
        self._setpoint = asyncio.Event()
        vehicle.on_setpoint = self._setpoint.set
        self.overruns = 0
        self.max_lag_s = 0.0
        # free-running steps that found their deadline already past by more than one step
        self.late_steps = 0
        self.periods = 0
        self.lockstep_periods = 0
        self.started_wall_s = 0.0
        self.sim_started_s = 0.0
        self.in_lockstep = False
        # wall seconds the plant's JIT kernels took to compile or load, once done
        self.warm_up_s: float | None = None

    def warm_up(self) -> float:
        """Compile the plant (or load numba's cache) before any link opens or the clock
        starts, so that no client meets a first tick stalled for seconds; the wall
        seconds it took (measured once)."""
        if self.warm_up_s is None:
            started = time.perf_counter()
            self.vehicle.warm_up()
            self.warm_up_s = time.perf_counter() - started
        return self.warm_up_s

    async def open_links(self, links: list[LinkSettings]) -> None:
        self.warm_up()
        for settings in links:
            endpoint = await MavlinkEndpoint.open(
                settings.url,
                source_system=self.vehicle.sysid,
                source_component=self.vehicle.compid,
                tlog=self.tlog,
                signing=self.signing,
                queue_size=64,
            )
            self.endpoints.append(endpoint)
            self.vehicle.add_link(
                endpoint, mode=settings.mode, name=settings.url, forward=settings.forward
            )

    def stop(self) -> None:
        self._stop.set()

    async def run(self, duration_s: float | None = None) -> None:
        """Run until :meth:`stop` (or ``duration_s`` of simulated time)."""
        self.warm_up()
        loop = asyncio.get_running_loop()
        vehicle = self.vehicle
        period = vehicle.period_s
        # free-running step: a tick, or in lockstep mode (waiting out a timeout) a period
        step_s = vehicle.period_s if self.lockstep else vehicle.tick_s
        self.started_wall_s = loop.time()
        self.sim_started_s = vehicle.t_s
        anchor_wall, anchor_sim = loop.time(), vehicle.t_s
        end_sim = None if duration_s is None else vehicle.t_s + duration_s
        while not self._stop.is_set():
            if end_sim is not None and vehicle.t_s >= end_sim - 1e-9:
                break
            if self.lockstep and self._setpoint.is_set():
                self.in_lockstep = True
            if self.in_lockstep:
                self._setpoint.clear()
                vehicle.advance(period)
                self.periods += 1
                self.lockstep_periods += 1
                try:
                    await asyncio.wait_for(self._setpoint.wait(), self.lockstep_timeout_s)
                except TimeoutError:
                    self.in_lockstep = False
                    anchor_wall, anchor_sim = loop.time(), vehicle.t_s
                continue
            vehicle.advance(step_s)
            self.periods += 1
            deadline = anchor_wall + (vehicle.t_s - anchor_sim) / self.speedup
            delay = deadline - loop.time()
            if delay > 0:
                if self.lockstep:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._setpoint.wait(), delay)
                else:
                    await asyncio.sleep(_centred_timer_delay(delay))
            else:
                lag = -delay
                self.max_lag_s = max(self.max_lag_s, lag)
                if lag > step_s:
                    self.late_steps += 1
                if lag > max(0.5, 5 * step_s):
                    self.overruns += 1
                    anchor_wall, anchor_sim = loop.time(), vehicle.t_s
                await asyncio.sleep(0)  # let the transports deliver

    async def close(self) -> None:
        for endpoint in self.endpoints:
            await endpoint.close()
        if self.tlog is not None:
            self.tlog.close()

    def stats(self) -> dict[str, Any]:
        vehicle = self.vehicle
        # the event loop's clock is time.monotonic()
        elapsed_wall = max(time.monotonic() - self.started_wall_s, 1e-9)
        return {
            "autopilot": vehicle.kind,
            "sysid": vehicle.sysid,
            "sim_time_s": vehicle.t_s,
            "wall_time_s": elapsed_wall,
            "realtime_factor": (vehicle.t_s - self.sim_started_s) / elapsed_wall,
            "periods": self.periods,  # advance() calls: ticks, or lockstep periods
            "tick_s": vehicle.tick_s,
            "lockstep_period_s": vehicle.period_s,
            "lockstep_periods": self.lockstep_periods,
            "overruns": self.overruns,
            "max_lag_s": self.max_lag_s,
            "late_steps": self.late_steps,
            "setpoints_received": vehicle.stats.setpoints_received,
            "setpoints_accepted": vehicle.stats.setpoints_accepted,
            "foreign_target": vehicle.stats.foreign_target,
            "handler_errors": vehicle.stats.handler_errors,
            "setpoint_received_time_boot_ms": list(vehicle.stats.setpoint_received_ms),
            "setpoint_applied_time_boot_ms": list(vehicle.stats.setpoint_applied_ms),
            "rejected": dict(vehicle.ap.counters.rejected),
            "mode": vehicle.ap.mode.name,
            "armed": vehicle.ap.armed,
            "position_enu_m": [float(v) for v in vehicle.plant.state.position_enu_m],
            "links": {link.name: link.endpoint.stats.as_dict() for link in vehicle.links},
        }

    def write_stats(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.stats(), indent=1))
