"""Faults of the vehicle itself, injected into the mock (pure: no I/O, no clock).

What the real stacks offer, the personalities take the same way (PX4
``MAV_CMD_INJECT_FAILURE`` with ``SYS_FAILURE_EN``; ArduCopter ``SIM_GPS1_ENABLE``,
``SIM_BATT_VOLTAGE``, ``SIM_ENGINE_FAIL``, ``SIM_RC_FAIL``); the tests and the
fault probes may also call :meth:`vehicle_mock.autopilot.base.Autopilot.inject`
directly. Each fault changes what the plant does (a cut rotor) or what the
autopilot believes and reports (the GPS, the battery, RC, the fence), and the
personality answers it with its own failsafe (see ``check_vehicle_faults`` in
``px4.py`` / ``ardupilot.py``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np


class Fault(enum.Enum):
    GPS = "gps"  # no GPS: the estimator dead-reckons, then has no horizontal position
    BATTERY_LOW = "battery_low"  # the pack sags to the low threshold
    BATTERY_CRITICAL = "battery_critical"  # ... to the critical one
    RC = "rc"  # the RC link lost
    FENCE = "fence"  # the autopilot's own fence breached
    MOTOR = "motor"  # rotor 1 cut (the plant gets no thrust from it)


# the horizontal drift of a dead-reckoning estimate without GPS (a constant velocity
# error, m/s): what makes a position controller on it wander
DEAD_RECKONING_DRIFT_MPS = 0.3


@dataclass
class InjectedFaults:
    """Which faults are on, since when (the autopilot's simulated time)."""

    since_s: dict[Fault, float] = field(default_factory=dict)
    failed_rotor: int = 0  # MOTOR: which rotor (0-based, PX4 order)
    # the estimator's resets so far (an EKF reset, a GPS switch): its local position
    # stepped by this, for good
    position_reset_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _drift_direction: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.8, 0.0]))

    def on(self, fault: Fault) -> bool:
        return fault in self.since_s

    def age_s(self, fault: Fault, now_s: float) -> float:
        """How long the fault has been on (-inf: it is not)."""
        start = self.since_s.get(fault)
        return -math.inf if start is None else now_s - start

    def set(self, fault: Fault, on: bool, now_s: float) -> bool:
        """Switch a fault; True if that changed anything."""
        if on and fault not in self.since_s:
            self.since_s[fault] = now_s
            return True
        if not on and fault in self.since_s:
            del self.since_s[fault]
            return True
        return False

    def position_drift_m(self, now_s: float) -> np.ndarray:
        """The dead-reckoning error of the position estimate without GPS."""
        age = self.age_s(Fault.GPS, now_s)
        if age <= 0.0:
            return np.zeros(3)
        drift: np.ndarray = self._drift_direction * (DEAD_RECKONING_DRIFT_MPS * age)
        return drift

    def rotor_scale(self) -> np.ndarray:
        """Per-rotor command scale: 0 for a cut rotor."""
        scale = np.ones(4)
        if self.on(Fault.MOTOR):
            scale[self.failed_rotor] = 0.0
        return scale


__all__ = ["DEAD_RECKONING_DRIFT_MPS", "Fault", "InjectedFaults"]
