"""The flight process: connect, check, stream, engage, fly, hand back, record.

Everything here is asyncio glue around pure parts (telemetry decoding, the
tank and thrust estimators, the flight plan, :class:`ControlStep`, the final
setpoint guard). One coroutine runs the control loop; commands (mode, arm,
pump) run as side tasks so that a slow COMMAND_ACK never pauses the setpoint
stream.

Failsafes, checked every tick, each ending in :meth:`Flight._hand_back`: the
stream stops and the autopilot is switched to Hold / Land / Return (per the
profile). Stopping the stream first means even an unheard mode command ends in
the autopilot's own offboard-loss action.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import logging
import math
import signal
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.arming import engage_and_arm
from offboard.app.console import ConsoleStatus, status_line
from offboard.app.controllers import build_control_step, controller_for
from offboard.app.mission_factory import build_mission, build_plan, ground_height_m
from offboard.app.plan import FlightPlan
from offboard.app.preflight import (
    check_vehicle,
    connect_driver,
    record_identity,
    refuse_if_moving,
)
from offboard.app.record import (
    FileOpener,
    FlightRecorder,
    RecordUnavailable,
    open_file,
    tick_row,
)
from offboard.app.session import (
    EndpointOpener,
    Session,
    load_signing,
    open_session,
    publish_values,
)
from offboard.app.step import Command, ControlFault, check_setpoint
from offboard.app.supervisor import Decision, Do, EngageStatus, FlightSupervisor, Outcome, Snapshot
from offboard.app.takeover import prepare_takeover
from offboard.app.timing import LoopStats, VehicleTicker, WallTicker
from offboard.autopilot import (
    AutopilotDriver,
    CommandResult,
    PreflightRefused,
    TelemetryDecoder,
    VehicleLink,
    VehicleState,
)
from offboard.autopilot.link import LinkMonitor
from offboard.autopilot.setpoints import attitude_target, position_target_message
from offboard.configuration import ConfigError
from offboard.control import Controller
from offboard.estimation import TankFault, TankMassEstimator
from offboard.frames import quat_from_euler
from offboard.mavlink import MavlinkEndpoint
from offboard.missions import ReferenceSample
from offboard.profile import Profile

logger = logging.getLogger(__name__)

EMPTY_TANK_L = 0.05
RECORD_INCOMPLETE_EXIT_CODE = 6
# every way an operator's session ends: each one hands the vehicle back and closes the record
STOP_SIGNALS = tuple(
    getattr(signal, name)
    for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
    if hasattr(signal, name)
)
# the commands that end a flight (hand-back, pump off) are asked again until the
# autopilot acknowledges them or is seen obeying, for this long (a flood may eat ACKs)
CRITICAL_COMMAND_PATIENCE_S = 10.0
# the modes each hand-back action may end in, as the drivers name them
HAND_BACK_MODE_NAMES = {
    "hold": frozenset({"AUTO.LOITER", "LOITER", "ALT_HOLD"}),
    "land": frozenset({"AUTO.LAND", "LAND"}),
    "return": frozenset({"AUTO.RTL", "RTL"}),
}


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


@dataclass
class FlightOptions:
    connect_url: str | None = None
    clock: str | None = None  # "wall" | "vehicle"; None: the profile's
    dry_run: bool = False
    record_dir: Path | None = None
    console: bool | None = None
    controller: str | None = None  # override the profile's
    install_signal_handlers: bool = True
    spin_s: float = 0.0015  # busy-wait before each wall-clock deadline
    # --clock vehicle: how long (wall) without a fresh position counts as lost; longer
    # than the wall timeout because a loaded simulator may run slower than real time
    vehicle_clock_wall_timeout_s: float = 1.0


@dataclass
class FlightResult:
    outcome: Outcome
    reason: str
    record_dir: Path | None
    summary: dict[str, Any] = field(default_factory=dict)
    record_problems: list[str] = field(default_factory=list)  # what of the record is missing

    @property
    def exit_code(self) -> int:
        """The outcome's code; a flight that went well but lost part of its record: 6."""
        code = self.outcome.exit_code
        if code == 0 and self.record_problems:
            return RECORD_INCOMPLETE_EXIT_CODE
        return code


class HandBack(Exception):
    """Raised inside the loop to end the flight through a failsafe."""

    def __init__(self, action: str | None, reason: str, outcome: Outcome = Outcome.HANDED_BACK):
        super().__init__(reason)
        self.action = action
        self.reason = reason
        self.outcome = outcome


@dataclass(frozen=True)
class _Tick:
    fresh: bool  # vehicle clock: a new position arrived in time (wall clock: always)
    now: float  # the loop clock
    period_s: float | None
    state: VehicleState


class Flight:
    """One flight: the asyncio glue around :class:`FlightSupervisor` and :class:`ControlStep`."""

    def __init__(
        self,
        profile: Profile,
        options: FlightOptions | None = None,
        *,
        open_endpoint: EndpointOpener = MavlinkEndpoint.open,
        open_record_file: FileOpener = open_file,
    ) -> None:
        self.profile = profile
        self.options = options or FlightOptions()
        opts = self.options
        self.url = opts.connect_url or profile.connection.url
        self.clock_mode = opts.clock or profile.control.clock
        self.controller_kind = opts.controller or profile.control.controller
        self.console_enabled = profile.record.console if opts.console is None else opts.console
        self.period_s = 1.0 / profile.control.rate_hz
        self.stats = LoopStats(self.period_s)
        self._open_endpoint = open_endpoint
        self._open_record_file = open_record_file
        self.signals_received: list[str] = []
        failsafe = profile.failsafe
        self._link_monitor = LinkMonitor(
            failsafe.max_link_loss, failsafe.max_round_trip_s, failsafe.link_degraded_s
        )
        self._link_loss = math.nan
        self._link_round_trip_s = math.nan
        self._link_warned: str | None = None
        self._stop_reason: str | None = None
        self._watchdog_reason: str | None = None
        self._side_tasks: set[asyncio.Task[Any]] = set()
        self.session: Session | None = None
        self.driver: AutopilotDriver | None = None
        self.recorder: FlightRecorder | None = None
        self.plan: FlightPlan | None = None
        self._pending_tank: list[tuple[float, float, str]] = []
        self._last_tank_reported_l = math.nan
        self._streaming = False
        self._last_setpoint_s = math.nan
        self._flight_time_s = 0.0
        self.kernels_compile_s: float | None = None
        self._vehicle_ticker = VehicleTicker(self.stats) if self.clock_mode == "vehicle" else None
        self.supervisor = FlightSupervisor(
            profile,
            vehicle_clock=self.clock_mode == "vehicle",
            vehicle_clock_wall_timeout_s=opts.vehicle_clock_wall_timeout_s,
        )
        # validate what can be validated before touching the link
        self.mission = build_mission(profile)
        self.signing = load_signing(profile)
        self.controller: Controller | None = controller_for(profile, self.controller_kind)
        self.tank_estimator = TankMassEstimator(
            profile.tank.estimator_config(profile.vehicle.dry_mass_kg)
        )
        self.step = build_control_step(profile, self.controller)

    def compile_kernels(self) -> float:
        """Compile (or load from the numba cache) the control law's machine code; seconds.

        A cold cache costs seconds of one CPU: that must happen before the link opens
        and any deadline (pre-stream, telemetry timeouts, the watchdog) starts.
        """
        if self.kernels_compile_s is None:
            started = time.perf_counter()
            if self.controller is not None:
                self.step.warm_up(self.tank_estimator.estimate)
            self.kernels_compile_s = time.perf_counter() - started
        return self.kernels_compile_s

    @property
    def link(self) -> VehicleLink | None:
        return None if self.session is None else self.session.link

    @property
    def flight_time_s(self) -> float:
        """Seconds since take-off (0 before); the loop clock of the last tick."""
        return self._flight_time_s

    # --- control from outside ---------------------------------------------------------

    def request_stop(self, reason: str = "interrupted") -> None:
        if self._stop_reason is None:
            self._stop_reason = reason
            logger.warning("stop requested: %s", reason)

    def _on_signal(self, sig: signal.Signals) -> None:
        self.signals_received.append(sig.name)
        if self._stop_reason is None:
            self.request_stop(f"signal {sig.name}")
        else:
            # a second Ctrl-C must not cut the hand-back or the record short
            logger.warning("%s: already stopping; finishing the hand-back and the record", sig.name)

    def _spawn(self, coro: Coroutine[Any, Any, Any]) -> asyncio.Task[Any]:
        task = asyncio.create_task(coro)
        self._side_tasks.add(task)
        task.add_done_callback(self._side_tasks.discard)
        return task

    # --- the flight -------------------------------------------------------------------

    async def run(self) -> FlightResult:
        profile = self.profile
        record_root = self.options.record_dir or profile.record.dir
        try:
            recorder = self.recorder = FlightRecorder(
                record_root, profile.name, opener=self._open_record_file
            )
        except RecordUnavailable as exc:
            logger.error("%s", exc)
            return FlightResult(Outcome.REFUSED, f"record: {exc}", None, record_problems=[str(exc)])
        loop = asyncio.get_running_loop()
        installed: list[signal.Signals] = []
        if self.options.install_signal_handlers:
            for sig in STOP_SIGNALS:
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.add_signal_handler(sig, self._on_signal, sig)
                    installed.append(sig)
        try:
            return await self._run(recorder)
        finally:
            # the handlers stay until the record is written: a late Ctrl-C cannot cut it
            for sig in installed:
                loop.remove_signal_handler(sig)

    async def _run(self, recorder: FlightRecorder) -> FlightResult:
        profile = self.profile
        mqtt_task = None
        result: FlightResult
        try:
            compile_s = self.compile_kernels()
            recorder.summary["compile_s"] = round(compile_s, 3)
            recorder.event(0.0, "compile", f"control kernels ready in {compile_s:.2f} s")
            logger.info("control kernels ready in %.2f s", compile_s)
            self.session = await open_session(
                profile,
                self.url,
                self.signing,
                recorder.tlog_path if profile.record.tlog else None,
                self._open_endpoint,
            )
            self.session.link.add_listener(self._on_telemetry)
            recorder.event(0.0, "link", f"opened {self.url}")
            if profile.tank.source == "mqtt":
                mqtt_task = self._start_mqtt()
            result = await self._fly(self.session)
        except PreflightRefused as exc:
            result = FlightResult(Outcome.REFUSED, str(exc), recorder.folder)
        except OSError as exc:
            result = FlightResult(Outcome.REFUSED, f"link: {exc}", recorder.folder)
        except ConfigError as exc:
            result = FlightResult(Outcome.REFUSED, str(exc), recorder.folder)
        except Exception as exc:  # before the control loop: nothing is armed
            logger.exception("flight aborted")
            result = FlightResult(
                Outcome.ABORTED, f"internal error: {type(exc).__name__}: {exc}", None
            )
        finally:
            for task in list(self._side_tasks):
                if not task.done():
                    with contextlib.suppress(
                        asyncio.TimeoutError, asyncio.CancelledError, Exception
                    ):
                        await asyncio.wait_for(asyncio.shield(task), 2.0)
            if mqtt_task is not None:
                mqtt_task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await mqtt_task
            if self.session is not None:
                await self.session.close()
        result.record_dir = self._write_record(result)
        return result

    def _start_mqtt(self) -> asyncio.Task[None]:
        from offboard.tank.mqtt import MqttTankSource

        mqtt = self.profile.tank.mqtt
        if mqtt is None:
            raise ConfigError("tank.mqtt: tank.source = 'mqtt' needs a [tank.mqtt] table")

        def on_reading(received_s: float, volume_l: float, sensor_t: float | None) -> None:
            self._queue_tank(received_s, volume_l, "mqtt", sensor_t)

        return asyncio.create_task(MqttTankSource(mqtt, on_reading).run())

    def _on_telemetry(self, part: str, msg: Any) -> None:
        if self.session is None:
            return
        decoder = self.session.decoder
        if part == "link_event":
            self._event(self._flight_time_s, "link", str(msg))
            return
        if part == "position" and self._vehicle_ticker is not None:
            self._vehicle_ticker.notify()
        elif part == "tank" and decoder.tank is not None:
            reading = decoder.tank
            if self.profile.tank.source == reading.source:
                self._queue_tank(reading.received_s, reading.liquid_volume_l, reading.source, None)

    def _queue_tank(
        self, received_s: float, volume_l: float, source: str, stamp: float | None
    ) -> None:
        self._pending_tank.append((received_s if stamp is None else stamp, volume_l, source))
        self._last_tank_reported_l = volume_l

    def _tank_reading(self) -> float | None:
        return self._last_tank_reported_l if self._pending_tank else None

    # --- before the loop --------------------------------------------------------------

    async def _fly(self, session: Session) -> FlightResult:
        profile, recorder = self.profile, self.recorder
        assert recorder is not None
        link = session.link
        waiting = ConsoleStatus(self.console_enabled)
        try:
            self.driver = driver = await connect_driver(
                link, profile, self.url, self.controller is None, waiting.update_waiting
            )
            # PX4 drops roll/pitch rate feed-forward: the attitude lead then covers the lag
            self.step.rates_reach_attitude_loop = driver.uses_roll_pitch_rates
            recorder.event(0.0, "autopilot", f"{driver.name} system {link.target_system}")
            logger.info("autopilot: %s (system %s)", driver.name, link.target_system)
            recorder.summary["autopilot_identity"] = await record_identity(link, profile)
            report = await check_vehicle(
                driver,
                session.decoder,
                profile,
                self._tank_reading,
                self.tank_estimator,
                waiting.update_waiting,
            )
        finally:
            waiting.stop()
        await prepare_takeover(
            profile,
            driver,
            session.decoder,
            self.step,
            self.tank_estimator.estimate.total_mass_kg,
            report,
        )
        recorder.summary["checks"] = [c.__dict__ for c in report.checks]
        recorder.summary["autopilot"] = driver.name
        for check in report.checks:
            recorder.event(
                0.0, "check", f"{check.name}: {'ok' if check.ok else 'FAIL'} {check.detail}"
            )
            if not check.ok:  # the pilot sees the findings before anything moves
                session.ground_station.event("finding", f"{check.name}: {check.detail}")
        if report.refused:
            reason = "; ".join(f"{c.name}: {c.detail}" for c in report.refused)
            session.ground_station.event("refused", reason)
            raise PreflightRefused(reason)
        record_problem = recorder.check_writable()
        if record_problem is not None:
            raise PreflightRefused(f"record: {record_problem}")
        if self.options.dry_run:
            return FlightResult(Outcome.DRY_RUN_OK, "all checks passed; not armed (dry run)", None)
        refuse_if_moving(session.decoder, profile)
        return await self._control_loop(session, driver)

    # --- the loop ---------------------------------------------------------------------

    async def _control_loop(self, session: Session, driver: AutopilotDriver) -> FlightResult:
        ticker = WallTicker(self.period_s, self.stats, spin_s=self.options.spin_s)
        status = ConsoleStatus(self.console_enabled)
        self._set_realtime_priority()
        self._streaming = True
        watchdog = self._spawn(self._setpoint_watchdog(driver))
        try:
            try:
                return await self._loop(session, driver, ticker, status)
            except (HandBack, asyncio.CancelledError):
                raise
            except Exception as exc:
                logger.exception("flight loop failed")
                raise HandBack(
                    self.profile.failsafe.on_control_fault if self.supervisor.armed_once else None,
                    f"internal error: {type(exc).__name__}: {exc}",
                ) from exc
        except HandBack as hb:
            return await self._hand_back(driver, hb.action, hb.reason, hb.outcome)
        finally:
            self._streaming = False
            watchdog.cancel()
            status.stop()

    async def _hand_back(
        self, driver: AutopilotDriver, action: str | None, reason: str, outcome: Outcome
    ) -> FlightResult:
        assert self.recorder is not None
        self._streaming = False
        t = self._flight_time_s
        self._event(t, "failsafe", reason)
        logger.warning("handing back (%s): %s", action, reason)
        pump_off = asyncio.ensure_future(self._pump(False))  # always, whatever we believe
        if action is not None:
            result = await self._persistent_hand_back(driver, action)
            self._event(t, "hand_back", f"{action}: {result.value}")
        await pump_off
        if outcome is Outcome.HANDED_BACK and not self.supervisor.armed_once:
            outcome = Outcome.ABORTED  # nothing was armed: nothing to hand back
        return FlightResult(outcome, reason, None)

    async def _next_tick(self, ticker: WallTicker, decoder: TelemetryDecoder) -> _Tick:
        """Wait for the next tick of the loop clock."""
        if self._vehicle_ticker is not None:
            failsafe = self.profile.failsafe
            fresh = await self._vehicle_ticker.next(
                max(failsafe.telemetry_timeout_s, self.options.vehicle_clock_wall_timeout_s)
            )
            state = decoder.state()
            if not fresh:
                return _Tick(False, state.vehicle_time_s, None, state)
            now = state.vehicle_time_s
            return _Tick(True, now, self._vehicle_ticker.vehicle_dt(now), state)
        await ticker.next()
        return _Tick(True, time.monotonic(), ticker.last_period_s, decoder.state())

    async def _loop(
        self,
        session: Session,
        driver: AutopilotDriver,
        ticker: WallTicker,
        status: ConsoleStatus,
    ) -> FlightResult:
        profile, supervisor = self.profile, self.supervisor
        link, decoder = session.link, session.decoder
        vehicle_clock = self._vehicle_ticker is not None
        engage_task: asyncio.Task[None] | None = None
        last_now: float | None = None
        last_tick_wall: float | None = None
        pump_on = False
        est = self.tank_estimator
        q_idle: np.ndarray | None = None
        dt = self.period_s
        stalled = False
        command: Command | None
        while True:
            tick = await self._next_tick(ticker, decoder)
            state, now = tick.state, tick.now
            if tick.fresh and tick.period_s is not None and tick.period_s <= 0.0:
                continue  # vehicle clock: the same timestamp again
            t_compute = time.perf_counter()
            wall = time.monotonic()
            loop_gap_s = 0.0 if last_tick_wall is None else wall - last_tick_wall
            last_tick_wall = wall
            if tick.fresh:
                dt = self.period_s if last_now is None else now - last_now
                dt = min(max(dt, 0.2 * self.period_s), 5.0 * self.period_s)
                last_now = now
            self._flight_time_s = supervisor.flight_time_s(now)
            # once armed the vehicle's address is fixed: a "new" one is an impostor
            link.peer_change_allowed = not supervisor.armed_once
            link_problem = self._link_quality(link, wall)
            if link_problem is not None and supervisor.armed_once:
                raise HandBack(profile.failsafe.on_link_degraded, link_problem)
            hb = link.heartbeat
            if vehicle_clock and hb is not None:
                heartbeat_age_s = decoder.latest_vehicle_time_s - hb.vehicle_time_s
            else:
                heartbeat_age_s = math.nan if hb is None else wall - hb.received_s
            if engage_task is None:
                engage = EngageStatus.NOT_STARTED
            elif not engage_task.done():
                engage = EngageStatus.RUNNING
            elif engage_task.exception() is not None:
                engage = EngageStatus.FAILED
            else:
                engage = EngageStatus.DONE
            snapshot = Snapshot(
                now=now,
                wall_s=wall,
                telemetry_fresh=tick.fresh,
                state_age_s=wall - state.received_s,
                vehicle_age_s=decoder.latest_vehicle_time_s - state.vehicle_time_s,
                heartbeat_age_s=heartbeat_age_s,
                loop_gap_s=loop_gap_s,
                armed=None if hb is None else hb.armed,
                engaged=driver.is_engaged(),
                mode_name=driver.mode_name(),
                stop_reason=self._stop_reason,
                watchdog_reason=self._watchdog_reason,
                engage=engage,
                engage_error=_task_error(engage_task),
                on_ground=decoder.on_ground,
            )
            if not supervisor.flying or not tick.fresh:
                decision = supervisor.step(snapshot)
                self._record_events(decision)
                if decision.do is Do.SKIP:
                    continue
                if decision.do is Do.HAND_BACK:
                    return await self._hand_back(
                        driver,
                        decision.action,
                        decision.reason,
                        decision.outcome or Outcome.ABORTED,
                    )
                if q_idle is None:
                    q_idle = quat_from_euler(0.0, 0.0, state.yaw_rad)
                if decision.do is Do.RESTART_PRESTREAM:
                    if engage_task is not None and not engage_task.done():
                        engage_task.cancel()
                    engage_task = None
                    if not stalled:  # one event per stall, however many ticks it lasts
                        self._event(0.0, "prestream", f"restarted: {decision.reason}")
                        logger.warning("pre-stream restarted: %s", decision.reason)
                    stalled = True
                    self._send(self.step.idle(quat_from_euler(0.0, 0.0, state.yaw_rad)), state)
                    continue
                stalled = False
                self._update_mass(est, dt, state, driver, pump_on)
                mass = est.estimate
                if decision.do is Do.START_ENGAGE:
                    engage_task = self._spawn(
                        engage_and_arm(
                            driver,
                            decoder,
                            profile.flight,
                            profile.autopilot.engage_patience_s,
                        )
                    )
                if decision.do is not Do.TAKE_OFF:
                    airborne_start = profile.flight.takeoff == "airborne"
                    hover = (
                        self.step.hover_thrust_norm(mass.total_mass_kg) if airborne_start else 0.0
                    )
                    command = self.step.idle(q_idle, hover)
                    self._send(command, state)
                    self._record(
                        tick_row(
                            0.0, "prestream", state, None, mass, command, False,
                            self._last_tank_reported_l, self.step.thrust_model.thrust_scale_n,
                            tick.period_s, snapshot.state_age_s,
                        ),
                        tick.period_s,
                        snapshot.state_age_s,
                        t_compute,
                    )  # fmt: skip
                    continue
                self._take_off(state, driver, decoder.home_enu_m)
                self._flight_time_s = 0.0
            else:
                self._update_mass(est, dt, state, driver, pump_on)
                mass = est.estimate
            plan = self.plan
            assert plan is not None
            flight_t = self._flight_time_s
            phase = plan.phase(flight_t)
            session.ground_station.phase(phase)
            ref = plan.sample(flight_t)
            offset = state.position_enu_m - plan.start_enu_m
            tank_fault = None
            if (
                not mass.healthy
                and mass.fault is not TankFault.NO_DATA
                and profile.tank.source != "none"
            ):
                tank_fault = mass.fault
            decision = supervisor.step(
                dataclasses.replace(
                    snapshot,
                    plan_phase=phase,
                    height_above_ground_m=float(state.position_enu_m[2] - plan.ground_z_m),
                    vertical_speed_mps=float(state.velocity_enu_mps[2]),
                    distance_from_start_m=math.hypot(offset[0], offset[1]),
                    height_above_start_m=float(offset[2]),
                    tank_fault=tank_fault,
                )
            )
            self._record_events(decision, flight_t)
            if decision.do is Do.HAND_BACK:
                return await self._hand_back(
                    driver, decision.action, decision.reason, decision.outcome or Outcome.ABORTED
                )
            airborne = state.position_enu_m[2] - plan.ground_z_m > 0.3
            # pump: on over the field, off in turns, and off for good once empty
            want_pump = ref.pump_on and mass.liquid_volume_l > EMPTY_TANK_L and airborne
            if want_pump != pump_on:
                pump_on = want_pump
                self._spawn(self._pump(pump_on))
                self._event(
                    flight_t, "pump", "on" if pump_on else f"off ({mass.liquid_volume_l:.2f} L)"
                )
            if decision.do is not Do.FLY:  # on the ground after the plan
                command = self.step.ground(dt, state.yaw_rad, profile.flight.touchdown_hold_s)
                self._send(command, state)
                self._record(
                    tick_row(
                        flight_t, "landed", state, ref, mass, command, pump_on,
                        self._last_tank_reported_l, self.step.thrust_model.thrust_scale_n,
                        tick.period_s, snapshot.state_age_s,
                    ),
                    tick.period_s,
                    snapshot.state_age_s,
                    t_compute,
                )  # fmt: skip
                if decision.do is Do.DISARM:
                    self._spawn(driver.arm(False))
                if decision.do is Do.COMPLETE:
                    self._event(flight_t, "completed", decision.reason)
                    return FlightResult(Outcome.COMPLETED, decision.reason, None)
                continue
            self.step.learn(dt, state, mass, airborne)
            command = None
            if self.controller is None:
                self._send_position(ref)
            else:
                try:
                    command = self.step.compute(dt, state, ref, mass)
                except ControlFault as exc:
                    raise HandBack(profile.failsafe.on_control_fault, str(exc)) from None
                self._send(command, state)
            self._record(
                tick_row(
                    flight_t, phase, state, ref, mass, command, pump_on,
                    self._last_tank_reported_l, self.step.thrust_model.thrust_scale_n,
                    tick.period_s, snapshot.state_age_s,
                ),
                tick.period_s,
                snapshot.state_age_s,
                t_compute,
            )  # fmt: skip
            publish_values(session.ground_station, tick.now, state, ref, mass, command)
            if status.due():
                status.update(
                    status_line(
                        driver.mode_name(), phase, flight_t, state, ref, mass, command, self.stats
                    )
                )

    def _update_mass(
        self,
        est: TankMassEstimator,
        dt: float,
        state: VehicleState,
        driver: AutopilotDriver,
        pump_on: bool,
    ) -> None:
        for stamp, volume, source in self._pending_tank:
            est.update_level(stamp, volume, source)
        self._pending_tank.clear()
        tank = self.profile.tank
        ground_speed = float(np.hypot(*state.velocity_enu_mps[:2]))
        flow_cmd = driver.pump_flow_lpm(
            pump_on, ground_speed, tank.pump_flow_lpm, tank.pump_max_flow_lpm
        )
        est.predict(dt, flow_cmd)

    def _take_off(
        self, state: VehicleState, driver: AutopilotDriver, home_enu_m: np.ndarray | None
    ) -> None:
        ground_z_m = ground_height_m(self.profile, state, home_enu_m)
        plan, self.mission = build_plan(self.profile, state, ground_z_m)
        self.plan = plan
        if driver.position_targets and self.profile.flight.takeoff != "airborne":
            climb_to = plan.sample(plan.t_mission_start_s).position_enu_m[2] - ground_z_m
            self._spawn(self._lift_off(driver, float(climb_to)))
        self.step.reset(state.q_body_to_enu)
        if self.recorder is not None:
            self.recorder.summary["start_enu_m"] = state.position_enu_m.tolist()
        self._event(
            0.0, "engaged", f"{driver.mode_name()} armed; flying {plan.duration_s:.1f} s plan"
        )
        logger.info("engaged and armed; plan %.1f s", plan.duration_s)

    async def _lift_off(self, driver: AutopilotDriver, height_m: float) -> None:
        result = await driver.lift_off(height_m)
        if not result.ok:
            logger.warning("take-off for position targets: %s", result.value)
        self._event(self._flight_time_s, "lift_off", f"{height_m:.1f} m: {result.value}")

    def _record_events(self, decision: Decision, flight_t: float = 0.0) -> None:
        for kind, text in decision.events:
            self._event(flight_t, kind, text)
            if kind == "tank_fault":
                logger.warning("tank sensor fault: %s; flying on the pump model", text)

    def _event(self, t_s: float, kind: str, text: str) -> None:
        if self.recorder is not None:
            self.recorder.event(t_s, kind, text)
        if self.session is not None:
            self.session.ground_station.event(kind, text)

    def _link_quality(self, link: VehicleLink, wall: float) -> str | None:
        """Sample the link's loss and round trip; the reason it is too poor, if it is."""
        link.sample_quality()
        self._link_loss = link.quality.loss_fraction
        self._link_round_trip_s = link.quality.round_trip_s(link.clock())
        # control.link_delay_s = "measured": the tick accounts for the last round trip
        self.step.set_link_delay(link.quality.last_round_trip_s)
        problem = self._link_monitor.check(wall, self._link_loss, self._link_round_trip_s)
        if problem is not None and self._link_warned is None:
            self._link_warned = problem
            logger.warning("%s", problem)
            self._event(self._flight_time_s, "link_quality", problem)
        elif problem is None:
            self._link_warned = None
        return problem

    def _record(
        self, values: dict[str, Any], period_s: float | None, age_s: float, t_compute: float
    ) -> None:
        compute_s = time.perf_counter() - t_compute
        values["compute_ms"] = compute_s * 1e3
        values["link_loss"] = self._link_loss
        values["round_trip_ms"] = self._link_round_trip_s * 1e3
        if self.recorder is not None:
            self.recorder.row(**values)
        self.stats.record(period_s, age_s, compute_s)

    # --- pieces -----------------------------------------------------------------------

    def _set_realtime_priority(self) -> None:
        priority = self.profile.control.realtime_priority
        if priority <= 0:
            return
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            self._event(0.0, "realtime", f"SCHED_FIFO priority {priority}")
        except (AttributeError, OSError) as exc:
            logger.warning("cannot get real-time priority %d: %s", priority, exc)
            self._event(0.0, "realtime", f"SCHED_FIFO {priority} refused: {exc}")

    async def _setpoint_watchdog(self, driver: AutopilotDriver) -> None:
        """The loop must send a setpoint at least every ``setpoint_watchdog_s``."""
        limit = self.supervisor.setpoint_gap_limit_s
        while True:
            await asyncio.sleep(limit / 4)
            if not self._streaming or math.isnan(self._last_setpoint_s):
                continue
            silence = time.monotonic() - self._last_setpoint_s
            if silence > limit:
                logger.error("setpoint watchdog: no setpoint for %.0f ms", silence * 1e3)
                self._event(
                    self._flight_time_s, "watchdog", f"no setpoint for {silence * 1e3:.0f} ms"
                )
                if not self.supervisor.armed_once:
                    # on the ground the loop's next tick sees the gap and starts the
                    # pre-stream again; nothing to hand back
                    self._last_setpoint_s = math.nan
                    continue
                self._watchdog_reason = f"setpoint watchdog: no setpoint for {silence * 1e3:.0f} ms"
                self._streaming = False
                action = self.profile.failsafe.on_control_fault
                result = await self._persistent_hand_back(driver, action)
                self._event(self._flight_time_s, "hand_back", f"{action}: {result.value}")
                return

    def _connected(self) -> tuple[VehicleLink, AutopilotDriver]:
        if self.session is None or self.driver is None:
            raise RuntimeError("no autopilot connected")
        return self.session.link, self.driver

    def _send(self, command: Command, state: VehicleState) -> None:
        link, driver = self._connected()
        target = attitude_target(
            command.q_body_to_enu,
            driver.thrust_to_wire(command.thrust_norm),
            command.body_rate_flu_radps,
            driver.body_rate_ignore_mask,
        )
        limits = self.profile.limits
        problem = check_setpoint(
            target.q_frd_to_ned, target.thrust, limits.max_tilt_rad, limits.max_thrust_norm
        )
        if problem is not None:
            raise HandBack(self.profile.failsafe.on_control_fault, f"setpoint guard: {problem}")
        if not self._streaming:
            return
        link.send(
            target.message(state.vehicle_time_s, link.target_system or 1, link.target_component)
        )
        self._last_setpoint_s = time.monotonic()

    def _send_position(self, ref: ReferenceSample) -> None:
        """The autopilot's own position controller flies the reference (baseline)."""
        link, _ = self._connected()
        try:
            msg = position_target_message(
                ref.position_enu_m,
                ref.velocity_enu_mps,
                ref.acceleration_enu_mps2,
                ref.yaw_rad,
                link.target_system or 1,
                link.target_component,
            )
        except ValueError as exc:
            raise HandBack(self.profile.failsafe.on_control_fault, str(exc)) from None
        if self._streaming:
            link.send(msg)
            self._last_setpoint_s = time.monotonic()

    async def _persistent_hand_back(self, driver: AutopilotDriver, action: str) -> CommandResult:
        names = HAND_BACK_MODE_NAMES[action]
        result, attempts = await until_confirmed(
            lambda: driver.hand_back(action), lambda: driver.mode_name() in names
        )
        if attempts > 1:
            self._event(self._flight_time_s, "hand_back_retry", f"{action}: {attempts} attempts")
        return result

    async def _pump(self, on: bool) -> None:
        driver = self.driver
        if driver is None:
            return
        fraction = self.profile.tank.pump_flow_lpm / self.profile.tank.pump_max_flow_lpm
        if on:
            result = await driver.pump(True, fraction)
        else:
            # no pump state on the wire to watch: ask until the autopilot acknowledges
            result, attempts = await until_confirmed(
                lambda: driver.pump(False, fraction), lambda: False
            )
            if attempts > 1:
                self._event(self._flight_time_s, "pump_retry", f"off: {attempts} attempts")
        if not result.ok:
            logger.warning("pump %s: %s", "on" if on else "off", result.value)
            self._event(self._flight_time_s, "pump", f"{'on' if on else 'off'}: {result.value}")

    def _write_record(self, result: FlightResult) -> Path | None:
        recorder = self.recorder
        if recorder is None:
            return None
        recorder.summary.update(
            {
                "profile": self.profile.name,
                # and on ours: the profile as flown (after --set), for a comparison
                "profile_values": self.profile.model_dump(mode="json"),
                "connect": self.url,
                "controller": self.controller_kind,
                "clock": self.clock_mode,
                "outcome": result.outcome.value,
                "reason": result.reason,
                "timing": self.stats.summary(),
                "tracking": recorder.tracking_errors(),
            }
        )
        recorder.summary["tank_final"] = {
            k: (v.value if isinstance(v, enum.Enum) else v)
            for k, v in self.tank_estimator.estimate.__dict__.items()
        }
        recorder.summary["thrust_scale_n"] = self.step.thrust_model.thrust_scale_n
        if self.session is not None:
            link = self.session.link
            recorder.summary["link"] = {
                **self.session.endpoint.stats.as_dict(),
                "foreign_frames": link.foreign_frames,
                "other_system_frames": link.other_system_frames,
                "peer_changes": link.peer_changes,
                "peer_changes_refused": link.peer_changes_refused,
                "timesync_replies": link.quality.replies,
                "last_round_trip_ms": link.quality.last_round_trip_s * 1e3,
            }
            # what shaped the flight on the autopilot's side (failsafe, guided, sprayer)
            recorder.summary["autopilot_params"] = dict(sorted(link.params_answered.items()))
        if self.signals_received:
            recorder.summary["signals"] = list(self.signals_received)
        tlog = None if self.session is None else getattr(self.session.endpoint, "tlog", None)
        if tlog is not None and getattr(tlog, "stopped_reason", None):
            recorder.problems.append(f"tlog stopped: {tlog.stopped_reason}")
        folder = recorder.write(png=self.profile.record.png and not self.options.dry_run)
        result.summary = recorder.summary
        result.record_problems = list(recorder.problems)
        for problem in recorder.problems:
            logger.error("flight record incomplete: %s", problem)
        return folder


def _task_error(task: asyncio.Task[None] | None) -> str | None:
    if task is None or not task.done() or task.cancelled():
        return None
    error = task.exception()
    return None if error is None else str(error)


async def fly(profile: Profile, options: FlightOptions | None = None) -> FlightResult:
    return await Flight(profile, options).run()


__all__ = [
    "EMPTY_TANK_L",
    "Flight",
    "FlightOptions",
    "FlightResult",
    "HandBack",
    "Outcome",
    "fly",
]
