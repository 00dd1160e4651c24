"""PX4 and ArduPilot drivers, the MAVLink link, and telemetry decoding (NED -> ENU)."""

from offboard.autopilot.drivers import (
    ArduPilotDriver,
    AutopilotDriver,
    PreflightRefused,
    PrepareReport,
    Px4Driver,
    driver_for,
)
from offboard.autopilot.link import CommandResult, VehicleLink
from offboard.autopilot.telemetry import TankReading, TelemetryDecoder
from offboard.state import VehicleState

__all__ = [
    "ArduPilotDriver",
    "AutopilotDriver",
    "CommandResult",
    "PreflightRefused",
    "PrepareReport",
    "Px4Driver",
    "TankReading",
    "TelemetryDecoder",
    "VehicleLink",
    "VehicleState",
    "driver_for",
]
