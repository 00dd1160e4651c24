"""The paper's numerical study (section 5) as scripted loads and mass steps.

Slosh loads in the body frame (section 5.1):
``F_sx = -0.128 sin(0.4 t)``, ``F_sy = -0.024 sin(0.2 t)`` [N],
``tau_sx = -0.046 sin(0.4 t)``, ``tau_sy = 0.08 sin(0.2 t)`` [Nm].
External disturbances: ``d_r = [8.606, 2.662, 0.096] N``,
``tau_0 = [-0.064, 1.398, 0.343] Nm`` with the printed schedule:
``d_x = d_r,x`` (t < 15 s) then 1 N; ``d_y = 0`` (t < 5 s), ``d_r,y`` (5-15 s),
then ``1 + 0.3 exp(-2 t)`` N; pitch gets ``tau_0,y`` and yaw ``tau_0,z`` for
t < 15 s, then a 1 Nm bias (or ``1 + 0.3 exp(-2 t)`` Nm). The z channel gets no
scripted disturbance ("sloshing in the z-direction was set to zero"; ``d_r,z``
can be switched on). Liquid mass: 5 kg -> 3 kg (t = 10 s) -> 1 kg (t = 25 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.frames import quat_from_euler

from .plant import ExternalLoads, PlantResetArguments

# section 5.1 initial state, in the order of xi: [x, vx, y, vy, z, vz] and
# [phi, phi_dot, theta, theta_dot, psi, psi_dot]
PAPER_INITIAL_TRANSLATION = (0.2, -0.2, 2.0, 2.0, 0.2, 0.0)
PAPER_INITIAL_ROTATION = (-0.1, 0.0, 0.3, 0.2, 0.1, 0.2)


def body_rates_from_euler_rates(
    roll: float, pitch: float, roll_rate: float, pitch_rate: float, yaw_rate: float
) -> np.ndarray:
    """ZYX Euler-angle rates -> body rates (FLU): w = [phi' - psi' s(theta), ...]."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return np.array(
        [
            roll_rate - yaw_rate * sp,
            pitch_rate * cr + yaw_rate * sr * cp,
            -pitch_rate * sr + yaw_rate * cr * cp,
        ]
    )


def paper_initial_state() -> PlantResetArguments:
    """Keyword arguments for ``QuadrotorPlant.reset`` giving the paper's initial state."""
    x, vx, y, vy, z, vz = PAPER_INITIAL_TRANSLATION
    roll, roll_rate, pitch, pitch_rate, yaw, yaw_rate = PAPER_INITIAL_ROTATION
    return {
        "position_enu_m": (x, y, z),
        "velocity_enu_mps": (vx, vy, vz),
        "q_body_to_enu": quat_from_euler(roll, pitch, yaw),
        "omega_body_flu_radps": body_rates_from_euler_rates(
            roll, pitch, roll_rate, pitch_rate, yaw_rate
        ),
        "liquid_mass_kg": 5.0,
    }


@dataclass(frozen=True)
class PaperScenarioLoads:
    slosh_force_amplitude_n: tuple[float, float] = (-0.128, -0.024)
    slosh_force_frequency_radps: tuple[float, float] = (0.4, 0.2)
    slosh_torque_amplitude_nm: tuple[float, float] = (-0.046, 0.08)
    slosh_torque_frequency_radps: tuple[float, float] = (0.4, 0.2)
    d_r_n: tuple[float, float, float] = (8.606, 2.662, 0.096)
    tau_0_nm: tuple[float, float, float] = (-0.064, 1.398, 0.343)
    switch_on_y_s: float = 5.0
    switch_to_bias_s: float = 15.0
    late_bias_n: float = 1.0
    late_bias_nm: float = 1.0
    late_bias_decay_amplitude: float = 0.3
    late_bias_decay_rate_per_s: float = 2.0
    # the paper's exp(-2 t) uses absolute time (it has vanished by 15 s); True measures
    # the decay from the switching instant instead
    decay_from_switch: bool = False
    # the printed torque schedule decays on the yaw bias too when True
    yaw_bias_decays: bool = False
    include_vertical_disturbance: bool = False
    mass_steps_kg: tuple[tuple[float, float], ...] = ((0.0, 5.0), (10.0, 3.0), (25.0, 1.0))
    include_slosh_loads: bool = True
    include_external_loads: bool = True

    def _decaying_bias(self, t_s: float, bias: float) -> float:
        t = t_s - self.switch_to_bias_s if self.decay_from_switch else t_s
        return bias + self.late_bias_decay_amplitude * math.exp(
            -self.late_bias_decay_rate_per_s * t
        )

    def slosh_force_body_n(self, t_s: float) -> np.ndarray:
        (ax, ay), (wx, wy) = self.slosh_force_amplitude_n, self.slosh_force_frequency_radps
        return np.array([ax * math.sin(wx * t_s), ay * math.sin(wy * t_s), 0.0])

    def slosh_torque_body_nm(self, t_s: float) -> np.ndarray:
        (ax, ay), (wx, wy) = self.slosh_torque_amplitude_nm, self.slosh_torque_frequency_radps
        return np.array([ax * math.sin(wx * t_s), ay * math.sin(wy * t_s), 0.0])

    def external_force_world_n(self, t_s: float) -> np.ndarray:
        d_r = self.d_r_n
        if t_s < self.switch_to_bias_s:
            d_x = d_r[0]
            d_y = d_r[1] if t_s >= self.switch_on_y_s else 0.0
        else:
            d_x = self.late_bias_n
            d_y = self._decaying_bias(t_s, self.late_bias_n)
        d_z = d_r[2] if self.include_vertical_disturbance else 0.0
        return np.array([d_x, d_y, d_z])

    def external_torque_body_nm(self, t_s: float) -> np.ndarray:
        if t_s < self.switch_to_bias_s:
            return np.array([0.0, self.tau_0_nm[1], self.tau_0_nm[2]])
        pitch = self._decaying_bias(t_s, self.late_bias_nm)
        yaw = (
            self._decaying_bias(t_s, self.late_bias_nm)
            if self.yaw_bias_decays
            else self.late_bias_nm
        )
        return np.array([0.0, pitch, yaw])

    def at(self, t_s: float) -> ExternalLoads:
        force_world = np.zeros(3)
        force_body = np.zeros(3)
        torque_body = np.zeros(3)
        if self.include_slosh_loads:
            force_body += self.slosh_force_body_n(t_s)
            torque_body += self.slosh_torque_body_nm(t_s)
        if self.include_external_loads:
            force_world += self.external_force_world_n(t_s)
            torque_body += self.external_torque_body_nm(t_s)
        return ExternalLoads(
            force_world_n=force_world, torque_body_nm=torque_body, force_body_n=force_body
        )

    def liquid_mass_kg(self, t_s: float) -> float:
        mass = self.mass_steps_kg[0][1]
        for start_s, kg in self.mass_steps_kg:
            if t_s >= start_s:
                mass = kg
        return mass
