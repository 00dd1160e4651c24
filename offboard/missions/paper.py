"""The reference trajectory of the paper's numerical study (section 5.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.missions.references import ReferenceSample


@dataclass(frozen=True)
class PaperTrajectory:
    """``x_d = cos(0.5 t)``, ``y_d`` = 2 -> 1 (t = 10 s) -> 2 (t = 20 s), ``z_d = 1 + t``,
    ``psi_d = 0.5`` (section 5.1).

    Velocities and accelerations are the analytic derivatives. ``y_d`` is the
    paper's unsmoothed step: its derivative is a Dirac impulse at each switch, which
    no controller can use, so the feed-forward velocity and acceleration in y are
    zero everywhere (the same information the paper's controller receives: it forms
    ``z = xi - y_r`` with ``y_r`` built from the printed references). ``x_d`` and
    ``z_d`` are smooth; their feed-forward terms are exact.
    """

    duration_s: float = 30.0
    y_step_times_s: tuple[float, float] = (10.0, 20.0)
    y_levels_m: tuple[float, float, float] = (2.0, 1.0, 2.0)
    x_frequency_radps: float = 0.5
    climb_rate_mps: float = 1.0
    z_start_m: float = 1.0
    yaw_rad: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be positive and finite, got {self.duration_s!r}")

    def y_m(self, t_s: float) -> float:
        first, second = self.y_step_times_s
        if t_s < first:
            return self.y_levels_m[0]
        if t_s < second:
            return self.y_levels_m[1]
        return self.y_levels_m[2]

    def sample(self, t_s: float) -> ReferenceSample:
        t = min(max(float(t_s), 0.0), self.duration_s)
        held = float(t_s) > self.duration_s  # past the end: hold the final point at rest
        w = self.x_frequency_radps
        position = np.array(
            [math.cos(w * t), self.y_m(t), self.z_start_m + self.climb_rate_mps * t]
        )
        if held:
            velocity = np.zeros(3)
            acceleration = np.zeros(3)
        else:
            velocity = np.array([-w * math.sin(w * t), 0.0, self.climb_rate_mps])
            acceleration = np.array([-w * w * math.cos(w * t), 0.0, 0.0])
        return ReferenceSample(position, velocity, acceleration, self.yaw_rad, 0.0, False)
