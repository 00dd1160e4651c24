"""When the vehicle itself fails: the autopilot's own failsafes, read from telemetry.

Pure: the edge decodes SYS_STATUS, BATTERY_STATUS, ESTIMATOR_STATUS, HEARTBEAT and
STATUSTEXT into a :class:`VehicleHealth` (:mod:`offboard.autopilot.telemetry`); the
supervisor hands it to :class:`VehicleFaultMonitor` every tick in flight and gets a
:class:`VehicleFaultReport` back once something the autopilot reports means the
flight cannot go on: the position estimate lost (GPS loss, EKF failure), the battery
low or critical, RC lost, the autopilot's own fence breached, a motor failed.

What was already so when the flight took off (a SITL without an RC receiver, a
sensor the autopilot never calls healthy) is the vehicle as it is, not a fault: the
monitor takes a baseline at take-off and reports only what changes after it. Texts
count when they arrive after take-off, at WARNING or worse.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from offboard.state import StatusText, VehicleHealth

# MAV_SYS_STATUS_SENSOR bits (MAVLink common)
SENSOR_GPS = 0x20
SENSOR_RC_RECEIVER = 0x10000
SENSOR_MOTOR_OUTPUTS = 0x8000
SENSOR_GEOFENCE = 0x100000
SENSOR_AHRS = 0x200000
SENSOR_BATTERY = 0x2000000
SENSOR_XY_POSITION_CONTROL = 0x4000
# ESTIMATOR_STATUS flags (ESTIMATOR_STATUS_FLAGS)
ESTIMATOR_POS_HORIZ_REL = 8
ESTIMATOR_POS_HORIZ_ABS = 16
# MAV_BATTERY_CHARGE_STATE
CHARGE_LOW = 2
CHARGE_CRITICAL = 3
CHARGE_EMERGENCY = 4
CHARGE_FAILED = 5
# MAV_SEVERITY: WARNING and worse (lower numbers are worse)
SEVERITY_WARNING = 4
# MAV_STATE
STATE_CRITICAL = 5
STATE_EMERGENCY = 6


class VehicleFault(enum.Enum):
    """The reason class of a vehicle fault; each ends the flight with its own outcome."""

    NAVIGATION = "navigation"  # GPS lost, EKF failed, the position estimate invalid
    BATTERY_LOW = "battery_low"
    BATTERY_CRITICAL = "battery_critical"
    RC_LOST = "rc_lost"
    FENCE = "fence"  # the autopilot's own geofence
    MOTOR = "motor"  # a motor or ESC failure
    FAILSAFE = "failsafe"  # the autopilot says it is in failsafe, reason not given


@dataclass(frozen=True)
class VehicleFaultReport:
    fault: VehicleFault
    detail: str  # the autopilot's own words where it gave any

    @property
    def reason(self) -> str:
        return f"vehicle fault ({self.fault.value}): {self.detail}"


# words in a STATUSTEXT (lower case) -> the fault they report; the first match wins,
# so the more specific come first. A text about the battery is critical when it says
# so (PX4 "Critical / Emergency battery level!", "Dangerously low battery! Landing";
# ArduPilot "Battery 1 is critical"), low otherwise ("Low battery level! Return
# advised", "Battery 1 is low").
BATTERY_WORDS = ("battery", "batt ")
BATTERY_CRITICAL_WORDS = ("critical", "emergency", "dangerous", "failed")
TEXT_FAULTS: tuple[tuple[tuple[str, ...], VehicleFault], ...] = (
    (("gps", "gnss", "ekf", "position estimate", "local position", "navigation",
      "lost aiding", "dead reckoning"),
     VehicleFault.NAVIGATION),
    (("rc lost", "radio failsafe", "no rc", "manual control lost", "rc failsafe",
      "throttle failsafe", "rc signal lost"),
     VehicleFault.RC_LOST),
    (("fence",), VehicleFault.FENCE),
    (("motor", "esc ", "esc:", "thrust loss", "engine fail"), VehicleFault.MOTOR),
    (("failsafe",), VehicleFault.FAILSAFE),
)  # fmt: skip


def classify_text(text: str) -> VehicleFault | None:
    """The fault a STATUSTEXT reports, if any."""
    low = text.lower()
    if any(word in low for word in BATTERY_WORDS):
        if any(word in low for word in BATTERY_CRITICAL_WORDS):
            return VehicleFault.BATTERY_CRITICAL
        return VehicleFault.BATTERY_LOW
    for words, fault in TEXT_FAULTS:
        if any(word in low for word in words):
            return fault
    return None


def _conditions(health: VehicleHealth) -> dict[VehicleFault, str]:
    """What the telemetry bits say now (texts aside), fault -> detail."""
    found: dict[VehicleFault, str] = {}
    present, healthy = health.sensors_present, health.sensors_health
    if present is not None and healthy is not None:

        def unhealthy(bit: int) -> bool:
            return bool(present & bit) and not healthy & bit

        if unhealthy(SENSOR_GPS):
            found[VehicleFault.NAVIGATION] = "SYS_STATUS: GPS unhealthy"
        elif unhealthy(SENSOR_AHRS):
            found[VehicleFault.NAVIGATION] = "SYS_STATUS: AHRS / estimator unhealthy"
        if unhealthy(SENSOR_RC_RECEIVER):
            found[VehicleFault.RC_LOST] = "SYS_STATUS: RC receiver unhealthy"
        if unhealthy(SENSOR_GEOFENCE):
            found[VehicleFault.FENCE] = "SYS_STATUS: geofence breached"
        if unhealthy(SENSOR_MOTOR_OUTPUTS):
            found[VehicleFault.MOTOR] = "SYS_STATUS: motor outputs unhealthy"
        if unhealthy(SENSOR_BATTERY):
            found[VehicleFault.BATTERY_LOW] = "SYS_STATUS: battery unhealthy"
    flags = health.estimator_flags
    # (not the GPS-glitch bit: real PX4 SITL raises it for moments in a normal pass while
    # the estimate stays good; only a position the estimator has given up counts)
    horizontal = ESTIMATOR_POS_HORIZ_REL | ESTIMATOR_POS_HORIZ_ABS
    if flags is not None and VehicleFault.NAVIGATION not in found and not flags & horizontal:
        found[VehicleFault.NAVIGATION] = "ESTIMATOR_STATUS: horizontal position invalid"
    charge = health.battery_charge_state
    if charge is not None:
        if charge >= CHARGE_CRITICAL:
            names = {CHARGE_CRITICAL: "critical", CHARGE_EMERGENCY: "emergency"}
            found[VehicleFault.BATTERY_CRITICAL] = (
                f"BATTERY_STATUS: charge {names.get(charge, 'failed')}"
            )
        elif charge == CHARGE_LOW:
            found.setdefault(VehicleFault.BATTERY_LOW, "BATTERY_STATUS: charge low")
    if health.system_status in (STATE_CRITICAL, STATE_EMERGENCY) and not found:
        found[VehicleFault.FAILSAFE] = "HEARTBEAT: system status critical"
    return found


# when several hold at once, the one the flight reports (the most urgent first)
PRIORITY = (
    VehicleFault.MOTOR,
    VehicleFault.BATTERY_CRITICAL,
    VehicleFault.NAVIGATION,
    VehicleFault.FENCE,
    VehicleFault.RC_LOST,
    VehicleFault.BATTERY_LOW,
    VehicleFault.FAILSAFE,
)


class VehicleFaultMonitor:
    """New vehicle faults since take-off; ``check`` once per tick in flight."""

    def __init__(self) -> None:
        self._baseline: frozenset[VehicleFault] | None = None
        self._since_s: float | None = None

    def take_off(self, health: VehicleHealth | None, now_s: float) -> None:
        """What holds now is the vehicle as it is: not reported later. Texts older than
        ``now_s`` (the edge's receive clock) are history."""
        self._baseline = frozenset(_conditions(health)) if health is not None else frozenset()
        self._since_s = now_s

    def check(self, health: VehicleHealth | None) -> VehicleFaultReport | None:
        if health is None or self._baseline is None:
            return None
        found = {f: d for f, d in _conditions(health).items() if f not in self._baseline}
        since = self._since_s if self._since_s is not None else float("-inf")
        for text in health.texts:
            if text.received_s < since or text.severity > SEVERITY_WARNING:
                continue
            fault = classify_text(text.text)
            if fault is not None:
                # the autopilot's own words are the better detail
                found[fault] = f'"{text.text}"'
        for fault in PRIORITY:
            if fault in found:
                return VehicleFaultReport(fault, found[fault])
        return None


__all__ = [
    "StatusText",
    "VehicleFault",
    "VehicleFaultMonitor",
    "VehicleFaultReport",
    "VehicleHealth",
    "classify_text",
]
