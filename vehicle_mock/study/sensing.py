"""What the controller is told about the liquid mass: a tank-level sensor model fused
with the pump command by offboard's :class:`TankMassEstimator` (never plant truth).

The sensor reads the true liquid volume at ``rate_hz`` with Gaussian noise and a
quantisation step (a capacitive / pressure level probe through an ADC). The
estimator is the one the offboard process flies with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from offboard.app.tick import TankLevel
from offboard.configuration import StrictModel
from offboard.estimation import (
    MassEstimate,
    TankEstimatorConfig,
    TankFault,
    TankLevelSource,
    TankMassEstimator,
)


class TankLevelSensorModel(StrictModel):
    rate_hz: float = Field(default=5.0, gt=0.0, le=1000.0)
    noise_std_l: float = Field(default=0.15, ge=0.0)
    quantisation_l: float = Field(default=0.1, ge=0.0)


@dataclass
class MassSensing:
    """Level sensor + estimator, advanced once per control period."""

    sensor: TankLevelSensorModel
    estimator: TankMassEstimator
    rng: np.random.Generator
    _next_reading_s: float = 0.0

    @classmethod
    def build(
        cls, sensor: TankLevelSensorModel, estimator_cfg: TankEstimatorConfig, seed: int
    ) -> MassSensing:
        return cls(sensor, TankMassEstimator(estimator_cfg), np.random.default_rng(seed))

    def reading_l(self, true_volume_l: float) -> float:
        value = true_volume_l + self.sensor.noise_std_l * float(self.rng.standard_normal())
        step = self.sensor.quantisation_l
        return round(value / step) * step if step > 0 else value

    def step(
        self, t_s: float, dt_s: float, pump_flow_cmd_lpm: float, true_volume_l: float
    ) -> MassEstimate:
        self.estimator.predict(dt_s, pump_flow_cmd_lpm)
        if t_s + 1e-9 >= self._next_reading_s:
            self.estimator.update_level(
                t_s, self.reading_l(true_volume_l), TankLevelSource.FUEL_STATUS
            )
            self._next_reading_s += 1.0 / self.sensor.rate_hz
        return self.estimator.estimate


class LevelSensor:
    """The tank-level probe: a noisy, quantised reading of the true volume at its rate,
    as it reaches the flight tick (fused there by the tick's TankMassEstimator)."""

    def __init__(self, model: TankLevelSensorModel, seed: int) -> None:
        self.model = model
        self.rng = np.random.default_rng(seed)
        self._next_reading_s = 0.0

    def read(self, t_s: float, true_volume_l: float) -> tuple[TankLevel, ...]:
        """The readings due by ``t_s`` (none, or one)."""
        if t_s + 1e-9 < self._next_reading_s:
            return ()
        self._next_reading_s += 1.0 / self.model.rate_hz
        value = true_volume_l + self.model.noise_std_l * float(self.rng.standard_normal())
        step = self.model.quantisation_l
        reading = round(value / step) * step if step > 0 else value
        return (TankLevel(t_s, reading, TankLevelSource.FUEL_STATUS),)


class BiasedMassEstimator(TankMassEstimator):
    """A mass estimate that is off by a factor (the campaign's mass-estimate bias):
    the controller is told ``scale`` times the total mass; the tank state is not."""

    def __init__(self, cfg: TankEstimatorConfig, scale: float) -> None:
        super().__init__(cfg)
        self.scale = scale

    @property
    def estimate(self) -> MassEstimate:
        estimate = super().estimate
        # replace(estimate, total_mass_kg=...) without its per-field loop (a plain frozen
        # dataclass: no __post_init__, no init-only fields), once per tick
        biased = object.__new__(MassEstimate)
        biased.__dict__.update(estimate.__dict__)
        biased.__dict__["total_mass_kg"] = estimate.total_mass_kg * self.scale
        return biased


def truth_estimate(
    liquid_mass_kg: float,
    liquid_mass_rate_kgps: float,
    total_mass_kg: float,
    density_kg_per_l: float,
) -> MassEstimate:
    """The plant's truth dressed as a MassEstimate (for the reference controller only)."""
    return MassEstimate(
        liquid_mass_kg=liquid_mass_kg,
        liquid_mass_rate_kgps=liquid_mass_rate_kgps,
        total_mass_kg=total_mass_kg,
        healthy=True,
        fault=TankFault.NONE,
        liquid_volume_l=liquid_mass_kg / density_kg_per_l,
        liquid_volume_sigma_l=0.0,
        pump_flow_lpm=-liquid_mass_rate_kgps / density_kg_per_l * 60.0,
        flow_scale=0.0,
        readings_accepted=0,
        readings_rejected=0,
    )
