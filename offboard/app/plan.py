"""The whole flight as one reference: climb to the mission, the mission, land.

Pure. The mission (hover, paper, spray pass, CSV) is shifted to where the
vehicle stands when we take over (``relative_to_start``, horizontally; heights
stay above the take-off ground), a minimum-jerk climb joins the vehicle's
state at engage (position, velocity, yaw: zero tracking error, so taking over
in the air is bumpless) to the mission's first point when they differ, and a
minimum-jerk descent to the ground follows the mission's last point. After the
descent the reference sinks a little below the ground so that the
controller's thrust falls and touchdown is unambiguous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from offboard.missions import Reference, ReferenceSample

PRESS_DOWN_M = 0.4  # reference depth below the ground once landed
PRESS_DOWN_RATE_MPS = 0.3
# joining the mission from the state at engage: the gentlest of these bounds the time
JOIN_MAX_ACCEL_MPS2 = 1.0  # to bring the engage velocity to rest
JOIN_MAX_YAW_RATE_RADPS = 0.5


class HorizontalFence(Protocol):
    """A fence in the plan's horizontal plane (a field's boundary + margin)."""

    name: str

    def outside_m(self, x_m: float, y_m: float) -> float: ...


@dataclass(frozen=True)
class MinimumJerk:
    """From ``a`` (velocity ``v0``, at rest when not given) to ``b`` at rest in ``T``.

    With ``v0 = 0``: ``p(t) = a + (b - a) s(t/T)``, ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``;
    otherwise the quintic with the same rest-to-rest end and the given start velocity
    (zero start and end acceleration).
    """

    start_enu_m: np.ndarray
    end_enu_m: np.ndarray
    duration_s: float
    start_velocity_enu_mps: np.ndarray | None = None

    @staticmethod
    def between(
        start: np.ndarray,
        end: np.ndarray,
        speed_mps: float,
        start_velocity: np.ndarray | None = None,
        min_duration_s: float = 0.0,
    ) -> MinimumJerk:
        distance = float(np.linalg.norm(end - start))
        # the peak speed of the profile is 1.875 d / T
        duration = max(1.875 * distance / speed_mps, min_duration_s, 0.0)
        # never faster than JOIN_MAX_ACCEL_MPS2 (the profile's peak acceleration is
        # 5.77 d / T^2), however short the way (4 cm at the climb speed took 0.09 s)
        duration = max(duration, math.sqrt(5.77 * distance / JOIN_MAX_ACCEL_MPS2))
        v0 = None
        if start_velocity is not None and float(np.linalg.norm(start_velocity)) > 0.0:
            v0 = np.asarray(start_velocity, float).copy()
            # stopping v0 on the spot, the quintic's peak deceleration is 3.9 v0 / T
            duration = max(duration, 4.0 * float(np.linalg.norm(v0)) / JOIN_MAX_ACCEL_MPS2)
        return MinimumJerk(np.asarray(start, float), np.asarray(end, float), duration, v0)

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.duration_s <= 0.0:
            return self.end_enu_m.copy(), np.zeros(3), np.zeros(3)
        T = self.duration_s
        tau = min(max(t_s / T, 0.0), 1.0)
        if self.start_velocity_enu_mps is None:
            delta = self.end_enu_m - self.start_enu_m
            s = tau**3 * (10 - 15 * tau + 6 * tau**2)
            ds = 30 * tau**2 * (1 - tau) ** 2 / T
            dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
            return self.start_enu_m + s * delta, ds * delta, dds * delta
        # p = p0 + v0 T tau + c3 tau^3 + c4 tau^4 + c5 tau^5, rest at tau = 1
        v0t = self.start_velocity_enu_mps * T
        rest = self.end_enu_m - self.start_enu_m - v0t
        c3 = 10 * rest + 4 * v0t
        c4 = -15 * rest - 7 * v0t
        c5 = 6 * rest + 3 * v0t
        p = self.start_enu_m + v0t * tau + c3 * tau**3 + c4 * tau**4 + c5 * tau**5
        v = (v0t + 3 * c3 * tau**2 + 4 * c4 * tau**3 + 5 * c5 * tau**4) / T
        a = (6 * c3 * tau + 12 * c4 * tau**2 + 20 * c5 * tau**3) / T**2
        if t_s >= T:
            return self.end_enu_m.copy(), np.zeros(3), np.zeros(3)
        return p, v, a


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
        start_velocity_enu_mps: np.ndarray | None = None,
        start_yaw_rad: float | None = None,
        fence: HorizontalFence | None = None,
        on_empty: str | None = None,
    ) -> None:
        """``ground_z_m``: the ground height (None: the vehicle stands on it at the start;
        give it when taking over in the air: the home / take-off ground).
        ``start_velocity_enu_mps`` and ``start_yaw_rad``: the vehicle's at engage; the
        reference starts from them (None: at rest, already at the mission's yaw).
        ``fence``: the mission's own horizontal fence (a field's), which replaces the
        circle around the start. ``on_empty``: the tank running dry in the mission hands
        the vehicle back with this action (a field's refill stop; None: fly on)."""
        self.mission = mission
        self.fence = fence
        self.on_empty = on_empty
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
        self.start_yaw_rad = first.yaw_rad if start_yaw_rad is None else float(start_yaw_rad)
        # the short way round to the mission's heading
        self.yaw_turn_rad = math.remainder(self.first_yaw_rad - self.start_yaw_rad, math.tau)
        v0 = None if start_velocity_enu_mps is None else np.asarray(start_velocity_enu_mps, float)
        moving = v0 is not None and float(np.linalg.norm(v0)) > 0.02
        turning = abs(self.yaw_turn_rad) > 0.02
        far = float(np.linalg.norm(first_position - self.start_enu_m)) > min_climb_m
        # the position join and the yaw turn each take their own time: stretching the
        # join for a slow yaw turn lets the engage velocity carry the reference on (a
        # quintic from 0.26 m/s over 6 s overshot 0.3 m on PX4 SIH); the position waits
        # at the mission's first point while the turn ends
        self.climb_yaw_s = 1.875 * abs(self.yaw_turn_rad) / JOIN_MAX_YAW_RATE_RADPS
        if far or moving or turning:
            self.climb = MinimumJerk.between(
                self.start_enu_m,
                first_position,
                climb_speed_mps,
                start_velocity=v0 if moving else None,
            )
        else:
            self.climb = MinimumJerk(first_position, first_position, 0.0)
            self.yaw_turn_rad = 0.0
            self.climb_yaw_s = 0.0
        last = mission.sample(mission.duration_s)
        self.last_yaw_rad = last.yaw_rad
        last_position = last.position_enu_m + self.offset_enu_m
        self.land = land
        touchdown = np.array([last_position[0], last_position[1], self.ground_z_m])
        self.descent = MinimumJerk.between(last_position, touchdown, land_speed_mps)
        self.t_mission_start_s = max(self.climb.duration_s, self.climb_yaw_s)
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
            yaw, yaw_rate = self._climb_yaw(t_s)
            return ReferenceSample(p, v, a, yaw, yaw_rate, False)
        if t_s < self.t_mission_end_s or not self.land:
            ref = self.mission.sample(t_s - self.t_mission_start_s)
            return ref.moved(self.offset_enu_m, ref.pump_on and t_s < self.t_mission_end_s)
        t_land = t_s - self.t_mission_end_s
        p, v, a = self.descent.at(t_land)
        if t_s >= self.t_land_end_s:
            sink = min(PRESS_DOWN_M, PRESS_DOWN_RATE_MPS * (t_s - self.t_land_end_s))
            p = p - np.array([0.0, 0.0, sink])
            v = np.array([0.0, 0.0, -PRESS_DOWN_RATE_MPS if sink < PRESS_DOWN_M else 0.0])
        return ReferenceSample(p, v, a, self.last_yaw_rad, 0.0, False)

    def _climb_yaw(self, t_s: float) -> tuple[float, float]:
        """From the yaw at engage to the mission's, minimum-jerk over the climb."""
        duration = self.t_mission_start_s
        if duration <= 0.0 or self.yaw_turn_rad == 0.0:
            return self.first_yaw_rad, 0.0
        tau = min(max(t_s / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / duration
        yaw = math.remainder(self.start_yaw_rad + s * self.yaw_turn_rad, math.tau)
        return yaw, ds * self.yaw_turn_rad


def finite(values: Any) -> bool:
    return all(math.isfinite(float(v)) for v in np.ravel(values))
