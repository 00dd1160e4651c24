"""The autopilot's vocabulary: behaviours, command results, mode kinds, setpoints,
the state estimate, status texts and rejection counters (plain data, ENU world /
FLU body)."""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from offboard.mavlink import mavlink_dialect as mavlink


class Behaviour(enum.Enum):
    """What the controllers do (the HEARTBEAT mode may say something else)."""

    MOTORS_OFF = "motors_off"
    IDLE = "idle"  # armed on the ground, motors at idle
    MANUAL = "manual"  # level attitude, pilot throttle (none without RC)
    ALT_HOLD = "alt_hold"  # level attitude, hold altitude
    HOLD = "hold"  # hold a position
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    EXTERNAL = "external"  # offboard / guided setpoints
    TERMINATED = "terminated"


class MavResult(enum.IntEnum):
    """MAV_RESULT, the answer to a command (typed: the dialect's constants are not)."""

    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED


class ModeKind(enum.Enum):
    MANUAL = "manual"
    ALT_HOLD = "alt_hold"
    POSITION = "position"
    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    EXTERNAL = "external"


@dataclass(frozen=True)
class ModeInfo:
    name: str
    kind: ModeKind
    base_mode_flags: int


class SetpointKind(enum.Enum):
    NONE = "none"
    ATTITUDE = "attitude"  # q (+ optional body rates ff) + thrust
    RATES = "rates"  # body rates + thrust
    POSITION = "position"  # position (+ velocity/accel ff)
    VELOCITY = "velocity"


@dataclass
class ExternalSetpoint:
    """The last accepted external setpoint, in ENU/FLU, stamped on receipt (sim time)."""

    kind: SetpointKind = SetpointKind.NONE
    received_t_s: float = -math.inf
    q_body_to_enu: np.ndarray | None = None
    rates_flu_radps: np.ndarray | None = None
    # PX4: collective thrust in N; ArduPilot climb-rate mode: climb_rate_mps instead
    thrust_n: float | None = None
    climb_rate_mps: float | None = None
    position_enu_m: np.ndarray | None = None
    velocity_enu_mps: np.ndarray | None = None
    accel_enu_mps2: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None


@dataclass(frozen=True)
class Estimate:
    """The autopilot's state estimate (truth plus sensor noise)."""

    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    acceleration_enu_mps2: np.ndarray
    q_body_to_enu: np.ndarray
    omega_body_flu_radps: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass
class StatusText:
    severity: int
    text: str


@dataclass
class Counters:
    """What the autopilot rejected or ignored, by reason."""

    rejected: Counter[str] = field(default_factory=Counter)

    def count(self, reason: str) -> None:
        self.rejected[reason] += 1


def within_setpoint_limits(
    position_enu_m: np.ndarray | None,
    velocity_enu_mps: np.ndarray | None,
    accel_enu_mps2: np.ndarray | None,
) -> bool:
    """Magnitudes no flight stack would act on (the loops would overflow on them)."""
    checks = ((position_enu_m, 1e6), (velocity_enu_mps, 100.0), (accel_enu_mps2, 100.0))
    return all(v is None or float(np.max(np.abs(v))) < limit for v, limit in checks)
