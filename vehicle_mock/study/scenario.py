"""Scenario objects: everything a closed-loop run needs except the controller.

A :class:`Scenario` bundles the vehicle, the reference, the disturbances (scripted
loads, scripted liquid mass, the pump schedule, the plant's own wind and slosh),
the initial state, the mass-measurement model and the timing. Write a new scenario
by building one (see :func:`study.scenarios.paper_scenario` for an example) and
hand it to :func:`study.runner.run_study`; nothing in the library needs to change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.estimation import TankEstimatorConfig
from offboard.missions import Reference
from vehicle_mock.study.sensing import TankLevelSensorModel

if TYPE_CHECKING:
    from vehicle_mock.plant import ExternalLoads, PlantState, VehicleParams

# (t_s, plant state) -> scripted external loads held over the next control period (or none)
LoadSource = Callable[[float, "PlantState"], "ExternalLoads | None"]
# t_s -> scripted liquid mass in kg (the plant is set to it whenever it changes)
LiquidMassSchedule = Callable[[float], float]
# (t_s, plant state) -> dict of named truth signals the plant itself cannot attribute
# (e.g. the scripted slosh part of the paper's loads), merged into the trace's truth
TruthSource = Callable[[float, "PlantState"], dict[str, np.ndarray]]


@dataclass(frozen=True)
class InitialState:
    """Initial state in the controllers' layout (paper section 5.1 gives xi_r, xi_w)."""

    position_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw (ZYX)
    euler_rate_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    liquid_mass_kg: float | None = None  # None: the vehicle file's initial fill
    rotors_at_hover: bool = True  # start in flight (False: rotors at minimum speed)

    @classmethod
    def from_xi(cls, xi: np.ndarray, liquid_mass_kg: float | None = None) -> InitialState:
        xi = np.asarray(xi, dtype=float)
        return cls(
            tuple(xi[0:6:2]),
            tuple(xi[1:6:2]),
            tuple(xi[6:12:2]),
            tuple(xi[7:12:2]),
            liquid_mass_kg,
        )  # fmt: skip


@dataclass
class Scenario:
    """A closed-loop experiment without its controller.

    ``pump_flow_lpm`` is the
    pump command while the reference says ``pump_on``. ``mass_event_times_s`` are the
    instants after which the report gives the peak tracking error (mass steps, pump
    switching). ``tank_estimator`` configures offboard's TankMassEstimator that turns
    the level readings into the mass the controllers use.
    """

    name: str
    description: str
    vehicle: VehicleParams
    reference: Reference
    duration_s: float
    initial_state: InitialState = field(default_factory=InitialState)
    loads: LoadSource | None = None
    liquid_mass_schedule: LiquidMassSchedule | None = None
    extra_truth: TruthSource | None = None
    pump_flow_lpm: float = 0.0
    level_sensor: TankLevelSensorModel = field(default_factory=TankLevelSensorModel)
    tank_estimator: TankEstimatorConfig | None = None
    mass_event_times_s: tuple[float, ...] = ()
    event_window_s: float = 3.0
    control_hz: float = 200.0
    physics_hz: int = 1000
    seed: int = 0
    tilt_max_rad: float = math.radians(40.0)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be positive, got {self.duration_s!r}")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be an integer multiple of "
                f"control_hz ({self.control_hz})"
            )

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    def with_duration(self, duration_s: float) -> Scenario:
        from dataclasses import replace

        return replace(self, duration_s=float(duration_s))
