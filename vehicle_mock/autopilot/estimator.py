"""The autopilot's state estimate: the plant's truth plus white sensor noise."""

from __future__ import annotations

import numpy as np

from offboard.frames import euler_from_quat, quat_multiply, quat_normalize
from vehicle_mock.autopilot.types import Estimate
from vehicle_mock.plant import PlantState
from vehicle_mock.profile import SensorSettings


class NoisyEstimator:
    """One estimate per autopilot tick, with the profile's sensor noise."""

    def __init__(self, sensors: SensorSettings, rng: np.random.Generator) -> None:
        self.rng = rng
        self._noise_sigma = np.repeat(
            [
                sensors.position_noise_m,
                sensors.velocity_noise_mps,
                sensors.gyro_noise_radps,
                sensors.attitude_noise_rad,
            ],
            3,
        )

    def estimate(self, state: PlantState, t_s: float) -> Estimate:
        # one draw per tick (500 Hz): position, velocity, gyro, attitude noise in that order
        noise = self.rng.standard_normal(12) * self._noise_sigma
        position = state.position_enu_m + noise[0:3]
        velocity = state.velocity_enu_mps + noise[3:6]
        omega = state.omega_body_flu_radps + noise[6:9]
        q = state.q_body_to_enu
        if self._noise_sigma[9] > 0.0:
            small = noise[9:12] * 0.5
            q = quat_normalize(quat_multiply(q, np.array([1.0, *small])))
        roll, pitch, yaw = euler_from_quat(q)
        return Estimate(
            t_s=t_s,
            position_enu_m=position,
            velocity_enu_mps=velocity,
            acceleration_enu_mps2=state.acceleration_enu_mps2,
            q_body_to_enu=q,
            omega_body_flu_radps=omega,
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
        )
