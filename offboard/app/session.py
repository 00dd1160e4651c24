"""One flight's link to the autopilot: open it, and close it whatever happened.

The endpoint (with its tlog), the telemetry decoder, the :class:`VehicleLink`
with our 1 Hz heartbeat, and what the ground station hears from us
(:class:`GroundStationReporter`: through the autopilot, and straight to the
profile's ``connection.ground_station_url`` if it names one). ``open_endpoint``
is the seam where a test puts a wrapper (dropping, corrupting or delaying
messages) around the real endpoint.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.arming import engage_error, engage_status
from offboard.app.supervisor import Snapshot
from offboard.app.tick import TickOutput
from offboard.app.timing import ClockTick
from offboard.autopilot import AutopilotDriver, TelemetryDecoder, VehicleLink
from offboard.autopilot.ground_station import GroundStationReporter
from offboard.configuration import ConfigError
from offboard.mavlink import MavlinkEndpoint
from offboard.mavlink import SigningConfig as WireSigning
from offboard.profile import Profile
from offboard.state import VehicleState

EndpointOpener = Callable[..., Awaitable[Any]]


def load_signing(profile: Profile) -> WireSigning | None:
    signing = profile.connection.signing
    if not signing.enabled:
        return None
    if signing.key_file is None:
        raise ConfigError("connection.signing.key_file: signing is enabled but no key file given")
    try:
        text = signing.key_file.read_text().strip()
        key = bytes.fromhex(text)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"connection.signing.key_file: {exc}") from None
    if len(key) != 32:
        raise ConfigError("connection.signing.key_file: key must be 64 hex characters (32 bytes)")
    return WireSigning(key, link_id=signing.link_id, accept_unsigned=signing.accept_unsigned)


@dataclass
class Session:
    endpoint: Any  # a MavlinkEndpoint, or a test's wrapper around one
    decoder: TelemetryDecoder
    link: VehicleLink
    ground_station: GroundStationReporter = field(default_factory=lambda: GroundStationReporter([]))
    ground_station_endpoint: Any = None

    def snapshot(
        self,
        driver: AutopilotDriver,
        clock: ClockTick,
        wall: float,
        *,
        vehicle_clock: bool,
        loop_gap_s: float,
        stop_reason: str | None,
        abort_reason: str | None = None,
        watchdog_reason: str | None,
        engage_task: asyncio.Task[None] | None,
    ) -> Snapshot:
        """What the link knows at one tick, for the supervisor (ages on the loop's clock:
        the vehicle's in lockstep, the wall's otherwise)."""
        decoder, hb, state = self.decoder, self.link.heartbeat, clock.state
        if vehicle_clock and hb is not None:
            heartbeat_age_s = decoder.latest_vehicle_time_s - hb.vehicle_time_s
        else:
            heartbeat_age_s = math.nan if hb is None else wall - hb.received_s
        return Snapshot(
            now=clock.now,
            wall_s=wall,
            telemetry_fresh=clock.fresh,
            state_age_s=wall - state.received_s,
            vehicle_age_s=decoder.latest_vehicle_time_s - state.vehicle_time_s,
            heartbeat_age_s=heartbeat_age_s,
            loop_gap_s=loop_gap_s,
            armed=None if hb is None else hb.armed,
            engaged=driver.is_engaged(),
            mode_name=driver.mode_name(),
            stop_reason=stop_reason,
            abort_reason=abort_reason,
            watchdog_reason=watchdog_reason,
            engage=engage_status(engage_task),
            engage_error=engage_error(engage_task),
            on_ground=decoder.on_ground,
            health=decoder.health(),
        )

    async def close(self) -> None:
        await self.link.stop()
        await self.endpoint.close()
        if self.ground_station_endpoint is not None:
            await self.ground_station_endpoint.close()
        if self.endpoint.tlog is not None:
            self.endpoint.tlog.close()


async def open_session(
    profile: Profile,
    url: str,
    signing: WireSigning | None,
    tlog_path: Path | None,
    open_endpoint: EndpointOpener = MavlinkEndpoint.open,
) -> Session:
    """Open the link and start our heartbeat (``OSError`` if the link cannot open)."""
    connection = profile.connection
    endpoint = await open_endpoint(
        url,
        source_system=connection.source_system,
        source_component=connection.source_component,
        signing=signing,
        tlog=tlog_path,
        connect_timeout_s=connection.connect_timeout_s,
    )
    tank = profile.tank
    decoder = TelemetryDecoder(
        max_speed_mps=max(profile.limits.max_speed_mps * 2.0, 5.0),
        tank_capacity_l=tank.capacity_l,
        fuel_status_id=tank.fuel_status_id,
        battery_id=tank.battery_id,
    )
    link = VehicleLink(
        endpoint,
        decoder,
        target_system=connection.target_system,
        command_timeout_s=connection.command_timeout_s,
        command_retries=connection.command_retries,
    )
    link.start_heartbeat()
    senders: list[Any] = [link.send]
    gcs_endpoint = None
    if connection.ground_station_url is not None:
        try:
            gcs_endpoint = await MavlinkEndpoint.open(
                connection.ground_station_url,
                source_system=connection.source_system,
                source_component=connection.source_component,
                connect_timeout_s=connection.connect_timeout_s,
            )
        except BaseException:
            await link.stop()
            await endpoint.close()
            raise
        senders.append(gcs_endpoint.send)
    reporter = GroundStationReporter(senders, connection.ground_station_rate_hz)
    return Session(endpoint, decoder, link, reporter, gcs_endpoint)


def publish_values(
    reporter: GroundStationReporter,
    now_s: float,
    state: VehicleState,
    out: TickOutput,
) -> None:
    """The live NAMED_VALUE_FLOATs of one flying tick (rate-limited by the reporter)."""
    ref, mass, command = out.reference, out.mass, out.command
    if ref is None or mass is None or not reporter.values_due(now_s):
        return  # most ticks: nothing to compute
    error_m = float(np.linalg.norm(state.position_enu_m - ref.position_enu_m))
    saturated = math.nan if command is None else float(command.saturated)
    vehicle_ms = state.vehicle_time_s * 1e3 if math.isfinite(state.vehicle_time_s) else 0.0
    reporter.values(
        now_s,
        int(vehicle_ms),
        mass.total_mass_kg,
        mass.liquid_volume_l,
        error_m,
        saturated,
    )
