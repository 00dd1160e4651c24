"""Quantities the controllers need that follow from the vehicle file (not from truth)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from offboard.control import TiltThrustLimits
from offboard.estimation import TankEstimatorConfig
from vehicle_mock.study.sensing import TankLevelSensorModel

if TYPE_CHECKING:
    from vehicle_mock.plant import VehicleParams


def rotor_thrust_range_n(params: VehicleParams) -> tuple[float, float]:
    """Collective thrust at all rotors' minimum and maximum speed."""
    rotors = params.rotors
    k_f = rotors.thrust_coefficient_n_per_radps2
    return 4 * k_f * rotors.min_speed_radps**2, 4 * k_f * rotors.max_speed_radps**2


def tilt_thrust_limits(params: VehicleParams, tilt_max_rad: float) -> TiltThrustLimits:
    thrust_min, thrust_max = rotor_thrust_range_n(params)
    # keep 10 % of the thrust range for attitude control (as PX4's MPC_THR_MAX < 1)
    return TiltThrustLimits(
        tilt_max_rad=tilt_max_rad,
        thrust_min_n=thrust_min + 0.05 * (thrust_max - thrust_min),
        thrust_max_n=thrust_max - 0.05 * (thrust_max - thrust_min),
    )


def max_torque_nm(params: VehicleParams) -> np.ndarray:
    """Body torque per axis with half the rotor thrust range used differentially
    (what PX4's normalised torque of 1 roughly means for this airframe)."""
    rotors = params.rotors
    k_f = rotors.thrust_coefficient_n_per_radps2
    k_m = rotors.drag_torque_coefficient_nm_per_radps2
    span = rotors.max_speed_radps**2 - rotors.min_speed_radps**2
    lever = (
        rotors.arm_length_m / math.sqrt(2) if rotors.layout.value == "x" else rotors.arm_length_m
    )
    roll_pitch = 2 * lever * k_f * span / 2
    yaw = 2 * k_m * span / 2 if k_m > 0 else roll_pitch * 0.1
    return np.array([roll_pitch, roll_pitch, yaw])


def tank_estimator_config(
    params: VehicleParams,
    sensor: TankLevelSensorModel,
    initial_liquid_kg: float | None = None,
    **overrides: float,
) -> TankEstimatorConfig:
    tank = params.tank
    density_kg_per_l = tank.liquid_density_kgpm3 / 1000.0
    liquid_kg = tank.initial_liquid_kg if initial_liquid_kg is None else initial_liquid_kg
    pump_max = params.discharge.pump_max_flow_lpm
    values = {
        "capacity_l": tank.capacity_l,
        "density_kg_per_l": density_kg_per_l,
        "dry_mass_kg": params.airframe.mass_kg,
        "initial_volume_l": liquid_kg / density_kg_per_l,
        "pump_time_constant_s": params.discharge.pump_time_constant_s,
        "pump_max_flow_lpm": pump_max if pump_max > 0 else 10.0,
        "level_noise_l": max(
            math.hypot(sensor.noise_std_l, sensor.quantisation_l / math.sqrt(12)), 1e-3
        ),
    }
    values.update(overrides)
    return TankEstimatorConfig.model_validate(values)


class InertiaModel:
    """Diagonal inertia at an *estimated* liquid mass, from the vehicle file alone.

    Model knowledge a designer has (CAD: airframe plus liquid at a given fill), not the
    plant's live truth: a resting copy of the plant is set to the estimated liquid mass
    and its inertia read. Cached on a ``resolution_kg`` grid.
    """

    def __init__(self, params: VehicleParams, resolution_kg: float = 0.1) -> None:
        from vehicle_mock.plant import QuadrotorPlant

        self._plant = QuadrotorPlant(params, physics_hz=1000)
        self._capacity_kg = params.tank.capacity_kg
        self._resolution_kg = resolution_kg
        self._cache: dict[int, np.ndarray] = {}

    def diag(self, liquid_mass_kg: float) -> np.ndarray:
        mass = min(max(float(liquid_mass_kg), 0.0), self._capacity_kg)
        key = round(mass / self._resolution_kg)
        cached = self._cache.get(key)
        if cached is None:
            self._plant.set_liquid_mass_kg(min(key * self._resolution_kg, self._capacity_kg))
            cached = np.diag(self._plant.state.inertia_body_kgm2).copy()
            self._cache[key] = cached
        return cached
