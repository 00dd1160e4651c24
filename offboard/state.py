"""The plain data the flight's pure parts exchange: what the vehicle is doing.

World ENU, body FLU (docs/frames.md). Importing this module loads numpy and the
frame helpers only: the control tick, the supervisor and the study share it
without pulling in the wire layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.frames import euler_from_quat


@dataclass(frozen=True)
class VehicleState:
    """What the controller sees: world ENU, body FLU."""

    vehicle_time_s: float
    received_s: float
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    q_body_to_enu: np.ndarray
    omega_body_flu_radps: np.ndarray
    attitude_vehicle_time_s: float

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        return euler_from_quat(self.q_body_to_enu)

    @property
    def yaw_rad(self) -> float:
        return self.euler_rad[2]


@dataclass(frozen=True)
class StatusText:
    received_s: float
    severity: int
    text: str


@dataclass(frozen=True)
class VehicleHealth:
    """What the autopilot reports about itself (None: not reported)."""

    sensors_present: int | None = None  # SYS_STATUS onboard_control_sensors_present
    sensors_health: int | None = None  # ... _health
    battery_charge_state: int | None = None  # BATTERY_STATUS (the propulsion pack)
    battery_remaining_pct: int | None = None  # SYS_STATUS (-1: not known)
    estimator_flags: int | None = None  # ESTIMATOR_STATUS flags
    system_status: int | None = None  # HEARTBEAT MAV_STATE
    texts: Sequence[StatusText] = ()  # the latest STATUSTEXTs, oldest first
