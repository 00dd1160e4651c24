"""Before anything is armed: find the autopilot, pick its driver, check the vehicle.

Every failure here is a :class:`PreflightRefused` (exit 3, nothing armed).

Waiting is visible and bounded: while the autopilot is not ready the status
callback gets one line naming what is still missing (heartbeat, EKF local
position, attitude, pre-arm, GPS, tank reading) and for how long; after the
profile's patience (``connection.connect_timeout_s`` for the heartbeat,
``autopilot.ready_timeout_s`` for the rest, ``tank.reading_timeout_s`` for the
tank) the flight is refused with the missing items named. GPS is shown but not
waited for: the pre-arm checks of the stack decide whether it matters.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.app.mission_factory import (
    FieldSite,
    build_plan,
    check_field_plan,
    ground_height_m,
)
from offboard.app.plan import FlightPlan
from offboard.app.record import FlightRecorder
from offboard.autopilot import (
    AutopilotDriver,
    PreflightRefused,
    PrepareReport,
    TelemetryDecoder,
    VehicleLink,
    driver_for,
)
from offboard.autopilot.companion_failsafe import CompanionLossPolicy
from offboard.autopilot.telemetry import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from offboard.configuration import ConfigError
from offboard.estimation import TankMassEstimator
from offboard.missions.fields.coverage import CoveragePlan
from offboard.profile import Profile

logger = logging.getLogger(__name__)

StatusSink = Callable[[str], None]
_MAV_SYS_STATUS_SENSOR_GPS = 32
_EXPECTED_AUTOPILOT = {"px4": MAV_AUTOPILOT_PX4, "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA}


async def connect_driver(
    link: VehicleLink,
    profile: Profile,
    url: str,
    position_targets: bool,
    status: StatusSink | None = None,
) -> AutopilotDriver:
    """Wait for the autopilot's HEARTBEAT and build the driver for its stack."""
    timeout_s = profile.connection.connect_timeout_s
    started = time.monotonic()
    while not link.autopilot_heartbeat.is_set():
        waited = time.monotonic() - started
        if waited > timeout_s:
            raise PreflightRefused(no_heartbeat_reason(link, profile, url))
        if status is not None:
            status(waiting_line([("heartbeat", f"none on {url}")], waited, timeout_s))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(link.autopilot_heartbeat.wait(), 0.25)
    want = profile.autopilot.expect
    if want != "any" and link.autopilot != _EXPECTED_AUTOPILOT[want]:
        raise PreflightRefused(
            f"profile expects {want}, the vehicle reports autopilot {link.autopilot}"
        )
    driver = driver_for(
        link,
        profile.autopilot.telemetry_rate_hz,
        profile.autopilot.guid_options_policy,
        profile.tank.px4_actuator_index,
        profile.tank.px4_actuator_range,
        CompanionLossPolicy(
            system_id=profile.connection.source_system,
            action=profile.autopilot.companion_loss_action,
            timeout_s=profile.autopilot.companion_loss_timeout_s,
            may_set=profile.autopilot.set_companion_failsafe,
        ),
    )
    if position_targets:
        driver.position_targets = True
    return driver


def no_heartbeat_reason(link: VehicleLink, profile: Profile, url: str) -> str:
    """Why no autopilot was heard, in one line; names unsigned frames the link dropped
    (an autopilot that does not sign, e.g. PX4 v1.16, behind signing that requires it)."""
    connection = profile.connection
    reason = f"no autopilot HEARTBEAT on {url} within {connection.connect_timeout_s:.0f} s"
    stats = getattr(link.endpoint, "stats", None)
    dropped: dict[int, int] = dict(getattr(stats, "unsigned_rejected", None) or {})
    if connection.target_system is not None:
        dropped = {s: n for s, n in dropped.items() if s == connection.target_system}
    if not dropped:
        return reason
    system, count = max(dropped.items(), key=lambda item: item[1])
    return (
        f"{reason}; {count} unsigned frames from system {system} dropped: this autopilot "
        "does not sign; set connection.signing.enabled = false (PX4 v1.16 cannot sign) "
        "or set up signing on the autopilot with the same key"
    )


async def check_vehicle(
    driver: AutopilotDriver,
    decoder: TelemetryDecoder,
    profile: Profile,
    tank_reading: Callable[[], float | None],
    tank_estimator: TankMassEstimator | None = None,
    status: StatusSink | None = None,
) -> PrepareReport:
    """Streams requested, the stack's own checks, telemetry, pre-arm and tank present.

    ``tank_reading()`` is the latest tank volume (L) the flight has queued, None
    before the first. ``tank_estimator`` gets the profile's mass choice when no
    reading comes (:func:`settle_tank_mass`).
    """
    await driver.request_streams(
        profile.tank.source,
        profile.autopilot.stop_unused_streams,
        rc_channels=profile.engage.uses_rc,
    )
    report = PrepareReport(
        findings_refuse=profile.is_field, waived=frozenset(profile.preflight.waive)
    )
    await driver.prepare(report, profile.autopilot.check_failsafe_params)
    gps = _GpsWatch()
    driver.link.add_listener(gps.on_telemetry)
    await _wait_until_ready(report, decoder, profile, tank_reading, gps, status)
    if tank_estimator is not None:
        settle_tank_mass(tank_estimator, report, profile, tank_reading() is not None)
    return report


def settle_tank_mass(
    estimator: TankMassEstimator, report: PrepareReport, profile: Profile, have_reading: bool
) -> None:
    """No tank reading: the controller's mass follows the profile's explicit choice."""
    tank = profile.tank
    if have_reading:
        return
    if tank.mass_without_reading == "fixed":
        volume_l = tank.initial_volume_l or 0.0
        estimator.fix_volume(volume_l)
        total = estimator.estimate.total_mass_kg
        report.add("mass", True, f"fixed {total:.2f} kg ({volume_l:g} L liquid)", fatal=False)
    else:
        volume_l = estimator.estimate.liquid_volume_l
        report.add(
            "mass",
            True,
            f"model only: {volume_l:g} L drained by the pump command, no sensor to correct it",
            fatal=False,
        )


@dataclass
class _GpsWatch:
    """SYS_STATUS GPS health (present and healthy); None while not reported."""

    healthy: bool | None = None

    def on_telemetry(self, part: str, msg: Any) -> None:
        if part != "sys_status":
            return
        present = int(msg.onboard_control_sensors_present) & _MAV_SYS_STATUS_SENSOR_GPS
        if present:
            self.healthy = bool(int(msg.onboard_control_sensors_health) & present)


def missing_items(
    decoder: TelemetryDecoder,
    gps_healthy: bool | None,
    tank_source: str,
    tank_seen: bool,
    tank_waiting: bool,
    need_home: bool = False,
) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """``(blocking, shown)``: what arming waits for, and what is only reported.
    ``need_home``: a field mission is placed at the autopilot's home position."""
    blocking: list[tuple[str, str]] = []
    shown: list[tuple[str, str]] = []
    if need_home and decoder.home_lat_lon_deg is None:
        blocking.append(("home position", "no HOME_POSITION with latitude and longitude"))
    if decoder.position.count == 0:
        blocking.append(("EKF local position", "no LOCAL_POSITION_NED"))
    if decoder.attitude.count == 0:
        blocking.append(("attitude", "no ATTITUDE(_QUATERNION)"))
    if decoder.prearm_ok is False:
        blocking.append(("pre-arm", "SYS_STATUS pre-arm checks failing"))
    if gps_healthy is False:
        shown.append(("GPS", "not healthy"))
    if tank_source != "none" and not tank_seen:
        (blocking if tank_waiting else shown).append(("tank reading", f"no {tank_source}"))
    return blocking, shown


def waiting_line(missing: list[tuple[str, str]], waited_s: float, patience_s: float) -> str:
    """``waiting 12 s / 90 s for: EKF local position (no LOCAL_POSITION_NED), ...``."""
    items = ", ".join(f"{name} ({detail})" for name, detail in missing)
    return f"waiting {waited_s:.0f} s / {patience_s:.0f} s for: {items}"


async def _wait_until_ready(
    report: PrepareReport,
    decoder: TelemetryDecoder,
    profile: Profile,
    tank_reading: Callable[[], float | None],
    gps: _GpsWatch,
    status: StatusSink | None,
) -> None:
    patience_s = profile.autopilot.ready_timeout_s
    tank = profile.tank
    started = time.monotonic()
    while True:
        waited = time.monotonic() - started
        tank_waiting = waited < tank.reading_timeout_s
        blocking, shown = missing_items(
            decoder,
            gps.healthy,
            tank.source,
            tank_reading() is not None,
            tank_waiting,
            need_home=profile.mission.kind == "field",
        )
        if not blocking:
            break
        if waited > patience_s:
            state_missing = [item for item in blocking if item[0] != "tank reading"]
            if state_missing:
                names = "; ".join(f"{n}: {d}" for n, d in state_missing)
                report.add("telemetry", False, f"not ready after {patience_s:.0f} s: {names}")
                return
            break
        if status is not None:
            status(waiting_line(blocking + shown, waited, patience_s))
        await asyncio.sleep(0.1)
    state = decoder.state()
    fine = bool(np.all(np.isfinite(state.position_enu_m)))
    report.add("telemetry", fine, f"position {np.round(state.position_enu_m, 2).tolist()} m ENU")
    if gps.healthy is False:
        report.add("GPS", False, "SYS_STATUS: GPS not healthy", fatal=False)
    tank_check(report, tank.source, tank.reading_timeout_s, tank.capacity_l, tank_reading())


# a first reading this far outside 0..capacity (litres) is not the tank
TANK_READING_MARGIN_L = 0.5


def tank_check(
    report: PrepareReport,
    source: str,
    timeout_s: float,
    capacity_l: float,
    volume_l: float | None,
) -> None:
    """A silent or implausible sensor is a finding (a field profile refuses it unless
    ``preflight.waive`` names "tank"); the mass then comes from the pump model."""
    if source == "none":
        report.add("tank", True, "no tank sensor (tank.source = 'none')", fatal=False)
    elif volume_l is None:
        report.add("tank", False, f"no {source} reading in {timeout_s:.0f} s", fatal=False)
    elif not -TANK_READING_MARGIN_L <= volume_l <= capacity_l + TANK_READING_MARGIN_L:
        report.add(
            "tank",
            False,
            f"{source}: {volume_l:.2f} L is outside 0..{capacity_l:g} L (tank.capacity_l)",
            fatal=False,
        )
    else:
        report.add("tank", True, f"{source}: {volume_l:.2f} L")


def field_check(
    report: PrepareReport,
    site: FieldSite,
    decoder: TelemetryDecoder,
    profile: Profile,
    liquid_aboard_l: float,
    resume: list[list[float]] | None = None,
) -> tuple[CoveragePlan, FlightPlan] | None:
    """The field placed at the autopilot's home and planned from where the vehicle
    stands, checked against the fence and the liquid aboard (each a check that refuses
    on any profile). None when there is no home or no state to place it from."""
    home, home_enu = decoder.home_lat_lon_deg, decoder.home_enu_m
    if home is None or home_enu is None or not decoder.has_state:
        report.add("field", False, "no home position (HOME_POSITION) to place the field at")
        return None
    state = decoder.state()
    xy = (float(state.position_enu_m[0]), float(state.position_enu_m[1]))
    try:
        coverage = site.place(home, home_enu, start_xy=xy, lines_lat_lon=resume)
        plan, _ = build_plan(profile, state, ground_height_m(profile, state, home_enu), coverage)
    except ConfigError as exc:
        report.add("field", False, str(exc))
        return None
    lat, lon = home
    resumed = "" if resume is None else f"; resumed: {len(coverage.pieces)} lines left"
    report.add(
        "field",
        True,
        f"{site.field.name!r} placed at home {lat:.7f}, {lon:.7f}: "
        f"{coverage.field.area_m2:.0f} m^2, {len(site.field.exclusions)} exclusion zones" + resumed,
    )
    for name, ok, detail in check_field_plan(profile, plan, coverage, liquid_aboard_l):
        report.add(name, ok, detail)
    return coverage, plan


def refuse_if_moving(decoder: TelemetryDecoder, profile: Profile) -> None:
    """A vehicle already armed and climbing is not one to take off with."""
    hb = decoder.heartbeat
    if hb is not None and hb.armed and profile.flight.takeoff == "offboard":
        state = decoder.state()
        if state.position_enu_m[2] > 0.5 and abs(state.velocity_enu_mps[2]) > 0.3:
            raise PreflightRefused("vehicle is already armed and moving; takeoff = 'airborne'?")


async def record_autopilot(
    recorder: FlightRecorder, driver: AutopilotDriver, profile: Profile
) -> None:
    """The autopilot's identity and the parameters that shaped this flight (for the record)."""
    from offboard.app.identify import NoProfileMatch, identify_autopilot

    link = driver.link
    recorder.event(0.0, "autopilot", f"{driver.name} system {link.target_system}")
    logger.info("autopilot: %s (system %s)", driver.name, link.target_system)
    hb = link.heartbeat
    if hb is None:
        recorder.summary["autopilot_identity"] = {}
        return
    try:
        identity = await identify_autopilot(
            link.endpoint,
            timeout_s=profile.connection.connect_timeout_s,
            heard=(hb.system_id, hb.component_id, hb.autopilot, hb.vehicle_type),
            reply_timeout_s=profile.connection.command_timeout_s,
            attempts=2,
        )
    except (NoProfileMatch, TimeoutError) as exc:
        recorder.summary["autopilot_identity"] = {"error": str(exc)}
        return
    recorder.summary["autopilot_identity"] = identity.as_dict()


def publish_checks(
    report: PrepareReport,
    recorder: FlightRecorder,
    ground_station: Any,
    autopilot: str,
    published: int = 0,
) -> None:
    """Every check in the record and each finding on the ground station before anything
    moves; ``PreflightRefused`` if a check that refuses failed or the record cannot be
    written. ``published``: the first checks, already announced by an earlier call."""
    recorder.summary["autopilot"] = autopilot
    recorder.summary["checks"] = [c.__dict__ for c in report.checks]
    recorder.summary["checks_verdict"] = report.verdict()
    for check in report.checks[published:]:
        verdict = "ok" if check.ok else "FAIL"
        recorder.event(0.0, "check", f"{check.name}: {verdict} {check.detail}")
        if not check.ok:
            ground_station.event("finding", f"{check.name}: {check.detail}")
    if report.refused:
        reason = "; ".join(f"{c.name}: {c.detail}" for c in report.refused)
        ground_station.event("refused", reason)
        raise PreflightRefused(reason)
    record_problem = recorder.check_writable()
    if record_problem is not None:
        raise PreflightRefused(f"record: {record_problem}")
