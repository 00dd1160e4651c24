"""One flight's link to the autopilot: open it, and close it whatever happened.

The endpoint (with its tlog), the telemetry decoder and the :class:`VehicleLink`
with our 1 Hz heartbeat. ``open_endpoint`` is the seam where a test puts a
wrapper (dropping, corrupting or delaying messages) around the real endpoint.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.autopilot import TelemetryDecoder, VehicleLink
from offboard.configuration import ConfigError
from offboard.mavlink import MavlinkEndpoint
from offboard.mavlink import SigningConfig as WireSigning
from offboard.profile import Profile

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

    async def close(self) -> None:
        await self.link.stop()
        await self.endpoint.close()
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
    return Session(endpoint, decoder, link)
