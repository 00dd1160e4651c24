"""The plant as a firmware sees it: motor outputs in, physics out (pure, no I/O).

Both firmwares command each motor with a normalised output u in 0..1 (PX4's
HIL_ACTUATOR_CONTROLS motors, ArduPilot's PWM 1000..2000 us). The model here
is an ESC that makes thrust linear in u between the idle and full rotor
speed, which is what both firmwares assume with their default thrust curve
(PX4 ``THR_MDL_FAC`` 0, ArduPilot ``MOT_THST_EXPO`` 0 as set in
configs/firmware/). The firmwares and the plant share one motor order
(quad X: front-right, back-left, front-left, back-right; 1 and 2 counter-clockwise).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from vehicle_mock.plant import ExternalLoads, QuadrotorPlant, VehicleParams

from .field_events import FieldEventScript
from .sensors import Home, NoiseFigures, SensorSuite


def rotor_speed_from_output(
    output: np.ndarray, min_speed_radps: float, max_speed_radps: float
) -> np.ndarray:
    """Rotor speed for normalised motor outputs (0 = stopped, (0, 1] = idle to full),
    thrust linear in the output."""
    u = np.clip(np.nan_to_num(np.asarray(output, dtype=float), nan=0.0), 0.0, 1.0)
    w2 = min_speed_radps**2 + u * (max_speed_radps**2 - min_speed_radps**2)
    speeds: np.ndarray = np.sqrt(w2)
    speeds[u <= 0.0] = 0.0
    return speeds


class FirmwareAirframe:
    """The plant, its sensors, and the mapping of a firmware's outputs onto it."""

    def __init__(
        self,
        params: VehicleParams,
        physics_hz: float = 1000.0,
        seed: int = 0,
        home: Home | None = None,
        noise: NoiseFigures | None = None,
        fill: float | None = None,
        events: FieldEventScript | None = None,
    ) -> None:
        """``fill``: the initial liquid as a fraction of the tank (None: the vehicle
        file's); ``events``: the campaign's dump and gust step, keyed to the pump."""
        self.params = params
        self.plant = QuadrotorPlant(params, physics_hz=physics_hz, seed=seed)
        if fill is not None:
            if not 0.0 <= fill <= 1.0:
                raise ValueError(f"fill must be within 0..1, got {fill!r}")
            self.plant.set_liquid_mass_kg(fill * params.tank.capacity_kg)
        self.sensors = SensorSuite(home, noise, seed=seed + 1)
        self._rotor_cmd = np.zeros(4)
        self.pump_fraction = 0.0
        self.armed = False
        self.events = events
        self.event_log: list[tuple[float, str]] = []
        # after each step: (plant time, liquid volume L), e.g. the tank level sensor
        self.on_step: Callable[[float, float], None] | None = None

    @property
    def hover_output(self) -> float:
        """The motor output that hovers the vehicle at its current mass (for parameters)."""
        rotors = self.params.rotors
        w = self.plant.hover_rotor_speed_radps()
        return (w**2 - rotors.min_speed_radps**2) / (
            rotors.max_speed_radps**2 - rotors.min_speed_radps**2
        )

    def set_motor_outputs(self, outputs: np.ndarray) -> None:
        rotors = self.params.rotors
        self._rotor_cmd = rotor_speed_from_output(
            np.asarray(outputs[:4], dtype=float), rotors.min_speed_radps, rotors.max_speed_radps
        )

    def set_pump_fraction(self, fraction: float) -> None:
        """Pump command as a fraction of its full flow (the firmware's pump output)."""
        f = float(fraction)
        f = 0.0 if not math.isfinite(f) else min(max(f, 0.0), 1.0)
        if self.plant.state.liquid_volume_l <= 0.0:
            f = 0.0
        self.pump_fraction = f
        self.plant.set_pump_flow_cmd_lpm(f * self.params.discharge.pump_max_flow_lpm)

    def step(self, duration_s: float) -> None:
        loads = None
        if self.events is not None:
            t = self.plant.t_s
            dump, force = self.events.update(t, self.pump_fraction)
            if dump > 0.0:
                liquid = self.plant.state.liquid_mass_kg
                self.plant.set_liquid_mass_kg(max(liquid * (1.0 - dump), 0.0))
                self.event_log.append((t, f"dump {dump:.0%} of {liquid:.2f} kg"))
            if force is not None:
                if not self.event_log or self.event_log[-1][1] != "gust":
                    self.event_log.append((t, "gust"))
                loads = ExternalLoads(force_world_n=np.array(force))
        self.plant.step(duration_s, self._rotor_cmd, loads)
        if self.on_step is not None:
            state = self.plant.state
            self.on_step(float(state.t_s), float(state.liquid_volume_l))

    TRUTH_COLUMNS = (
        "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
        "qw", "qx", "qy", "qz", "p_radps", "q_radps", "r_radps",
        "u1", "u2", "u3", "u4", "pump", "liquid_l", "armed",
    )  # fmt: skip

    def truth_row(self) -> list[float]:
        """One row of ground truth (``TRUTH_COLUMNS``, ENU / FLU)."""
        state = self.plant.state
        return [
            float(state.t_s),
            *state.position_enu_m.tolist(),
            *state.velocity_enu_mps.tolist(),
            *state.q_body_to_enu.tolist(),
            *state.omega_body_flu_radps.tolist(),
            *self._rotor_cmd.tolist(),
            self.pump_fraction,
            float(state.liquid_volume_l),
            1.0 if self.armed else 0.0,
        ]
