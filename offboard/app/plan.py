"""The whole flight as one reference: climb to the mission, the mission, land.

Pure. The mission (hover, paper, spray pass, CSV) is shifted to where the
vehicle stands when we take over (``relative_to_start``), a minimum-jerk
climb joins the ground to the mission's first point when they differ, and a
minimum-jerk descent to the ground follows the mission's last point. After the
descent the reference sinks a little below the ground so that the
controller's thrust falls and touchdown is unambiguous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.missions import Reference, ReferenceSample

PRESS_DOWN_M = 0.4  # reference depth below the ground once landed
PRESS_DOWN_RATE_MPS = 0.3


@dataclass(frozen=True)
class MinimumJerk:
    """``p(t) = a + (b - a) s(t/T)``, ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``."""

    start_enu_m: np.ndarray
    end_enu_m: np.ndarray
    duration_s: float

    @staticmethod
    def between(start: np.ndarray, end: np.ndarray, speed_mps: float) -> MinimumJerk:
        distance = float(np.linalg.norm(end - start))
        # the peak speed of the profile is 1.875 d / T
        duration = max(1.875 * distance / speed_mps, 0.0)
        return MinimumJerk(np.asarray(start, float), np.asarray(end, float), duration)

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.duration_s <= 0.0:
            return self.end_enu_m.copy(), np.zeros(3), np.zeros(3)
        tau = min(max(t_s / self.duration_s, 0.0), 1.0)
        delta = self.end_enu_m - self.start_enu_m
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration_s
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration_s**2
        return self.start_enu_m + s * delta, ds * delta, dds * delta


class FlightPlan:
    """Climb + mission + landing; ``phase(t)`` names which part is active."""

    def __init__(
        self,
        mission: Reference,
        start_enu_m: np.ndarray,
        *,
        relative_to_start: bool,
        climb_speed_mps: float,
        land_speed_mps: float,
        land: bool = True,
        ground_z_m: float | None = None,
        min_climb_m: float = 0.05,
    ) -> None:
        """``ground_z_m``: the ground height (None: the vehicle stands on it at the start;
        give it when taking over in the air, e.g. 0 = the local origin)."""
        self.mission = mission
        self.start_enu_m = np.asarray(start_enu_m, dtype=float).copy()
        self.ground_z_m = float(self.start_enu_m[2]) if ground_z_m is None else float(ground_z_m)
        self.offset_enu_m = np.zeros(3)
        if relative_to_start:
            self.offset_enu_m = np.array(
                [self.start_enu_m[0], self.start_enu_m[1], self.ground_z_m]
            )
        first = mission.sample(0.0)
        first_position = first.position_enu_m + self.offset_enu_m
        self.first_yaw_rad = first.yaw_rad
        if float(np.linalg.norm(first_position - self.start_enu_m)) > min_climb_m:
            self.climb = MinimumJerk.between(self.start_enu_m, first_position, climb_speed_mps)
        else:
            self.climb = MinimumJerk(first_position, first_position, 0.0)
        last = mission.sample(mission.duration_s)
        self.last_yaw_rad = last.yaw_rad
        last_position = last.position_enu_m + self.offset_enu_m
        self.land = land
        touchdown = np.array([last_position[0], last_position[1], self.ground_z_m])
        self.descent = MinimumJerk.between(last_position, touchdown, land_speed_mps)
        self.t_mission_start_s = self.climb.duration_s
        self.t_mission_end_s = self.t_mission_start_s + mission.duration_s
        self.t_land_end_s = self.t_mission_end_s + (self.descent.duration_s if land else 0.0)

    @property
    def duration_s(self) -> float:
        return self.t_land_end_s

    def phase(self, t_s: float) -> str:
        if t_s < self.t_mission_start_s:
            return "climb"
        if t_s < self.t_mission_end_s:
            return "mission"
        if self.land and t_s < self.t_land_end_s:
            return "land"
        return "landed" if self.land else "hold"

    def sample(self, t_s: float) -> ReferenceSample:
        if t_s < self.t_mission_start_s:
            p, v, a = self.climb.at(t_s)
            return ReferenceSample(p, v, a, self.first_yaw_rad, 0.0, False)
        if t_s < self.t_mission_end_s or not self.land:
            ref = self.mission.sample(t_s - self.t_mission_start_s)
            return ReferenceSample(
                ref.position_enu_m + self.offset_enu_m,
                ref.velocity_enu_mps,
                ref.acceleration_enu_mps2,
                ref.yaw_rad,
                ref.yaw_rate_radps,
                ref.pump_on and t_s < self.t_mission_end_s,
            )
        t_land = t_s - self.t_mission_end_s
        p, v, a = self.descent.at(t_land)
        if t_s >= self.t_land_end_s:
            sink = min(PRESS_DOWN_M, PRESS_DOWN_RATE_MPS * (t_s - self.t_land_end_s))
            p = p - np.array([0.0, 0.0, sink])
            v = np.array([0.0, 0.0, -PRESS_DOWN_RATE_MPS if sink < PRESS_DOWN_M else 0.0])
        return ReferenceSample(p, v, a, self.last_yaw_rad, 0.0, False)


def finite(values: Any) -> bool:
    return all(math.isfinite(float(v)) for v in np.ravel(values))
