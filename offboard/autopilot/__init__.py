"""PX4 and ArduPilot drivers, the MAVLink link, and telemetry decoding (NED -> ENU)."""

from offboard.autopilot.checks import Check, PreflightRefused, PrepareReport
from offboard.autopilot.drivers import ArduPilotDriver, AutopilotDriver, Px4Driver, driver_for
from offboard.autopilot.link import CommandResult, VehicleLink
from offboard.autopilot.telemetry import TankReading, TelemetryDecoder
from offboard.state import VehicleState

__all__ = [
    "ArduPilotDriver",
    "AutopilotDriver",
    "Check",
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
