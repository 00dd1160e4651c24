"""Autopilot personalities: what PX4 and ArduPilot do on top of the plant (pure)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from offboard.mavlink.modes import px4_custom_mode
from vehicle_mock.autopilot.ardupilot import ArduPilotAutopilot, ardupilot_param_specs
from vehicle_mock.autopilot.base import Autopilot
from vehicle_mock.autopilot.parameter_table import ParamEncoding, ParameterStore
from vehicle_mock.autopilot.px4 import Px4Autopilot, px4_param_specs
from vehicle_mock.autopilot.types import Behaviour, ModeKind, SetpointKind
from vehicle_mock.plant import QuadrotorPlant
from vehicle_mock.profile import MockProfile

AutopilotKind = Literal["px4", "ardupilot"]

__all__ = [
    "ArduPilotAutopilot",
    "Autopilot",
    "AutopilotKind",
    "Behaviour",
    "ModeKind",
    "Px4Autopilot",
    "SetpointKind",
    "build_autopilot",
    "px4_custom_mode",
]


def build_autopilot(
    kind: AutopilotKind,
    plant: QuadrotorPlant,
    profile: MockProfile,
    sysid: int = 1,
    params_path: str | Path | None = None,
    rng: np.random.Generator | None = None,
) -> Autopilot:
    """Parameters (defaults from the vehicle, profile overrides, saved file) + personality."""
    vehicle = plant.params
    mixer = plant.mixer.matrix
    thrust_max_n = float(np.sum(mixer[0]) * vehicle.rotors.max_speed_radps**2)
    hover_fraction = plant.state.total_mass_kg * vehicle.gravity_mps2 / thrust_max_n
    hover_fraction = min(max(hover_fraction, 0.13), 0.68)
    # a gravity-fed valve (no pump model) opens on any positive command
    pump_max = vehicle.discharge.pump_max_flow_lpm or 1.0
    tank_l = vehicle.tank.capacity_l
    battery = profile.battery
    if kind == "px4":
        specs = px4_param_specs(
            hover_fraction, tank_l, pump_max, battery.capacity_mah, battery.cells, sysid
        )
        params = ParameterStore(specs, ParamEncoding.BYTEWISE, params_path, profile.px4.params)
        return Px4Autopilot(plant, params, profile, rng)
    if kind == "ardupilot":
        specs = ardupilot_param_specs(
            hover_fraction,
            tank_l * 1000.0,
            pump_max,
            battery.capacity_mah,
            sysid,
            battery.cells,
            battery.cell_full_v,
            battery.cell_empty_v,
        )
        params = ParameterStore(specs, ParamEncoding.C_CAST, params_path, profile.ardupilot.params)
        return ArduPilotAutopilot(plant, params, profile, rng)
    raise ValueError(f"unknown autopilot {kind!r} (px4 or ardupilot)")
