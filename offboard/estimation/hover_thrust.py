"""Online thrust-model learning for attitude offboard, where PX4 does not learn.

PX4's ``mc_hover_thrust_estimator`` runs inside the position controller and is
idle in attitude offboard, and ArduPilot's ``MOT_THST_HOVER`` learning is tied
to its own altitude controller. The companion therefore learns the map from
collective thrust in newtons to the normalised thrust the autopilot expects.

Model: the normalised command ``T`` produces ``k T`` newtons along body z, so
the vertical (world up) acceleration is

    a_up = k T cos(tilt) / M - g            (M from the tank estimator)

which is linear in the single unknown ``k`` (newtons per unit of normalised
thrust): a scalar Kalman filter with ``H = T cos(tilt) / M`` and measurement
``a_up + g``. Unlike PX4's hover-thrust state, ``k`` does not change as the
tank drains, so the learned value stays right while the mass falls; the hover
thrust is derived, ``T_hover = M g / k``.

Thrust and acceleration are low-passed with the same first-order filter so the
lag of motors, attitude loop and velocity differencing does not bias ``k``
(PX4 does the same with its acceleration low-pass). Nothing is learned until the
filters have run for WARM_UP_TIME_CONSTANTS: their first sample is one raw velocity
difference, and after a take-over in the air the prior is wide, so one noisy sample
would move ``k`` (and the thrust we send) by a step.
"""

from __future__ import annotations

import math

from pydantic import Field

from offboard.configuration import StrictModel
from offboard.frames import GRAVITY_MPS2 as GRAVITY_MPS2

# the first filtered sample weighs exp(-3) = 5 % once learning starts
WARM_UP_TIME_CONSTANTS = 3.0


class HoverThrustConfig(StrictModel):
    # prior: the vehicle's nominal thrust at full normalised command, in newtons
    max_thrust_n: float = Field(gt=0.0)
    max_thrust_sigma_fraction: float = Field(0.15, gt=0.0)
    # random walk of k (battery sag), fraction of max thrust per sqrt(s)
    process_noise_fraction_per_sqrt_s: float = Field(0.002, ge=0.0)
    accel_noise_mps2: float = Field(1.0, gt=0.0)
    filter_time_constant_s: float = Field(0.2, gt=0.0)
    # learn only near steady flight: small acceleration, moderate thrust and tilt
    max_abs_accel_mps2: float = Field(3.0, gt=0.0)
    min_thrust_norm: float = Field(0.1, ge=0.0, lt=1.0)
    max_thrust_norm: float = Field(0.95, gt=0.0, le=1.0)
    max_tilt_rad: float = Field(0.6, gt=0.0, lt=1.5)
    # never move k further than this fraction from the prior
    max_deviation_fraction: float = Field(0.4, gt=0.0, lt=1.0)


class HoverThrustEstimator:
    """Scalar Kalman filter on ``k`` [N per unit normalised thrust]."""

    def __init__(self, cfg: HoverThrustConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        self._prior_n = cfg.max_thrust_n
        self._k_n = cfg.max_thrust_n
        self._var = (cfg.max_thrust_sigma_fraction * cfg.max_thrust_n) ** 2
        self._thrust_lp: float | None = None
        self._accel_lp = 0.0
        self._filtered_s = 0.0  # how long the low-pass filters have run
        self._updates = 0

    @property
    def thrust_scale_n(self) -> float:
        """Newtons per unit normalised thrust (the learned ``k``)."""
        return self._k_n

    @property
    def thrust_scale_sigma_n(self) -> float:
        return math.sqrt(self._var)

    @property
    def updates(self) -> int:
        return self._updates

    @property
    def prior_n(self) -> float:
        """The value ``k`` started from (the profile's sizing, or the autopilot's hover)."""
        return self._prior_n

    def start_from_hover(
        self, hover_thrust_norm: float, total_mass_kg: float, tilt_cos: float = 1.0
    ) -> bool:
        """Start ``k`` from the thrust the autopilot hovers the vehicle with.

        Taking over in the air, the autopilot's own hover (``MPC_THR_HOVER``, its
        hover-thrust estimate, ``MOT_THST_HOVER``, or the thrust it streams while
        holding) is a better prior than the profile's sizing: our first setpoint then
        asks for the thrust the vehicle is already flying. The learning bounds move
        with it. Returns False (and keeps the prior) for an implausible hover.
        """
        cfg = self.cfg
        values = (hover_thrust_norm, total_mass_kg, tilt_cos)
        if not all(math.isfinite(v) for v in values) or total_mass_kg <= 0.0:
            return False
        if not cfg.min_thrust_norm <= hover_thrust_norm <= cfg.max_thrust_norm:
            return False
        if tilt_cos < math.cos(cfg.max_tilt_rad):
            return False
        k_n = total_mass_kg * GRAVITY_MPS2 / (hover_thrust_norm * tilt_cos)
        self._prior_n = k_n
        self._k_n = k_n
        self._var = (cfg.max_thrust_sigma_fraction * k_n) ** 2
        self._thrust_lp = None
        self._accel_lp = 0.0
        self._filtered_s = 0.0
        return True

    def hover_thrust_norm(self, total_mass_kg: float) -> float:
        return total_mass_kg * GRAVITY_MPS2 / self._k_n

    def thrust_to_normalised(self, thrust_n: float) -> float:
        """The normalised thrust that produces ``thrust_n`` (not clamped here)."""
        return thrust_n / self._k_n

    def update(
        self,
        dt_s: float,
        thrust_norm: float,
        tilt_cos: float,
        accel_up_mps2: float,
        total_mass_kg: float,
        airborne: bool = True,
    ) -> bool:
        """One sample: the normalised thrust in effect and the measured vertical
        acceleration. Returns True if ``k`` was updated."""
        cfg = self.cfg
        values = (dt_s, thrust_norm, tilt_cos, accel_up_mps2, total_mass_kg)
        if not all(math.isfinite(v) for v in values) or dt_s <= 0.0 or total_mass_kg <= 0.0:
            return False
        alpha = 1.0 - math.exp(-dt_s / cfg.filter_time_constant_s)
        thrust_eff = thrust_norm * tilt_cos
        if self._thrust_lp is None:
            self._thrust_lp, self._accel_lp = thrust_eff, accel_up_mps2
        else:
            self._thrust_lp += alpha * (thrust_eff - self._thrust_lp)
            self._accel_lp += alpha * (accel_up_mps2 - self._accel_lp)
            self._filtered_s += dt_s
        self._var += (cfg.process_noise_fraction_per_sqrt_s * self._prior_n) ** 2 * dt_s
        steady = (
            airborne
            and self._filtered_s >= WARM_UP_TIME_CONSTANTS * cfg.filter_time_constant_s
            and abs(accel_up_mps2) <= cfg.max_abs_accel_mps2
            and cfg.min_thrust_norm <= thrust_norm <= cfg.max_thrust_norm
            and tilt_cos >= math.cos(cfg.max_tilt_rad)
        )
        if not steady:
            return False
        h = self._thrust_lp / total_mass_kg
        measurement = self._accel_lp + GRAVITY_MPS2
        # the noise of a low-passed sample is lower, but consecutive samples are
        # correlated; using the raw noise per sample keeps the filter honest
        r = cfg.accel_noise_mps2**2
        s = h * self._var * h + r
        gain = self._var * h / s
        self._k_n += gain * (measurement - h * self._k_n)
        self._var *= 1.0 - gain * h
        low = self._prior_n * (1.0 - cfg.max_deviation_fraction)
        high = self._prior_n * (1.0 + cfg.max_deviation_fraction)
        self._k_n = min(max(self._k_n, low), high)
        self._updates += 1
        return True
