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
import enum
import logging
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.controllers import make_controller
from offboard.app.plan import FlightPlan
from offboard.app.record import FlightRecorder
from offboard.app.step import Command, ControlFault, ControlStep, StepLimits, check_setpoint
from offboard.app.timing import LoopStats, VehicleTicker, WallTicker
from offboard.autopilot import (
    AutopilotDriver,
    CommandResult,
    PreflightRefused,
    PrepareReport,
    TelemetryDecoder,
    VehicleLink,
    VehicleState,
    driver_for,
)
from offboard.autopilot.telemetry import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from offboard.configuration import ConfigError
from offboard.estimation import HoverThrustEstimator, TankFault, TankMassEstimator
from offboard.frames import euler_from_quat, quat_enu_flu_to_ned_frd, quat_from_euler
from offboard.mavlink import MavlinkEndpoint, mavlink_dialect
from offboard.mavlink import SigningConfig as WireSigning
from offboard.missions import (
    CsvReference,
    HoverReference,
    PaperTrajectory,
    Reference,
    SprayPass,
)
from offboard.profile import Profile

logger = logging.getLogger(__name__)
mav = mavlink_dialect

# SET_ATTITUDE_TARGET type_mask: ignore the three body rates, use attitude + thrust
ATTITUDE_TYPE_MASK_IGNORE_RATES = 0b0000_0111
# SET_POSITION_TARGET_LOCAL_NED: position + velocity + acceleration + yaw, no yaw rate
POSITION_TYPE_MASK = 0b0000_1000_0000_0000
EMPTY_TANK_L = 0.05
# before arming, stale telemetry delays the take-off for up to this long, then aborts
GROUND_TELEMETRY_PATIENCE_S = 5.0


class Outcome(enum.Enum):
    COMPLETED = "completed"
    DRY_RUN_OK = "dry_run_ok"
    REFUSED = "refused"  # pre-flight checks failed; nothing was armed
    HANDED_BACK = "handed_back"  # a failsafe handed the vehicle to the autopilot
    PILOT_TOOK_OVER = "pilot_took_over"
    ABORTED = "aborted"  # stopped before take-off (Ctrl-C while waiting ...)

    @property
    def exit_code(self) -> int:
        return {
            Outcome.COMPLETED: 0,
            Outcome.DRY_RUN_OK: 0,
            Outcome.REFUSED: 3,
            Outcome.HANDED_BACK: 4,
            Outcome.PILOT_TOOK_OVER: 4,
            Outcome.ABORTED: 5,
        }[self]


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
    cut_telemetry_at_s: float | None = None  # fault injection (tests): drop position/attitude
    freeze_tank_at_s: float | None = None  # fault injection (tests): the tank reading freezes
    # --clock vehicle: how long (wall) without a fresh position counts as lost; longer
    # than the wall timeout because a loaded simulator may run slower than real time
    vehicle_clock_wall_timeout_s: float = 1.0


@dataclass
class FlightResult:
    outcome: Outcome
    reason: str
    record_dir: Path | None
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return self.outcome.exit_code


class HandBack(Exception):
    """Raised inside the loop to end the flight through a failsafe."""

    def __init__(self, action: str | None, reason: str, outcome: Outcome = Outcome.HANDED_BACK):
        super().__init__(reason)
        self.action = action
        self.reason = reason
        self.outcome = outcome


def build_mission(profile: Profile) -> Reference:
    mission = profile.mission
    if mission.kind == "hover":
        h = mission.hover
        return HoverReference(
            position_enu_m=np.array(h.position_enu_m),
            yaw_rad=h.yaw_rad,
            duration_s=h.duration_s,
            pump_on=h.pump_on,
        )
    if mission.kind == "paper":
        return PaperTrajectory(duration_s=mission.paper.duration_s)
    if mission.kind == "spray_pass":
        return SprayPass(mission.spray_pass)
    if mission.kind == "csv":
        assert mission.csv is not None
        try:
            return CsvReference(mission.csv.path, default_yaw_rad=mission.csv.default_yaw_rad)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"mission.csv.path: {exc}") from None
    raise ConfigError(f"mission.kind: unknown {mission.kind!r}")


def load_signing(profile: Profile) -> WireSigning | None:
    signing = profile.connection.signing
    if not signing.enabled:
        return None
    assert signing.key_file is not None
    try:
        text = signing.key_file.read_text().strip()
        key = bytes.fromhex(text)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"connection.signing.key_file: {exc}") from None
    if len(key) != 32:
        raise ConfigError("connection.signing.key_file: key must be 64 hex characters (32 bytes)")
    return WireSigning(key, link_id=signing.link_id, accept_unsigned=signing.accept_unsigned)


class Flight:
    def __init__(self, profile: Profile, options: FlightOptions | None = None) -> None:
        self.profile = profile
        self.options = options or FlightOptions()
        opts = self.options
        self.url = opts.connect_url or profile.connection.url
        self.clock_mode = opts.clock or profile.control.clock
        self.controller_kind = opts.controller or profile.control.controller
        self.console_enabled = profile.record.console if opts.console is None else opts.console
        self.period_s = 1.0 / profile.control.rate_hz
        self.stats = LoopStats(self.period_s)
        self._stop_reason: str | None = None
        self._side_tasks: set[asyncio.Task] = set()
        self.link: VehicleLink | None = None
        self.driver: AutopilotDriver | None = None
        self.recorder: FlightRecorder | None = None
        self._pending_tank: list[tuple[float, float, str]] = []
        self._last_tank_reported_l = math.nan
        self._tank_sensor_stamp = 0.0
        self._streaming = False
        self._last_setpoint_s = math.nan
        self.status_line = ""
        # validate what can be validated before touching the link
        self.mission = build_mission(profile)
        self.signing = load_signing(profile)
        if self.controller_kind != "autopilot_cascade":
            gains_file = getattr(profile.control.gains, self.controller_kind)
            self.controller = make_controller(self.controller_kind, gains_file)
        else:
            self.controller = None

    # --- control from outside ---------------------------------------------------------

    def request_stop(self, reason: str = "interrupted") -> None:
        if self._stop_reason is None:
            self._stop_reason = reason
            logger.warning("stop requested: %s", reason)

    def _spawn(self, coro) -> asyncio.Task:
        task = asyncio.create_task(coro)
        self._side_tasks.add(task)
        task.add_done_callback(self._side_tasks.discard)
        return task

    # --- the flight -------------------------------------------------------------------

    async def run(self) -> FlightResult:
        profile = self.profile
        record_root = self.options.record_dir or profile.record.dir
        self.recorder = FlightRecorder(record_root, profile.name)
        loop = asyncio.get_running_loop()
        installed: list[int] = []
        if self.options.install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.add_signal_handler(sig, self.request_stop, f"signal {sig.name}")
                    installed.append(sig)
        endpoint = None
        mqtt_task = None
        result: FlightResult
        try:
            endpoint = await MavlinkEndpoint.open(
                self.url,
                source_system=profile.connection.source_system,
                source_component=profile.connection.source_component,
                signing=self.signing,
                tlog=self.recorder.tlog_path if profile.record.tlog else None,
                connect_timeout_s=profile.connection.connect_timeout_s,
            )
            self.recorder.event(0.0, "link", f"opened {self.url}")
            tank = profile.tank
            self.decoder = TelemetryDecoder(
                max_speed_mps=max(profile.limits.max_speed_mps * 2.0, 5.0),
                tank_capacity_l=tank.capacity_l,
                fuel_status_id=tank.fuel_status_id,
                battery_id=tank.battery_id,
            )
            self.link = VehicleLink(
                endpoint,
                self.decoder,
                target_system=profile.connection.target_system,
                command_timeout_s=profile.connection.command_timeout_s,
                command_retries=profile.connection.command_retries,
            )
            self.link.add_listener(self._on_telemetry)
            self.link.start_heartbeat()
            if tank.source == "mqtt":
                mqtt_task = self._start_mqtt()
            result = await self._fly()
        except PreflightRefused as exc:
            result = FlightResult(Outcome.REFUSED, str(exc), self.recorder.folder)
        except OSError as exc:
            result = FlightResult(Outcome.REFUSED, f"link: {exc}", self.recorder.folder)
        except ConfigError as exc:
            result = FlightResult(Outcome.REFUSED, str(exc), self.recorder.folder)
        except Exception as exc:  # before the control loop: nothing is armed
            logger.exception("flight aborted")
            result = FlightResult(
                Outcome.ABORTED, f"internal error: {type(exc).__name__}: {exc}", None
            )
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)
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
            if self.link is not None:
                await self.link.stop()
            if endpoint is not None:
                await endpoint.close()
                if endpoint.tlog is not None:
                    endpoint.tlog.close()
        result.record_dir = self._write_record(result)
        return result

    def _start_mqtt(self) -> asyncio.Task:
        from offboard.tank.mqtt import MqttTankSource

        assert self.profile.tank.mqtt is not None

        def on_reading(received_s: float, volume_l: float, sensor_t: float | None) -> None:
            self._queue_tank(received_s, volume_l, "mqtt", sensor_t)

        self.mqtt_source = MqttTankSource(self.profile.tank.mqtt, on_reading)
        return asyncio.create_task(self.mqtt_source.run())

    def _on_telemetry(self, part: str, msg: Any) -> None:
        if part == "position" and hasattr(self, "_vehicle_ticker"):
            self._vehicle_ticker.notify()
        elif part == "tank" and self.decoder.tank is not None:
            reading = self.decoder.tank
            if self.profile.tank.source == reading.source:
                self._queue_tank(reading.received_s, reading.liquid_volume_l, reading.source, None)

    _frozen_tank_l: float | None = None

    def _queue_tank(self, received_s: float, volume_l: float, source: str, stamp: float | None):
        freeze_at = self.options.freeze_tank_at_s
        if freeze_at is not None and self._armed_once and self._flight_time_s >= freeze_at:
            if self._frozen_tank_l is None:
                self._frozen_tank_l = volume_l
            volume_l = self._frozen_tank_l
        self._pending_tank.append((received_s if stamp is None else stamp, volume_l, source))
        self._last_tank_reported_l = volume_l

    # --- phases -----------------------------------------------------------------------

    async def _fly(self) -> FlightResult:
        profile = self.profile
        link, recorder = self.link, self.recorder
        assert link is not None and recorder is not None
        try:
            await asyncio.wait_for(
                link.autopilot_heartbeat.wait(), profile.connection.connect_timeout_s
            )
        except TimeoutError:
            timeout_s = profile.connection.connect_timeout_s
            raise PreflightRefused(
                f"no autopilot HEARTBEAT on {self.url} within {timeout_s:.0f} s"
            ) from None
        expected = {"px4": MAV_AUTOPILOT_PX4, "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA}
        want = profile.autopilot.expect
        if want != "any" and link.autopilot != expected[want]:
            raise PreflightRefused(
                f"profile expects {want}, the vehicle reports autopilot {link.autopilot}"
            )
        self.driver = driver = driver_for(
            link,
            profile.autopilot.telemetry_rate_hz,
            profile.autopilot.guid_options_policy,
            profile.tank.px4_actuator_index,
            profile.tank.px4_actuator_range,
        )
        if self.controller is None and hasattr(driver, "position_targets"):
            driver.position_targets = True
        recorder.event(0.0, "autopilot", f"{driver.name} system {link.target_system}")
        logger.info("autopilot: %s (system %s)", driver.name, link.target_system)
        await driver.request_streams(profile.tank.source)
        report = PrepareReport()
        await driver.prepare(report, profile.autopilot.check_failsafe_params)
        await self._wait_for_state(report)
        await self._wait_for_tank(report)
        recorder.summary["checks"] = [c.__dict__ for c in report.checks]
        recorder.summary["autopilot"] = driver.name
        self._tank_estimator = TankMassEstimator(
            profile.tank.estimator_config(profile.vehicle.dry_mass_kg)
        )
        for check in report.checks:
            recorder.event(
                0.0, "check", f"{check.name}: {'ok' if check.ok else 'FAIL'} {check.detail}"
            )
        if report.refused:
            raise PreflightRefused("; ".join(f"{c.name}: {c.detail}" for c in report.refused))
        if self.options.dry_run:
            return FlightResult(Outcome.DRY_RUN_OK, "all checks passed; not armed (dry run)", None)
        hb = link.heartbeat
        if hb is not None and hb.armed and profile.flight.takeoff == "offboard":
            state = self.decoder.state()
            if state.position_enu_m[2] - 0 > 0.5 and abs(state.velocity_enu_mps[2]) > 0.3:
                raise PreflightRefused("vehicle is already armed and moving; takeoff = 'airborne'?")
        return await self._control_loop()

    async def _wait_for_state(self, report: PrepareReport) -> None:
        deadline = time.monotonic() + self.profile.autopilot.ready_timeout_s
        while not self.decoder.has_state:
            if time.monotonic() > deadline:
                report.add("telemetry", False, "no LOCAL_POSITION_NED + attitude telemetry")
                return
            await asyncio.sleep(0.05)
        state = self.decoder.state()
        fine = bool(np.all(np.isfinite(state.position_enu_m)))
        report.add(
            "telemetry", fine, f"position {np.round(state.position_enu_m, 2).tolist()} m ENU"
        )

    async def _wait_for_tank(self, report: PrepareReport) -> None:
        source = self.profile.tank.source
        if source == "none":
            report.add("tank", True, "no tank sensor; mass from the pump model only", fatal=False)
            return
        deadline = time.monotonic() + 5.0
        while not self._pending_tank and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self._pending_tank:
            report.add("tank", True, f"{source}: {self._last_tank_reported_l:.2f} L")
        else:
            report.add(
                "tank", False, f"no {source} reading yet; the model starts full", fatal=False
            )

    # --- the loop ---------------------------------------------------------------------

    async def _control_loop(self) -> FlightResult:
        profile = self.profile
        limits = profile.limits
        thrust_model = HoverThrustEstimator(profile.vehicle.thrust_config())
        self.step = ControlStep(
            self.controller,
            thrust_model,
            StepLimits(
                max_tilt_rad=limits.max_tilt_rad,
                min_thrust_norm=limits.min_thrust_norm,
                max_thrust_norm=limits.max_thrust_norm,
                max_attitude_rate_radps=math.radians(limits.max_attitude_rate_dps),
            ),
            learn_thrust=profile.vehicle.learn_thrust,
        )
        if self.controller is not None:
            self.step.warm_up(self._tank_estimator.estimate)
        if self.clock_mode == "vehicle":
            self._vehicle_ticker = VehicleTicker(self.stats)
        ticker = WallTicker(self.period_s, self.stats, spin_s=self.options.spin_s)
        status = _ConsoleStatus(self.console_enabled)
        self._set_realtime_priority()
        self._streaming = True
        watchdog = self._spawn(self._setpoint_watchdog())
        try:
            try:
                return await self._loop(ticker, status)
            except (HandBack, asyncio.CancelledError):
                raise
            except Exception as exc:
                logger.exception("flight loop failed")
                raise HandBack(
                    self.profile.failsafe.on_control_fault if self._armed_once else None,
                    f"internal error: {type(exc).__name__}: {exc}",
                ) from exc
        except HandBack as hb:
            self._streaming = False
            t = self._flight_time_s
            self.recorder.event(t, "failsafe", hb.reason)
            logger.warning("handing back (%s): %s", hb.action, hb.reason)
            if hb.action is not None:
                result = await self.driver.hand_back(hb.action)
                self.recorder.event(t, "hand_back", f"{hb.action}: {result.value}")
            await self._pump(False)
            outcome = hb.outcome
            if outcome is Outcome.HANDED_BACK and not self._armed_once:
                outcome = Outcome.ABORTED  # nothing was armed: nothing to hand back
            return FlightResult(outcome, hb.reason, None)
        finally:
            self._streaming = False
            watchdog.cancel()
            status.stop()

    _flight_time_s = 0.0
    _armed_once = False
    _watchdog_reason: str | None = None

    async def _loop(self, ticker: WallTicker, status: _ConsoleStatus) -> FlightResult:
        profile, driver, link = self.profile, self.driver, self.link
        failsafe = profile.failsafe
        vehicle_clock = self.clock_mode == "vehicle"
        prestream_s = profile.autopilot.offboard_prestream_s
        engage_task: asyncio.Task | None = None
        armed_once = False
        flying = False
        plan: FlightPlan | None = None
        t0: float | None = None  # flight clock origin (vehicle or wall seconds)
        stream_t0: float | None = None
        last_now: float | None = None
        touchdown_since: float | None = None
        landed_at: float | None = None
        disarm_task: asyncio.Task | None = None
        pump_on = False
        not_engaged_since: float | None = None
        est = self._tank_estimator
        q_idle = None
        while True:
            # --- wait for the next tick ----------------------------------------------
            if vehicle_clock:
                fresh = await self._vehicle_ticker.next(
                    max(failsafe.telemetry_timeout_s, self.options.vehicle_clock_wall_timeout_s)
                )
                if not fresh:
                    if flying:
                        raise HandBack(failsafe.on_telemetry_lost, "telemetry lost (no position)")
                    if engage_task is None and stream_t0 is None:
                        continue
                    raise HandBack(failsafe.on_telemetry_lost, "telemetry lost before take-off")
                state = self.decoder.state()
                now = state.vehicle_time_s
                period = self._vehicle_ticker.vehicle_dt(now)
                if period is not None and period <= 0.0:
                    continue
            else:
                await ticker.next()
                now = time.monotonic()
                period = ticker.last_period_s
                state = self.decoder.state()
            t_compute = time.perf_counter()
            wall = time.monotonic()
            dt = self.period_s if last_now is None else now - last_now
            dt = min(max(dt, 0.2 * self.period_s), 5.0 * self.period_s)
            last_now = now
            if stream_t0 is None:
                stream_t0 = now
            flight_t = 0.0 if t0 is None else now - t0
            self._flight_time_s = flight_t
            if (
                self.options.cut_telemetry_at_s is not None
                and flight_t >= self.options.cut_telemetry_at_s
            ):
                link.drop_types = frozenset(
                    {"LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION"}
                )

            # --- failsafes -----------------------------------------------------------
            if self._watchdog_reason is not None:
                raise HandBack(None, self._watchdog_reason)  # it has handed back already
            if self._stop_reason is not None:
                if flying or armed_once:
                    raise HandBack(failsafe.on_interrupt, self._stop_reason)
                raise HandBack(None, self._stop_reason, Outcome.ABORTED)
            state_age_s = wall - state.received_s
            vehicle_age_s = self.decoder.latest_vehicle_time_s - state.vehicle_time_s
            wall_limit_s = failsafe.telemetry_timeout_s
            if vehicle_clock:
                wall_limit_s = max(wall_limit_s, self.options.vehicle_clock_wall_timeout_s)
            if state_age_s > wall_limit_s or vehicle_age_s > failsafe.telemetry_timeout_s:
                if armed_once or state_age_s > GROUND_TELEMETRY_PATIENCE_S:
                    raise HandBack(
                        failsafe.on_telemetry_lost if armed_once else None,
                        f"telemetry stale ({state_age_s * 1e3:.0f} ms)",
                    )
                # on the ground, not armed: a glitch only restarts the pre-stream
                if engage_task is None:
                    stream_t0 = now
                self._send(self.step.idle(quat_from_euler(0.0, 0.0, state.yaw_rad)), state)
                continue
            hb = link.heartbeat
            if vehicle_clock and hb is not None:
                heartbeat_age_s = self.decoder.latest_vehicle_time_s - hb.vehicle_time_s
            else:
                heartbeat_age_s = math.nan if hb is None else wall - hb.received_s
            if heartbeat_age_s > profile.connection.heartbeat_lost_s:
                raise HandBack(
                    failsafe.on_heartbeat_lost if armed_once else None, "autopilot heartbeat lost"
                )

            # --- mass -----------------------------------------------------------------
            for stamp, volume, source in self._pending_tank:
                est.update_level(stamp, volume, source)
            self._pending_tank.clear()
            ground_speed = float(np.hypot(*state.velocity_enu_mps[:2]))
            flow_cmd = driver.pump_flow_lpm(
                pump_on, ground_speed, profile.tank.pump_flow_lpm, profile.tank.pump_max_flow_lpm
            )
            est.predict(dt, flow_cmd)
            mass = est.estimate

            # --- engage / arm ---------------------------------------------------------
            if q_idle is None:
                yaw = state.yaw_rad
                q_idle = quat_from_euler(0.0, 0.0, yaw)
            if not flying:
                airborne_start = profile.flight.takeoff == "airborne"
                if engage_task is None and now - stream_t0 >= prestream_s:
                    engage_task = self._spawn(self._engage_and_arm())
                if engage_task is not None and engage_task.done():
                    error = engage_task.exception()
                    if error is not None:
                        raise HandBack(None, f"engage failed: {error}", Outcome.REFUSED)
                    armed_once = True
                    self._armed_once = True
                    flying = True
                    t0 = now
                    flight_t = 0.0
                    plan = FlightPlan(
                        self.mission,
                        state.position_enu_m,
                        relative_to_start=profile.mission.relative_to_start,
                        climb_speed_mps=profile.mission.climb_speed_mps,
                        land_speed_mps=profile.mission.land_speed_mps,
                        land=profile.flight.landing == "offboard",
                        # taken over in the air: heights are above the local origin
                        ground_z_m=0.0 if airborne_start else None,
                    )
                    self.plan = plan
                    self.step.reset(state.q_body_to_enu)
                    self.recorder.summary["start_enu_m"] = state.position_enu_m.tolist()
                    self.recorder.event(
                        0.0,
                        "engaged",
                        f"{driver.mode_name()} armed; flying {plan.duration_s:.1f} s plan",
                    )
                    logger.info("engaged and armed; plan %.1f s", plan.duration_s)
                else:
                    hover = (
                        self.step.hover_thrust_norm(mass.total_mass_kg) if airborne_start else 0.0
                    )
                    command = self.step.idle(q_idle, hover)
                    self._send(command, state)
                    self._record(
                        flight_t,
                        now,
                        "prestream",
                        state,
                        None,
                        mass,
                        command,
                        False,
                        period,
                        state_age_s,
                        t_compute,
                    )
                    continue

            # --- flying ---------------------------------------------------------------
            assert plan is not None
            if not driver.is_engaged() or (hb is not None and not hb.armed):
                not_engaged_since = not_engaged_since if not_engaged_since is not None else wall
                if wall - not_engaged_since > 0.1 and landed_at is None:
                    raise HandBack(
                        None,
                        f"pilot or autopilot took over (mode {driver.mode_name()})",
                        Outcome.PILOT_TOOK_OVER,
                    )
            else:
                not_engaged_since = None
            phase = plan.phase(flight_t)
            ref = plan.sample(flight_t)
            self._check_geofence(state, plan)
            if phase in ("hold",) and profile.flight.landing != "offboard":
                raise HandBack(profile.flight.landing, "mission complete", Outcome.COMPLETED)
            airborne = state.position_enu_m[2] - plan.ground_z_m > 0.3
            if (
                not mass.healthy
                and mass.fault not in (TankFault.NO_DATA,)
                and profile.tank.source != "none"
            ):
                self._tank_fault(flight_t, mass.fault)
            # pump: on over the field, off in turns, and off for good once empty
            want_pump = ref.pump_on and mass.liquid_volume_l > EMPTY_TANK_L and airborne
            if want_pump != pump_on:
                pump_on = want_pump
                self._spawn(self._pump(pump_on))
                self.recorder.event(
                    flight_t, "pump", "on" if pump_on else f"off ({mass.liquid_volume_l:.2f} L)"
                )
            if phase == "landed":
                slow = abs(state.velocity_enu_mps[2]) < profile.flight.touchdown_speed_mps
                low = state.position_enu_m[2] - plan.ground_z_m < 0.25
                if slow and low:
                    touchdown_since = touchdown_since if touchdown_since is not None else now
                    if (
                        now - touchdown_since >= profile.flight.touchdown_hold_s
                        and landed_at is None
                    ):
                        landed_at = now
                        self.recorder.event(flight_t, "touchdown", "landed; disarming")
                else:
                    touchdown_since = None
            if landed_at is not None:
                command = self.step.idle(state.q_body_to_enu, 0.0)
                self._send(command, state)
                self._record(
                    flight_t,
                    now,
                    "landed",
                    state,
                    ref,
                    mass,
                    command,
                    pump_on,
                    period,
                    state_age_s,
                    t_compute,
                )
                if disarm_task is None and now - landed_at > 0.5:
                    disarm_task = self._spawn(driver.arm(False))
                if hb is not None and not hb.armed and now - landed_at > 0.5:
                    self.recorder.event(flight_t, "disarmed", "flight complete")
                    return FlightResult(Outcome.COMPLETED, "landed and disarmed", None)
                if now - landed_at > 10.0:
                    return FlightResult(Outcome.COMPLETED, "landed (disarm not confirmed)", None)
                continue
            self.step.learn(dt, state, mass, airborne)
            if self.controller is None:
                self._send_position(ref)
                command = None
            else:
                try:
                    command = self.step.compute(dt, state, ref, mass)
                except ControlFault as exc:
                    raise HandBack(failsafe.on_control_fault, str(exc)) from None
                self._send(command, state)
            self._record(
                flight_t,
                now,
                phase,
                state,
                ref,
                mass,
                command,
                pump_on,
                period,
                state_age_s,
                t_compute,
            )
            if status.due():
                status.update(self._status(phase, flight_t, state, ref, mass, command))

    # --- pieces -----------------------------------------------------------------------

    def _set_realtime_priority(self) -> None:
        priority = self.profile.control.realtime_priority
        if priority <= 0:
            return
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            self.recorder.event(0.0, "realtime", f"SCHED_FIFO priority {priority}")
        except (AttributeError, OSError) as exc:
            logger.warning("cannot get real-time priority %d: %s", priority, exc)
            self.recorder.event(0.0, "realtime", f"SCHED_FIFO {priority} refused: {exc}")

    async def _engage_and_arm(self) -> None:
        """Mode first (PX4 wants the stream running), then arm (or wait for the pilot).

        Arming waits for the autopilot's pre-arm checks (SYS_STATUS pre-arm bit, where
        reported) and retries a temporary refusal until ``flight.arm_timeout_s``.
        """
        driver, profile = self.driver, self.profile
        result = await driver.engage()
        if not result.ok:
            raise RuntimeError(f"mode change refused ({result.value})")
        deadline = time.monotonic() + profile.flight.arm_timeout_s
        if profile.flight.arming == "offboard":
            while True:
                hb = self.link.heartbeat
                if hb is not None and hb.armed:
                    break
                if self.decoder.prearm_ok is False:
                    result = None  # pre-arm checks still failing: do not even ask
                else:
                    result = await driver.arm(True)
                    if result.ok:
                        break
                    if result not in (
                        CommandResult.TEMPORARILY_REJECTED,
                        CommandResult.DENIED,
                        CommandResult.FAILED,
                    ):
                        raise RuntimeError(f"arming refused ({result.value})")
                if time.monotonic() > deadline:
                    why = "pre-arm checks failing" if result is None else result.value
                    raise RuntimeError(f"arming refused ({why})")
                await asyncio.sleep(0.5)
                if not driver.is_engaged():
                    await driver.engage()
        while True:
            hb = self.link.heartbeat
            if hb is not None and hb.armed and driver.is_engaged():
                return
            if time.monotonic() > deadline:
                raise RuntimeError("not armed in offboard mode in time")
            await asyncio.sleep(0.02)

    async def _setpoint_watchdog(self) -> None:
        """The loop must send a setpoint at least every ``setpoint_watchdog_s``."""
        limit = self.profile.failsafe.setpoint_watchdog_s
        if self.clock_mode == "vehicle":
            # ticks follow the telemetry: a simulator that pauses is not our fault, the
            # telemetry timeout covers a stream that stops
            limit = max(limit, self.options.vehicle_clock_wall_timeout_s + 0.25)
        while True:
            await asyncio.sleep(limit / 4)
            if not self._streaming or math.isnan(self._last_setpoint_s):
                continue
            silence = time.monotonic() - self._last_setpoint_s
            if silence > limit:
                logger.error("setpoint watchdog: no setpoint for %.0f ms", silence * 1e3)
                self.recorder.event(
                    self._flight_time_s, "watchdog", f"no setpoint for {silence * 1e3:.0f} ms"
                )
                self._watchdog_reason = f"setpoint watchdog: no setpoint for {silence * 1e3:.0f} ms"
                self._streaming = False
                action = self.profile.failsafe.on_control_fault
                result = await self.driver.hand_back(action)
                self.recorder.event(self._flight_time_s, "hand_back", f"{action}: {result.value}")
                return

    def _send(self, command: Command, state: VehicleState) -> None:
        q_ned_frd = quat_enu_flu_to_ned_frd(command.q_body_to_enu)
        thrust = float(self.driver.thrust_to_wire(command.thrust_norm))
        problem = check_setpoint(
            q_ned_frd, thrust, self.profile.limits.max_tilt_rad, self.profile.limits.max_thrust_norm
        )
        if problem is not None:
            raise HandBack(self.profile.failsafe.on_control_fault, f"setpoint guard: {problem}")
        if not self._streaming:
            return
        time_boot_ms = int(max(state.vehicle_time_s, 0.0) * 1000) & 0xFFFFFFFF
        msg = mav.MAVLink_set_attitude_target_message(
            time_boot_ms,
            self.link.target_system or 1,
            self.link.target_component,
            ATTITUDE_TYPE_MASK_IGNORE_RATES,
            [float(v) for v in q_ned_frd],
            0.0,
            0.0,
            0.0,
            thrust,
        )
        self.link.send(msg)
        self._last_setpoint_s = time.monotonic()

    def _send_position(self, ref) -> None:
        """The autopilot's own position controller flies the reference (baseline)."""
        from offboard.frames import enu_to_ned, wrap_pi

        p = enu_to_ned(ref.position_enu_m)
        v = enu_to_ned(ref.velocity_enu_mps)
        a = enu_to_ned(ref.acceleration_enu_mps2)
        yaw_ned = wrap_pi(math.pi / 2 - ref.yaw_rad)
        values = [*p, *v, *a]
        if not all(math.isfinite(x) for x in values):
            raise HandBack(self.profile.failsafe.on_control_fault, "non-finite position setpoint")
        msg = mav.MAVLink_set_position_target_local_ned_message(
            0,
            self.link.target_system or 1,
            self.link.target_component,
            mav.MAV_FRAME_LOCAL_NED,
            POSITION_TYPE_MASK,
            *values,
            yaw_ned,
            0.0,
        )
        if self._streaming:
            self.link.send(msg)
            self._last_setpoint_s = time.monotonic()

    async def _pump(self, on: bool) -> None:
        if self.driver is None:
            return
        fraction = self.profile.tank.pump_flow_lpm / self.profile.tank.pump_max_flow_lpm
        result = await self.driver.pump(on, fraction)
        if not result.ok:
            logger.warning("pump %s: %s", "on" if on else "off", result.value)

    def _check_geofence(self, state: VehicleState, plan: FlightPlan) -> None:
        fence = self.profile.geofence
        if not fence.enabled:
            return
        offset = state.position_enu_m - plan.start_enu_m
        radius = math.hypot(offset[0], offset[1])
        height = offset[2]
        if radius > fence.max_radius_m:
            raise HandBack(
                self.profile.failsafe.on_geofence, f"geofence: {radius:.1f} m from start"
            )
        if height > fence.max_altitude_m or height < fence.min_altitude_m:
            raise HandBack(self.profile.failsafe.on_geofence, f"geofence: height {height:.1f} m")

    _tank_fault_reported: TankFault | None = None

    def _tank_fault(self, flight_t: float, fault: TankFault) -> None:
        if self._tank_fault_reported is not fault:
            self._tank_fault_reported = fault
            self.recorder.event(flight_t, "tank_fault", f"{fault.value}: mass from the pump model")
            logger.warning("tank sensor fault: %s; flying on the pump model", fault.value)
        action = self.profile.failsafe.on_tank_fault
        if action != "warn":
            raise HandBack(action, f"tank sensor fault: {fault.value}")

    def _record(
        self, flight_t, now, phase, state, ref, mass, command, pump_on, period, age_s, t_compute
    ):
        roll, pitch, yaw = euler_from_quat(state.q_body_to_enu)
        values: dict[str, Any] = {
            "t_s": flight_t,
            "vehicle_time_s": state.vehicle_time_s,
            "phase": phase,
            "x_m": state.position_enu_m[0],
            "y_m": state.position_enu_m[1],
            "z_m": state.position_enu_m[2],
            "vx_mps": state.velocity_enu_mps[0],
            "vy_mps": state.velocity_enu_mps[1],
            "vz_mps": state.velocity_enu_mps[2],
            "roll_rad": roll,
            "pitch_rad": pitch,
            "yaw_rad": yaw,
            "pump_cmd": float(pump_on),
            "liquid_mass_est_kg": mass.liquid_mass_kg,
            "liquid_mass_rate_est_kgps": mass.liquid_mass_rate_kgps,
            "total_mass_est_kg": mass.total_mass_kg,
            "tank_reported_l": self._last_tank_reported_l,
            "tank_est_l": mass.liquid_volume_l,
            "tank_fault": mass.fault.value,
            "thrust_scale_n": self.step.thrust_model.thrust_scale_n,
            "period_ms": math.nan if period is None else period * 1e3,
            "state_age_ms": age_s * 1e3,
        }
        if ref is not None:
            values.update(
                x_ref_m=ref.position_enu_m[0],
                y_ref_m=ref.position_enu_m[1],
                z_ref_m=ref.position_enu_m[2],
                vx_ref_mps=ref.velocity_enu_mps[0],
                vy_ref_mps=ref.velocity_enu_mps[1],
                vz_ref_mps=ref.velocity_enu_mps[2],
                yaw_ref_rad=ref.yaw_rad,
                pump_ref=float(ref.pump_on),
            )
        if command is not None:
            values.update(
                force_x_n=command.force_world_n[0],
                force_y_n=command.force_world_n[1],
                force_z_n=command.force_world_n[2],
                thrust_n=command.thrust_n,
                thrust_norm=command.thrust_norm,
                q_sp_w=command.q_body_to_enu[0],
                q_sp_x=command.q_body_to_enu[1],
                q_sp_y=command.q_body_to_enu[2],
                q_sp_z=command.q_body_to_enu[3],
                saturated=float(command.saturated),
            )
        compute_s = time.perf_counter() - t_compute
        values["compute_ms"] = compute_s * 1e3
        self.recorder.row(**values)
        self.stats.record(period, age_s, compute_s)

    def _status(self, phase, flight_t, state, ref, mass, command) -> str:
        err = float(np.linalg.norm(state.position_enu_m - ref.position_enu_m))
        thrust = "-" if command is None else f"{command.thrust_norm:.2f}"
        recent = self.stats.periods_s[-500:]
        if recent:
            self._p99 = float(np.percentile(recent, 99)) * 1e3
        return (
            f"{self.driver.mode_name()} {phase} t={flight_t:.0f}s z={state.position_enu_m[2]:.1f}m "
            f"err={err:.2f}m tank={mass.liquid_volume_l:.1f}L"
            f"{'' if mass.healthy else '(' + mass.fault.value + ')'} "
            f"thr={thrust} p99={getattr(self, '_p99', math.nan):.1f}ms"
        )

    def _write_record(self, result: FlightResult) -> Path | None:
        recorder = self.recorder
        if recorder is None:
            return None
        recorder.summary.update(
            {
                "profile": self.profile.name,
                "connect": self.url,
                "controller": self.controller_kind,
                "clock": self.clock_mode,
                "outcome": result.outcome.value,
                "reason": result.reason,
                "timing": self.stats.summary(),
                "tracking": recorder.tracking_errors(),
            }
        )
        if hasattr(self, "_tank_estimator"):
            recorder.summary["tank_final"] = {
                k: (v.value if isinstance(v, enum.Enum) else v)
                for k, v in self._tank_estimator.estimate.__dict__.items()
            }
        if hasattr(self, "step"):
            recorder.summary["thrust_scale_n"] = self.step.thrust_model.thrust_scale_n
        if self.link is not None:
            recorder.summary["link"] = self.link.endpoint.stats.as_dict()
        folder = recorder.write(png=self.profile.record.png and not self.options.dry_run)
        result.summary = recorder.summary
        return folder


class _ConsoleStatus:
    """A live one-line status (rich), refreshed a few times a second."""

    def __init__(self, enabled: bool) -> None:
        self._live = None
        self._last = 0.0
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

    def stop(self) -> None:
        if self._live is not None:
            self._live.stop()


async def fly(profile: Profile, options: FlightOptions | None = None) -> FlightResult:
    return await Flight(profile, options).run()
