"""Validated vehicle parameters (TOML -> pydantic), see docs/model.md.

Every field carries its unit in its name. Files live in ``configs/vehicles/``;
:func:`load_vehicle` accepts ``configs/vehicles/sprayer-30kg.toml``,
``sprayer-30kg`` or ``sprayer-30kg.toml``.
"""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator, model_validator

from offboard.configuration import (
    ConfigError,
    StrictModel,
    load_config,
    resolve_config_path,
)

VEHICLE_CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "vehicles"


class RotorLayout(StrEnum):
    """Rotor order follows PX4's quad geometries (motor 1..4)."""

    # X: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right
    X = "x"
    # +: 1 right, 2 left, 3 front, 4 rear
    PLUS = "plus"


class TankShape(StrEnum):
    RECTANGULAR = "rectangular"
    # upright circular cylinder, axis along body z
    CYLINDRICAL = "cylindrical"


class DischargeModel(StrEnum):
    # commanded flow through a first-order pump, runs dry at empty
    PUMP = "pump"
    # gravity-fed orifice: Q = C_d A sqrt(2 g h) while the valve is open
    TORRICELLI = "torricelli"
    # the paper's eq. 9: mdot = -k_c rho S_n h while the valve is open
    PAPER_EQ9 = "paper_eq9"


class AirframeParams(StrictModel):
    """The dry vehicle (everything but the liquid); its CoM is the body origin."""

    mass_kg: float = Field(gt=0)
    # diagonal [Ixx, Iyy, Izz] or a full symmetric 3x3, about the dry CoM, FLU axes
    inertia_kgm2: list[float] | list[list[float]]
    # quadratic body drag per body axis: F_i = -c_i |v_i| v_i (v relative to the air)
    drag_coefficients_body_n_per_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # resting contact with flat ground at z = 0 (ENU up)
    ground_contact: bool = True

    @field_validator("inertia_kgm2")
    @classmethod
    def _inertia_positive_definite(
        cls, value: list[float] | list[list[float]]
    ) -> list[float] | list[list[float]]:
        matrix = inertia_matrix(value)
        if not np.allclose(matrix, matrix.T, atol=1e-12):
            raise ValueError("inertia_kgm2 must be symmetric")
        if np.min(np.linalg.eigvalsh(matrix)) <= 0:
            raise ValueError("inertia_kgm2 must be positive definite (all moments > 0)")
        return value

    @field_validator("drag_coefficients_body_n_per_mps2")
    @classmethod
    def _drag_non_negative(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(c < 0 or not math.isfinite(c) for c in value):
            raise ValueError("drag coefficients must be finite and >= 0")
        return value


class RotorParams(StrictModel):
    layout: RotorLayout = RotorLayout.X
    # distance from the body origin to each rotor axis
    arm_length_m: float = Field(gt=0)
    # +1 = counter-clockwise seen from above (about +z body), -1 = clockwise
    spin_directions: tuple[int, int, int, int] = (1, 1, -1, -1)
    # thrust = k_f w^2 [N/(rad/s)^2]; drag torque = k_m w^2 [Nm/(rad/s)^2]
    thrust_coefficient_n_per_radps2: float = Field(gt=0)
    drag_torque_coefficient_nm_per_radps2: float = Field(ge=0)
    motor_time_constant_s: float = Field(gt=0)
    # one rotor's (propeller + motor bell) inertia about its axis; gyroscopic and
    # spin-up reaction torques on the body
    rotor_inertia_kgm2: float = Field(default=0.0, ge=0)
    min_speed_radps: float = Field(ge=0)
    max_speed_radps: float = Field(gt=0)

    @field_validator("spin_directions")
    @classmethod
    def _unit_spins(cls, value: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        if any(s not in (1, -1) for s in value):
            raise ValueError("spin_directions must be +1 (CCW) or -1 (CW)")
        return value

    @model_validator(mode="after")
    def _speed_range(self) -> RotorParams:
        if self.max_speed_radps <= self.min_speed_radps:
            raise ValueError(
                f"max_speed_radps ({self.max_speed_radps}) must exceed "
                f"min_speed_radps ({self.min_speed_radps})"
            )
        return self


class TankParams(StrictModel):
    shape: TankShape = TankShape.RECTANGULAR
    # rectangular: length along body x, width along body y
    length_m: float | None = Field(default=None, gt=0)
    width_m: float | None = Field(default=None, gt=0)
    # cylindrical
    radius_m: float | None = Field(default=None, gt=0)
    height_m: float = Field(gt=0)
    # geometric centre of the tank in the body frame (FLU, from the dry CoM)
    position_body_m: tuple[float, float, float] = (0.0, 0.0, -0.2)
    liquid_density_kgpm3: float = Field(gt=0)
    capacity_l: float = Field(gt=0)
    initial_liquid_l: float = Field(ge=0)
    # first-mode slosh damping ratio (water unbaffled ~0.001-0.005, baffled 0.01-0.05)
    slosh_damping_ratio: float = Field(ge=0, lt=1)
    # False freezes the liquid (it still drains and shifts the CoM): for replaying the
    # paper's experiment with its scripted slosh loads alone
    slosh_enabled: bool = True

    @model_validator(mode="after")
    def _geometry_and_fill(self) -> TankParams:
        if self.shape is TankShape.RECTANGULAR:
            if self.length_m is None or self.width_m is None:
                raise ValueError("a rectangular tank needs length_m and width_m")
            if self.radius_m is not None:
                raise ValueError("radius_m is only for a cylindrical tank")
        else:
            if self.radius_m is None:
                raise ValueError("a cylindrical tank needs radius_m")
            if self.length_m is not None or self.width_m is not None:
                raise ValueError("length_m/width_m are only for a rectangular tank")
        volume_l = self.volume_m3 * 1000.0
        if self.capacity_l > volume_l * (1 + 1e-9):
            raise ValueError(
                f"capacity_l = {self.capacity_l} L exceeds the tank volume {volume_l:.3f} L"
            )
        if self.initial_liquid_l > self.capacity_l * (1 + 1e-9):
            raise ValueError(
                f"initial_liquid_l = {self.initial_liquid_l} L overfills the tank "
                f"(capacity_l = {self.capacity_l} L)"
            )
        return self

    @property
    def floor_area_m2(self) -> float:
        # the validator guarantees the shape's dimensions
        if self.shape is TankShape.RECTANGULAR:
            assert self.length_m is not None and self.width_m is not None
            return self.length_m * self.width_m
        assert self.radius_m is not None
        return math.pi * self.radius_m**2

    @property
    def volume_m3(self) -> float:
        return self.floor_area_m2 * self.height_m

    @property
    def capacity_kg(self) -> float:
        return self.capacity_l * 1e-3 * self.liquid_density_kgpm3

    @property
    def initial_liquid_kg(self) -> float:
        return self.initial_liquid_l * 1e-3 * self.liquid_density_kgpm3


class DischargeParams(StrictModel):
    model: DischargeModel = DischargeModel.PUMP
    pump_max_flow_lpm: float = Field(default=0.0, ge=0)
    pump_time_constant_s: float = Field(default=0.5, gt=0)
    # total effective nozzle (orifice) area; the jet leaves at Q / area along -z body
    nozzle_area_m2: float = Field(default=0.0, ge=0)
    # Torricelli discharge coefficient C_d (dimensionless)
    discharge_coefficient: float = Field(default=0.6, gt=0, le=1)
    # eq. 9's k_c [1/s] (the paper prints 0.08 with S_n = 1e-6 m^2)
    paper_kc_per_s: float = Field(default=0.08, ge=0)
    # where the jet leaves, body frame; default: centre of the tank floor
    nozzle_position_body_m: tuple[float, float, float] | None = None
    # jet reaction force (mdot * exit velocity, upward in body)
    jet_reaction: bool = True

    @model_validator(mode="after")
    def _nozzle_for_flow(self) -> DischargeParams:
        can_flow = self.model is not DischargeModel.PUMP or self.pump_max_flow_lpm > 0
        if can_flow and self.nozzle_area_m2 <= 0:
            raise ValueError(
                "nozzle_area_m2 must be > 0 when flow can be commanded "
                f"(model = {self.model.value}, pump_max_flow_lpm = {self.pump_max_flow_lpm})"
            )
        return self


class WindParams(StrictModel):
    steady_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Dryden-like first-order (Gauss-Markov) gust per ENU axis: std dev and correlation time
    gust_std_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_time_constant_s: float = Field(default=2.0, gt=0)

    @field_validator("gust_std_enu_mps")
    @classmethod
    def _std_non_negative(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(s < 0 for s in value):
            raise ValueError("gust_std_enu_mps must be >= 0")
        return value


class VehicleParams(StrictModel):
    name: str = "vehicle"
    gravity_mps2: float = Field(default=9.80665, ge=0)
    # the paper's eq. 3 / eq. 11 mass-rate terms (-mdot v, -mdot (r'r E - r r') w - Idot w).
    # They describe liquid leaving with zero absolute velocity; a nozzle jet does not.
    paper_mass_rate_terms: bool = False
    airframe: AirframeParams
    rotors: RotorParams
    tank: TankParams
    discharge: DischargeParams = DischargeParams()
    wind: WindParams = WindParams()

    @property
    def initial_mass_kg(self) -> float:
        return self.airframe.mass_kg + self.tank.initial_liquid_kg


def inertia_matrix(value: list[float] | list[list[float]] | np.ndarray) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape == (3,):
        return np.diag(array)
    if array.shape == (3, 3):
        return array
    raise ValueError(f"inertia must be [Ixx, Iyy, Izz] or 3x3, got shape {array.shape}")


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle TOML; raises ConfigError naming file and field."""
    resolved = resolve_config_path(path, VEHICLE_CONFIG_DIR)
    return load_config(VehicleParams, resolved)


__all__ = [
    "AirframeParams",
    "ConfigError",
    "DischargeModel",
    "DischargeParams",
    "RotorLayout",
    "RotorParams",
    "TankParams",
    "TankShape",
    "VehicleParams",
    "WindParams",
    "inertia_matrix",
    "load_vehicle",
]
