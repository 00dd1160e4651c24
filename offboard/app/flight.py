"""The flight process: connect, check, stream, engage, fly, hand back, record.

The asyncio parts only: the loop clock, the side tasks (mode, arming, pump, lift-off,
the setpoint watchdog, MQTT), sending, the record writer and the signals. What
happens in a tick is :class:`offboard.app.tick.FlightTick`'s (pure): this loop
gathers what the edge knows into a :class:`TickInput`, calls ``tick.update`` once,
and carries out the :class:`TickOutput`. Commands run as side tasks so that a slow
COMMAND_ACK never pauses the setpoint stream.

A failsafe ends in :meth:`Flight._hand_back`: the stream stops and the autopilot is
switched to Hold / Land / Return (per the profile). Stopping the stream first means
even an unheard mode command ends in the autopilot's own offboard-loss action.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import time
from pathlib import Path
from typing import Any

from offboard.app.arming import engage_and_arm
from offboard.app.console import ConsoleStatus, status_line
from offboard.app.controllers import build_control_step, build_flight_tick, controller_for
from offboard.app.critical import hand_back, lift_off, switch_pump
from offboard.app.mission_factory import (
    FieldSite,
    build_mission,
    build_plan,
    fence_for_autopilot,
    field_summary,
    resume_lines,
)
from offboard.app.pilot_gate import GCS_ABORT, GCS_ENGAGE, PilotGate, PilotInput, Verdict
from offboard.app.preflight import (
    check_vehicle,
    connect_driver,
    field_check,
    publish_checks,
    record_autopilot,
    refuse_if_moving,
)
from offboard.app.record import FileOpener, FlightRecorder, RecordUnavailable, open_file
from offboard.app.results import FlightOptions, FlightResult
from offboard.app.session import EndpointOpener, Session, load_signing, open_session, publish_values
from offboard.app.signals import stop_signals
from offboard.app.step import ControlStep
from offboard.app.stream import SetpointStream
from offboard.app.supervisor import Do, FlightSupervisor, Outcome
from offboard.app.takeover import prepare_takeover
from offboard.app.tank_inbox import TankInbox
from offboard.app.tasks import SideTasks
from offboard.app.tick import EMPTY_TANK_L, FlightTick, TickInput, TickOutput
from offboard.app.timing import LoopClock, LoopStats, set_realtime_priority
from offboard.autopilot import AutopilotDriver, PreflightRefused, PrepareReport, VehicleLink
from offboard.autopilot.fence_upload import FenceUploadError, upload_fence
from offboard.autopilot.link import LinkMonitor
from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.configuration import ConfigError
from offboard.control import Controller
from offboard.estimation import TankMassEstimator
from offboard.mavlink import MavlinkEndpoint
from offboard.mavlink import mavlink_dialect as mav
from offboard.missions.fields.coverage import CoveragePlan
from offboard.profile import PILOT_COMMAND, Profile

logger = logging.getLogger(__name__)

# what makes each stack act on an uploaded fence (autopilot-facts: PX4 acts unless
# GF_ACTION is 0; ArduCopter needs FENCE_ENABLE and the polygon bit of FENCE_TYPE)
FENCE_PARAMS = {"px4": "GF_ACTION", "ardupilot": "FENCE_ENABLE, FENCE_TYPE bit 4, FENCE_ACTION"}

# the autopilot's ATTITUDE_TARGET counts this long (wall) for the flight envelope
ATTITUDE_TARGET_FRESH_S = 0.5
# events the operator must see in the log as well as in the record
WARNING_EVENTS = frozenset({"prestream", "tank_fault", "failsafe", "position_reset", "pilot"})
# how often the wait for the pilot's engage looks at the switch and the commands
PILOT_POLL_S = 0.05
# how long the check of the engage switch waits for the first RC_CHANNELS
RC_CHECK_S = 2.0


class Flight:
    """One flight: the asyncio glue around :class:`FlightTick`."""

    def __init__(
        self,
        profile: Profile,
        options: FlightOptions | None = None,
        *,
        open_endpoint: EndpointOpener = MavlinkEndpoint.open,
        open_record_file: FileOpener = open_file,
    ) -> None:
        self.profile = profile
        self.options = opts = options or FlightOptions()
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
        self._stop_reason: str | None = None
        self.side_tasks = SideTasks()
        self.session: Session | None = None
        self.driver: AutopilotDriver | None = None
        self.recorder: FlightRecorder | None = None
        self.tick: FlightTick | None = None
        self.tank_inbox = TankInbox(profile.tank.source)
        self.stream: SetpointStream | None = None
        # the pilot's engage and abort (RC switch, ground station command)
        self.pilot_gate = PilotGate(profile.engage)
        self._gcs_request: int | None = None
        self.kernels_compile_s: float | None = None
        self.clock = LoopClock(
            self.period_s,
            self.stats,
            vehicle=self.clock_mode == "vehicle",
            fine_s=opts.fine_s,
            wait_s=max(profile.failsafe.telemetry_timeout_s, opts.vehicle_clock_wall_timeout_s),
        )
        self.supervisor = FlightSupervisor(
            profile,
            vehicle_clock=self.clock_mode == "vehicle",
            vehicle_clock_wall_timeout_s=opts.vehicle_clock_wall_timeout_s,
        )
        # validate what can be validated before touching the link
        build_mission(profile)
        self.field_site = FieldSite(profile) if profile.mission.kind == "field" else None
        self.coverage: CoveragePlan | None = None
        self.signing = load_signing(profile)
        self.controller: Controller | None = controller_for(profile, self.controller_kind)
        self.tank_estimator = TankMassEstimator(
            profile.tank.estimator_config(profile.vehicle.dry_mass_kg)
        )
        # the control step until the stack is known; the tick builds its own for the stack
        self._step = build_control_step(profile, self.controller)

    @property
    def step(self) -> ControlStep:
        return self._step if self.tick is None else self.tick.step

    @property
    def flight_time_s(self) -> float:
        """Seconds since take-off (0 before); the loop clock of the last tick."""
        return 0.0 if self.tick is None else self.tick.flight_time_s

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

    # --- the flight -------------------------------------------------------------------

    async def run(self) -> FlightResult:
        try:
            recorder = self.recorder = FlightRecorder(
                self.options.record_dir or self.profile.record.dir,
                self.profile.name,
                opener=self._open_record_file,
            )
        except RecordUnavailable as exc:
            logger.error("%s", exc)
            return FlightResult(Outcome.REFUSED, f"record: {exc}", None, record_problems=[str(exc)])
        with stop_signals(self._on_signal, self.options.install_signal_handlers):
            return await self._run(recorder)

    async def _run(self, recorder: FlightRecorder) -> FlightResult:
        profile = self.profile
        mqtt_task = None
        result: FlightResult
        restarted = self.options.restarted
        if restarted is not None:
            recorder.summary["restarted"] = restarted
            recorder.event(0.0, "restart", restarted)
            if profile.engage.source == "none" and not self.options.dry_run:
                reason = (
                    f"{restarted}; the profile has no engage switch (engage.source = "
                    "'none'), so this start will not take over by itself"
                )
                result = FlightResult(Outcome.REFUSED, reason, recorder.folder)
                result.record_dir = self._write_record(result)
                return result
        try:
            compile_s = self.compile_kernels()
            # what a checkpoint summary (a companion killed in flight) says of the flight
            recorder.summary.update(
                profile=profile.name,
                connect=self.url,
                controller=self.controller_kind,
                clock=self.clock_mode,
                compile_s=round(compile_s, 3),
            )
            recorder.event(0.0, "compile", f"control kernels ready in {compile_s:.2f} s")
            logger.info("control kernels ready in %.2f s", compile_s)
            tlog = recorder.tlog_path if profile.record.tlog else None
            self.session = await open_session(
                profile, self.url, self.signing, tlog, self._open_endpoint
            )
            self.session.link.add_listener(self._on_telemetry)
            recorder.event(0.0, "link", f"opened {self.url}")
            if profile.tank.source == "mqtt":
                mqtt_task = self.tank_inbox.start_mqtt(profile.tank)
            result = await self._fly(self.session)
        except (PreflightRefused, ConfigError) as exc:
            result = FlightResult(Outcome.REFUSED, str(exc), recorder.folder)
        except OSError as exc:
            result = FlightResult(Outcome.REFUSED, f"link: {exc}", recorder.folder)
        except Exception as exc:  # before the control loop: nothing is armed
            logger.exception("flight aborted")
            result = FlightResult(
                Outcome.ABORTED, f"internal error: {type(exc).__name__}: {exc}", None
            )
        finally:
            await self.side_tasks.drain()
            if mqtt_task is not None:
                mqtt_task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await mqtt_task
            if self.session is not None:
                await self.session.close()
        result.record_dir = self._write_record(result)
        return result

    def _on_telemetry(self, part: str, msg: Any) -> None:
        if self.session is None:
            return
        if part == "link_event":
            self._event(self.flight_time_s, "link", str(msg))
        elif part == "position":
            self.clock.notify_position()
        elif part == "tank" and (reading := self.session.decoder.tank) is not None:
            self.tank_inbox.put(reading.received_s, reading.liquid_volume_l, reading.source)
        elif part == "command" and int(msg.command) == PILOT_COMMAND:
            self._on_pilot_command(msg)

    def _on_pilot_command(self, msg: Any) -> None:
        """The ground station's engage (param1 = 1) / abort (0): taken, and answered."""
        param1 = float(msg.param1)
        request = {float(GCS_ENGAGE): GCS_ENGAGE, float(GCS_ABORT): GCS_ABORT}.get(param1)
        what = {GCS_ENGAGE: "engage", GCS_ABORT: "abort", None: f"param1 {param1}"}[request]
        accepted = False
        if not self.profile.engage.uses_gcs:
            verdict = "refused (engage.source does not name gcs)"
        elif request is None:
            verdict = "refused (param1 must be 1 engage or 0 abort)"
        else:
            accepted, verdict = True, "taken"
            self._gcs_request = request
        self._event(
            self.flight_time_s,
            "pilot_command",
            f"ground station {msg.get_srcSystem()}/{msg.get_srcComponent()}: {what} {verdict}",
        )
        if self.session is not None:
            result = mav.MAV_RESULT_ACCEPTED if accepted else mav.MAV_RESULT_DENIED
            self.session.link.send(
                mav.MAVLink_command_ack_message(
                    PILOT_COMMAND, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _pilot_input(self, decoder: Any, wall: float) -> PilotInput:
        """The switch and the ground station's latest request (taken: once only)."""
        request, self._gcs_request = self._gcs_request, None
        channel = self.profile.engage.rc_channel
        received = decoder.rc_stamp.received_s
        age = wall - received if received == received else float("inf")
        return PilotInput(wall, decoder.rc_channel_pwm(channel), age, request)

    async def _check_engage_switch(self, session: Session, report: PrepareReport) -> None:
        """Is the engage switch readable (RC_CHANNELS carries its channel), and where is it?"""
        engage = self.profile.engage
        decoder = session.decoder
        deadline = time.monotonic() + RC_CHECK_S
        while decoder.rc_stamp.count == 0 and time.monotonic() < deadline:
            await asyncio.sleep(PILOT_POLL_S)
        position = self.pilot_gate.switch(self._pilot_input(decoder, time.monotonic()))
        channel = f"RC{engage.rc_channel}"
        if position.value == "unknown":
            only = "; only the ground station can engage" if engage.uses_gcs else ""
            detail = f"{channel} not in RC_CHANNELS within {RC_CHECK_S:g} s{only}"
            report.add("engage switch", engage.uses_gcs, detail, fatal=False)
            return
        pwm = decoder.rc_channel_pwm(engage.rc_channel)
        report.add(
            "engage switch",
            True,
            f"{channel} {pwm} us ({position.value}; off <= {engage.rc_abort_pwm}, "
            f"on >= {engage.rc_engage_pwm})",
            fatal=False,
        )

    async def _wait_for_pilot(self, session: Session) -> FlightResult | None:
        """Idle until the pilot engages (None), or the flight result if it never comes."""
        gate = self.pilot_gate
        status = ConsoleStatus(self.console_enabled)
        announced = False
        try:
            while True:
                if self._stop_reason is not None:
                    return FlightResult(Outcome.ABORTED, self._stop_reason, None)
                decision = gate.update(self._pilot_input(session.decoder, time.monotonic()))
                if decision.verdict is Verdict.ENGAGE:
                    self._event(0.0, "pilot", f"engaged: {decision.reason}")
                    return None
                if decision.verdict is Verdict.GIVE_UP:
                    return FlightResult(Outcome.ABORTED, decision.reason, None)
                if not announced:  # the vehicle is heard by now: the pilot hears this
                    announced = True
                    restarted = self.options.restarted
                    prefix = "" if restarted is None else "restarted after a crash; "
                    self._event(0.0, "pilot", f"{prefix}idle, waiting for {decision.reason}")
                status.update_waiting(f"idle, waiting for {decision.reason}")
                await asyncio.sleep(PILOT_POLL_S)
        finally:
            status.stop()

    # --- before the loop --------------------------------------------------------------

    async def _fly(self, session: Session) -> FlightResult:
        profile, recorder = self.profile, self.recorder
        assert recorder is not None
        waiting = ConsoleStatus(self.console_enabled)
        try:
            self.driver = driver = await connect_driver(
                session.link, profile, self.url, self.controller is None, waiting.update_waiting
            )
            self.tick = build_flight_tick(
                profile,
                self.controller,
                driver.traits,
                tank_estimator=self.tank_estimator,
                supervisor=self.supervisor,
                pump_flow_lpm=lambda on, speed: driver.pump_flow_lpm(
                    on, speed, profile.tank.pump_flow_lpm, profile.tank.pump_max_flow_lpm
                ),
                position_targets=driver.position_targets,
            )
            await record_autopilot(recorder, driver, profile)
            tank_l, estimator = self.tank_inbox.latest_l, self.tank_estimator
            status = waiting.update_waiting
            report = await check_vehicle(
                driver, session.decoder, profile, tank_l, estimator, status
            )
        finally:
            waiting.stop()
        if profile.engage.uses_rc:
            await self._check_engage_switch(session, report)
        published = 0
        if not self.options.dry_run and self.profile.engage.source != "none":
            # the pilot hears every finding (or the refusal) before being asked to engage
            publish_checks(report, recorder, session.ground_station, driver.name)
            published = len(report.checks)
            idle_end = await self._wait_for_pilot(session)
            if idle_end is not None:
                return idle_end
        total_mass_kg = self.tank_estimator.estimate.total_mass_kg
        await prepare_takeover(profile, driver, session.decoder, self.step, total_mass_kg, report)
        if self.field_site is not None:
            await self._place_field(self.field_site, session, driver, report)
        publish_checks(report, recorder, session.ground_station, driver.name, published)
        if self.options.dry_run:
            return FlightResult(Outcome.DRY_RUN_OK, "all checks passed; not armed (dry run)", None)
        refuse_if_moving(session.decoder, profile)
        return await self._control_loop(session, driver, self.tick)

    async def _place_field(
        self, site: FieldSite, session: Session, driver: AutopilotDriver, report: PrepareReport
    ) -> None:
        """A field mission: placed at the autopilot's home and checked, its fence
        uploaded to the autopilot; the tick then plans the flight over it at take-off."""
        profile, tick, recorder = self.profile, self.tick, self.recorder
        assert tick is not None and recorder is not None
        # the tank's reading if it sent one, else what the estimator starts from
        reading = self.tank_inbox.latest_l()
        liquid_l = self.tank_estimator.estimate.liquid_volume_l if reading is None else reading
        resume = None
        if self.options.resume is not None:
            resume = resume_lines(self.options.resume)
        placed = field_check(report, site, session.decoder, profile, liquid_l, resume)
        if placed is None:
            return
        coverage, _ = placed
        self.coverage = coverage
        if self.options.resume is not None:
            # the as-applied map of this flight holds the earlier tank loads too
            earlier = self.options.resume.resolve()
            recorder.summary["resumed_from"] = str(earlier if earlier.is_dir() else earlier.parent)
        tick.plan_for = lambda state, ground_z_m: build_plan(profile, state, ground_z_m, coverage)[
            0
        ]
        recorder.summary["field"] = field_summary(site, coverage)
        if site.config.upload_fence:
            vertices = fence_for_autopilot(site, coverage)
            try:
                await upload_fence(driver.link, vertices)
            except FenceUploadError as exc:
                # a finding: a field profile refuses it unless preflight.waive names it
                report.add("autopilot fence", False, str(exc), fatal=False)
            else:
                acts = FENCE_PARAMS.get(driver.name, "its fence parameters")
                detail = f"{len(vertices)} vertices uploaded (MISSION_TYPE_FENCE); acts per {acts}"
                report.add("autopilot fence", True, detail, fatal=False)

    def _record_breakpoint(self, line: int, along_m: float, flight_time_s: float) -> None:
        """Where the tank ran dry, and the lines left, in lat / lon for --resume."""
        if self.coverage is None or self.recorder is None:
            return
        coverage = self.coverage
        rest = coverage.remaining(line, along_m)
        lines = []
        for piece in rest.pieces:
            lat, lon = coverage.field.to_geodetic(
                [piece.start[0], piece.end[0]], [piece.start[1], piece.end[1]]
            )
            lines.append([float(lat[0]), float(lon[0]), float(lat[1]), float(lon[1]), piece.row])
        piece = coverage.pieces[line]
        point = piece.start + piece.direction * along_m
        lat, lon = coverage.field.to_geodetic([point[0]], [point[1]])
        self.recorder.summary["breakpoint"] = {
            "t_s": round(flight_time_s, 3),
            "line": line + 1,
            "along_m": round(along_m, 3),
            "lat_lon_deg": [float(lat[0]), float(lon[0])],
            "lines_left": len(lines),
            "remaining_lines_lat_lon_deg": lines,
        }

    # --- the loop ---------------------------------------------------------------------

    async def _control_loop(
        self, session: Session, driver: AutopilotDriver, tick: FlightTick
    ) -> FlightResult:
        status = ConsoleStatus(self.console_enabled)
        if (priority := self.profile.control.realtime_priority) > 0:
            self._event(0.0, "realtime", set_realtime_priority(priority))
        stream = self.stream = SetpointStream(session.link)
        stream.on = True
        watchdog = self.side_tasks.spawn(
            stream.watch(
                self.supervisor.setpoint_gap_limit_s,
                lambda: self.supervisor.armed_once,
                lambda _reason: hand_back(
                    driver, self.profile.failsafe.on_control_fault, self._event_now
                ),
                lambda text: self._event(self.flight_time_s, "watchdog", text),
            )
        )
        try:
            return await self._loop(session, driver, tick, status)
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            logger.exception("flight loop failed")
            armed = self.supervisor.armed_once
            action = self.profile.failsafe.on_control_fault if armed else None
            reason = f"internal error: {type(exc).__name__}: {exc}"
            decision = self.supervisor.hand_back(action, reason)
            outcome = decision.outcome or Outcome.ABORTED
            return await self._hand_back(driver, decision.action, reason, outcome)
        finally:
            stream.on = False
            watchdog.cancel()
            status.stop()
            self.clock.close()

    async def _loop(
        self, session: Session, driver: AutopilotDriver, tick: FlightTick, status: ConsoleStatus
    ) -> FlightResult:
        link, decoder = session.link, session.decoder
        engage_task: asyncio.Task[None] | None = None
        last_tick_wall: float | None = None
        while True:
            clock = await self.clock.next(decoder.state)
            fresh, now, period_s, state = clock.fresh, clock.now, clock.period_s, clock.state
            if fresh and period_s is not None and period_s <= 0.0:
                continue  # vehicle clock: the same timestamp again
            t_compute = time.perf_counter()
            wall = time.monotonic()
            loop_gap_s = 0.0 if last_tick_wall is None else wall - last_tick_wall
            last_tick_wall = wall
            # once armed the vehicle's address is fixed: a "new" one is an impostor
            link.peer_change_allowed = not self.supervisor.armed_once
            snapshot = session.snapshot(
                driver,
                clock,
                wall,
                vehicle_clock=self.clock.vehicle_ticker is not None,
                loop_gap_s=loop_gap_s,
                stop_reason=self._stop_reason,
                abort_reason=self._pilot_abort(decoder, wall),
                watchdog_reason=None if self.stream is None else self.stream.stopped_reason,
                engage_task=engage_task,
            )
            out = tick.update(
                TickInput(
                    snapshot,
                    state,
                    self.tank_inbox.take(),
                    decoder.home_enu_m,
                    self._link_quality(link, wall),
                    period_s,
                    link.quality.last_round_trip_s,
                    self._autopilot_attitude_target(decoder, wall),
                )
            )
            for t_s, kind, text in out.events:
                self._event(t_s, kind, text)
            do = out.do
            if do is Do.SKIP:
                continue
            if do is Do.HAND_BACK:
                if out.breakpoint is not None:
                    self._record_breakpoint(*out.breakpoint, out.flight_time_s)
                decision = out.decision
                outcome = decision.outcome or Outcome.ABORTED
                return await self._hand_back(driver, decision.action, decision.reason, outcome)
            if do is Do.RESTART_PRESTREAM and engage_task is not None:
                engage_task.cancel()
                engage_task = None
            if do is Do.START_ENGAGE:
                flight = self.profile.flight
                patience_s = self.profile.autopilot.engage_patience_s
                engage_task = self.side_tasks.spawn(
                    engage_and_arm(driver, decoder, flight, patience_s)
                )
            self._carry_out(out, driver, state.vehicle_time_s)
            if out.row is not None:
                self._record(out.row, period_s, snapshot.state_age_s, t_compute)
            if do is Do.COMPLETE:
                return FlightResult(Outcome.COMPLETED, out.decision.reason, None)
            if do is Do.FLY and out.reference is not None and out.mass is not None:
                publish_values(session.ground_station, now, state, out)
                if status.due():
                    status.update(status_line(driver.mode_name(), out, state, self.stats))

    def _pilot_abort(self, decoder: Any, wall: float) -> str | None:
        """The pilot's abort, once engaged (None: none)."""
        decision = self.pilot_gate.update(self._pilot_input(decoder, wall))
        return decision.reason if decision.verdict is Verdict.ABORT else None

    def _carry_out(self, out: TickOutput, driver: AutopilotDriver, vehicle_time_s: float) -> None:
        """Send what the tick formed and start the side tasks it asks for."""
        plan = None if self.tick is None else self.tick.plan
        if out.took_off and self.recorder is not None and plan is not None:
            self.recorder.summary["start_enu_m"] = plan.start_enu_m.tolist()
            logger.info("engaged and armed; plan %.1f s", plan.duration_s)
        if self.session is not None and out.reference is not None:
            self.session.ground_station.phase(out.phase)
        if out.lift_off_m is not None:
            assert self.stream is not None
            hold = None
            if driver.takeoff_holds_targets:
                self.stream.hold_position_targets(True)  # from this tick's target on
                hold = self.stream.hold_position_targets
            self.side_tasks.spawn(lift_off(driver, out.lift_off_m, self._event_now, hold))
        if out.pump_on is not None:
            self.side_tasks.spawn(self._pump(out.pump_on))
        assert self.stream is not None
        self.stream.send_output(out, vehicle_time_s)
        if out.do is Do.DISARM:
            self.side_tasks.spawn(driver.arm(False))

    async def _hand_back(
        self, driver: AutopilotDriver, action: str | None, reason: str, outcome: Outcome
    ) -> FlightResult:
        """Stop the stream, pump off (whatever we believe), and the hand-back ``action``
        (None: nothing to hand back; the supervisor decided what the outcome is)."""
        if self.stream is not None:
            self.stream.on = False
        self._event(self.flight_time_s, "failsafe", reason)
        pump_off = asyncio.ensure_future(self._pump(False))
        if action is not None:
            await hand_back(driver, action, self._event_now)
        await pump_off
        return FlightResult(outcome, reason, None)

    def _event_now(self, kind: str, text: str) -> None:
        self._event(self.flight_time_s, kind, text)

    def _event(self, t_s: float, kind: str, text: str) -> None:
        if kind in WARNING_EVENTS:
            logger.warning("%s: %s", kind, text)
        if self.recorder is not None:
            self.recorder.event(t_s, kind, text)
        if self.session is not None:
            self.session.ground_station.event(kind, text)

    @staticmethod
    def _autopilot_attitude_target(decoder: TelemetryDecoder, wall: float) -> Any:
        """The attitude the autopilot reports flying, if reported in the last 0.5 s."""
        q = decoder.attitude_target_q_enu
        if q is None or wall - decoder.thrust_target_stamp.received_s > ATTITUDE_TARGET_FRESH_S:
            return None
        return q

    def _link_quality(self, link: VehicleLink, wall: float) -> str | None:
        """The reason the link is too poor to fly on, if it is (sampled each tick)."""
        problem = self._link_monitor.sample(link, wall)
        if self._link_monitor.new_problem is not None:
            self._event(self.flight_time_s, "link_quality", self._link_monitor.new_problem)
        return problem

    def _record(
        self, values: dict[str, Any], period_s: float | None, age_s: float, t_compute: float
    ) -> None:
        compute_s = time.perf_counter() - t_compute
        values["compute_ms"] = compute_s * 1e3
        values["link_loss"] = self._link_monitor.loss
        values["round_trip_ms"] = self._link_monitor.round_trip_s * 1e3
        if self.recorder is not None:
            self.recorder.row(**values)
            self.recorder.checkpoint(time.monotonic())
        self.stats.record(period_s, age_s, compute_s)

    # --- side tasks -------------------------------------------------------------------

    async def _pump(self, on: bool) -> None:
        if self.driver is not None:
            tank = self.profile.tank
            fraction = tank.pump_flow_lpm / tank.pump_max_flow_lpm
            await switch_pump(self.driver, on, fraction, self._event_now)

    def _write_record(self, result: FlightResult) -> Path | None:
        if self.recorder is None:
            return None
        return self.recorder.finish(
            result,
            profile=self.profile,
            connect=self.url,
            controller=self.controller_kind,
            clock=self.clock_mode,
            timing=self.stats.summary(),
            tank_final=self.tank_estimator.estimate,
            thrust_scale_n=self.step.thrust_model.thrust_scale_n,
            session=self.session,
            signals=self.signals_received,
            png=self.profile.record.png and not self.options.dry_run,
        )


async def fly(profile: Profile, options: FlightOptions | None = None) -> FlightResult:
    return await Flight(profile, options).run()


__all__ = [
    "EMPTY_TANK_L",
    "Flight",
    "FlightOptions",
    "FlightResult",
    "Outcome",
    "fly",
]
