"""Before anything is armed: find the autopilot, pick its driver, check the vehicle.

Every failure here is a :class:`PreflightRefused` (exit 3, nothing armed).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import numpy as np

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
from offboard.profile import Profile

# waiting for the first tank reading (the model starts full without one)
TANK_READING_TIMEOUT_S = 5.0
_EXPECTED_AUTOPILOT = {"px4": MAV_AUTOPILOT_PX4, "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA}


async def connect_driver(
    link: VehicleLink, profile: Profile, url: str, position_targets: bool
) -> AutopilotDriver:
    """Wait for the autopilot's HEARTBEAT and build the driver for its stack."""
    timeout_s = profile.connection.connect_timeout_s
    try:
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), timeout_s)
    except TimeoutError:
        raise PreflightRefused(
            f"no autopilot HEARTBEAT on {url} within {timeout_s:.0f} s"
        ) from None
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


async def check_vehicle(
    driver: AutopilotDriver,
    decoder: TelemetryDecoder,
    profile: Profile,
    tank_reading: Callable[[], float | None],
) -> PrepareReport:
    """Streams requested, the stack's own checks, telemetry and tank present.

    ``tank_reading()`` is the latest tank volume (L) the flight has queued, None
    before the first.
    """
    await driver.request_streams(profile.tank.source)
    report = PrepareReport()
    await driver.prepare(report, profile.autopilot.check_failsafe_params)
    await _wait_for_state(report, decoder, profile.autopilot.ready_timeout_s)
    await _wait_for_tank(report, profile.tank.source, tank_reading)
    return report


def refuse_if_moving(decoder: TelemetryDecoder, profile: Profile) -> None:
    """A vehicle already armed and climbing is not one to take off with."""
    hb = decoder.heartbeat
    if hb is not None and hb.armed and profile.flight.takeoff == "offboard":
        state = decoder.state()
        if state.position_enu_m[2] > 0.5 and abs(state.velocity_enu_mps[2]) > 0.3:
            raise PreflightRefused("vehicle is already armed and moving; takeoff = 'airborne'?")


async def _wait_for_state(
    report: PrepareReport, decoder: TelemetryDecoder, timeout_s: float
) -> None:
    deadline = time.monotonic() + timeout_s
    while not decoder.has_state:
        if time.monotonic() > deadline:
            report.add("telemetry", False, "no LOCAL_POSITION_NED + attitude telemetry")
            return
        await asyncio.sleep(0.05)
    state = decoder.state()
    fine = bool(np.all(np.isfinite(state.position_enu_m)))
    report.add("telemetry", fine, f"position {np.round(state.position_enu_m, 2).tolist()} m ENU")


async def _wait_for_tank(
    report: PrepareReport, source: str, tank_reading: Callable[[], float | None]
) -> None:
    if source == "none":
        report.add("tank", True, "no tank sensor; mass from the pump model only", fatal=False)
        return
    deadline = time.monotonic() + TANK_READING_TIMEOUT_S
    while tank_reading() is None and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    volume_l = tank_reading()
    if volume_l is not None:
        report.add("tank", True, f"{source}: {volume_l:.2f} L")
    else:
        report.add("tank", False, f"no {source} reading yet; the model starts full", fatal=False)
