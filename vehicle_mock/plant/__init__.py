"""The sprayer plant: 6-DOF quadrotor with a sloshing, draining tank (pure, no I/O).

>>> params = load_vehicle("configs/vehicles/sprayer-30kg.toml")
>>> plant = QuadrotorPlant(params, physics_hz=1000, seed=0)
>>> plant.step(0.01, plant.allocate(thrust_n, torque_body_nm))

Model, frames and sources: docs/model.md.
"""

from .plant import (
    DisturbanceTruth,
    ExternalLoads,
    Mixer,
    PlantResetArguments,
    PlantState,
    QuadrotorPlant,
    SloshMode,
    allocate,
    mixer_matrix,
    rotor_positions_body_m,
    slosh_mode,
)
from .scenario import PaperScenarioLoads, body_rates_from_euler_rates, paper_initial_state
from .vehicle_config import (
    DischargeModel,
    RotorLayout,
    TankShape,
    VehicleParams,
    load_vehicle,
)

__all__ = [
    "DischargeModel",
    "DisturbanceTruth",
    "ExternalLoads",
    "Mixer",
    "PaperScenarioLoads",
    "PlantResetArguments",
    "PlantState",
    "QuadrotorPlant",
    "RotorLayout",
    "SloshMode",
    "TankShape",
    "VehicleParams",
    "allocate",
    "body_rates_from_euler_rates",
    "load_vehicle",
    "mixer_matrix",
    "paper_initial_state",
    "rotor_positions_body_m",
    "slosh_mode",
]
