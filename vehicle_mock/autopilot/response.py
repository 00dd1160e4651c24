"""The attitude response the mock adds to its PX4-style loops, so that they answer a
setpoint as the real firmware does on this airframe, pure.

The mock's attitude P and rate PID (``cascade.py``) act on the plant's state at once:
the setpoint is taken the tick it arrives, the state is the truth, the torque reaches
the rotors the same tick. On the firmware a setpoint passes the MAVLink thread and
the module scheduling first, the loops act on an estimate, and the allocation maps
the normalised torque to the rotors through the firmware's own geometry and thrust
model. Three settings stand for that chain (``AttitudeResponseSettings``, one per
personality in the mock profile):

* ``setpoint_delay_s``: how long an offboard attitude setpoint waits before the
  attitude loop takes it (a pure delay: ring buffer in rate-loop ticks);
* ``torque_lag_s``: a first-order lag on the rate loop's torque (what the estimate's
  filtering and the output stage add inside the loop: less damping, more overshoot);
* ``torque_authority``: the N m a normalised torque of 1 is worth, against the
  mock's geometric estimate (the rate loop's effective gain: the time constant);
* ``attitude_p_scale``: the attitude P the cascade flies, against the parameter's
  value (what the stack's own setpoint shaping and rate feed-forward add, which the
  PX4-style cascade does not model: speed and overshoot).

All at their neutral values the mock flies as before. The values fitted to the
firmware (``benchmarks/attitude_calibration.py``) are ``FIRMWARE_RESPONSE``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from vehicle_mock.profile import AttitudeResponseSettings, MockProfile


class AttitudeResponse:
    """The delay line for the attitude setpoint and the lag on the torque, per tick."""

    def __init__(self, settings: AttitudeResponseSettings, rate_dt_s: float) -> None:
        self.settings = settings
        self.rate_dt_s = rate_dt_s
        self.delay_ticks = round(settings.setpoint_delay_s / rate_dt_s)
        self._line: deque[tuple[np.ndarray, float, np.ndarray | None, float]] = deque()
        self._torque: np.ndarray | None = None

    @property
    def neutral(self) -> bool:
        s = self.settings
        return (
            self.delay_ticks == 0
            and s.torque_lag_s == 0.0
            and s.torque_authority == 1.0
            and s.attitude_p_scale == 1.0
        )

    def reset(self) -> None:
        self._line.clear()
        self._torque = None

    def setpoint(
        self, q_sp: np.ndarray, thrust_n: float, rate_sp: np.ndarray | None, yaw_rate_ff: float
    ) -> tuple[np.ndarray, float, np.ndarray | None, float]:
        """The setpoint the attitude loop takes this tick: the one of ``delay_ticks`` ago
        (the first one while the line fills)."""
        if self.delay_ticks == 0:
            return q_sp, thrust_n, rate_sp, yaw_rate_ff
        self._line.append((q_sp.copy(), thrust_n, None if rate_sp is None else rate_sp.copy(),
                           yaw_rate_ff))  # fmt: skip
        while len(self._line) > self.delay_ticks + 1:
            self._line.popleft()
        return self._line[0]

    def torque(self, torque_nm: np.ndarray) -> np.ndarray:
        """The torque that reaches the allocation: scaled, then lagged."""
        s = self.settings
        out = torque_nm * s.torque_authority if s.torque_authority != 1.0 else torque_nm
        if s.torque_lag_s <= 0.0:
            return out
        if self._torque is None:
            self._torque = np.array(out, dtype=float)
        else:
            alpha = self.rate_dt_s / (s.torque_lag_s + self.rate_dt_s)
            self._torque = self._torque + alpha * (out - self._torque)
        return self._torque.copy()


__all__ = [
    "FIRMWARE_ATTITUDE_PARAMS",
    "FIRMWARE_RESPONSE",
    "AttitudeResponse",
    "AttitudeResponseSettings",
    "calibrated_profile",
]

# Fitted to real PX4 v1.16 / ArduCopter 4.7 SITL flying the plant
# (benchmarks/attitude_calibration.py; docs/firmware.md, "Calibration").
FIRMWARE_RESPONSE: dict[str, AttitudeResponseSettings] = {
    # PX4 v1.16, pooled over full / half / empty tank, hover and 4 m/s, roll and pitch
    # (2026-12-25): 63 % time 0.169 s, delay 0.037 s, overshoot 3.1 %, -3 dB 1.60 Hz.
    # The stock mock (MC_ROLLRATE_P 0.15, MC_ROLL_P 6.5) was too fast (0.137 s,
    # 2.12 Hz); on the firmware's own parameters (0.10, 5.0) too slow and too
    # oscillatory (0.194 s, 8.9 %): the firmware's allocation makes more of a
    # normalised torque than the mock's geometric estimate (authority 1.5 restores the
    # rate loop's speed and damping), its attitude loop is a little stiffer than its
    # P alone (x 1.1), and its setpoint waits 10 ms longer than the mock's (MAVLink
    # thread, uORB, the 250 Hz loop) before the attitude loop takes it.
    "px4": AttitudeResponseSettings(
        setpoint_delay_s=0.010, torque_authority=1.5, attitude_p_scale=1.1
    ),
    # ArduCopter 4.7, pooled the same way: 0.171 s, 0.032 s, 12.2 %, 1.79 Hz. The mock
    # on the firmware's rate gains (ATC_RAT_* 0.10) was slow and well damped (0.208 s,
    # 7.2 %, 1.40 Hz): ArduCopter shapes the step and feeds the shaped rate forward
    # (ATC_RATE_FF_ENAB), which the P-only cascade cannot; an attitude P x 1.3 stands
    # for it (speed and overshoot together), the torque nearly as the mock estimates
    # it (x 1.05), 8 ms more setpoint delay.
    "ardupilot": AttitudeResponseSettings(
        setpoint_delay_s=0.008, torque_authority=1.05, attitude_p_scale=1.3
    ),
}

# The attitude-loop parameters the firmware flies this airframe with
# (configs/firmware/px4-sprayer-30kg.params, ardupilot-sprayer-30kg.parm; a test holds
# them equal): the mock's personalities default to the stacks' stock values.
FIRMWARE_ATTITUDE_PARAMS: dict[str, dict[str, float]] = {
    "px4": {
        "MC_ROLL_P": 5.0,
        "MC_PITCH_P": 5.0,
        "MC_ROLLRATE_P": 0.10,
        "MC_ROLLRATE_I": 0.10,
        "MC_ROLLRATE_D": 0.002,
        "MC_PITCHRATE_P": 0.10,
        "MC_PITCHRATE_I": 0.10,
        "MC_PITCHRATE_D": 0.002,
        "MC_YAWRATE_P": 0.25,
        "MC_YAWRATE_I": 0.05,
        "MPC_THR_HOVER": 0.36,
    },
    "ardupilot": {
        "ATC_RAT_RLL_P": 0.10,
        "ATC_RAT_RLL_I": 0.10,
        "ATC_RAT_RLL_D": 0.002,
        "ATC_RAT_PIT_P": 0.10,
        "ATC_RAT_PIT_I": 0.10,
        "ATC_RAT_PIT_D": 0.002,
        "ATC_RAT_YAW_P": 0.3,
        "ATC_RAT_YAW_I": 0.03,
        "MOT_THST_HOVER": 0.36,
    },
}


def calibrated_profile(base: MockProfile | None = None) -> MockProfile:
    """``base`` (default MockProfile()) with each personality flying the firmware's
    attitude parameters and the attitude response fitted to that firmware."""
    base = base or MockProfile()
    px4 = base.px4.model_copy(
        update={
            "params": {**base.px4.params, **FIRMWARE_ATTITUDE_PARAMS["px4"]},
            "attitude_response": FIRMWARE_RESPONSE["px4"],
        }
    )
    ardupilot = base.ardupilot.model_copy(
        update={
            "params": {**base.ardupilot.params, **FIRMWARE_ATTITUDE_PARAMS["ardupilot"]},
            "attitude_response": FIRMWARE_RESPONSE["ardupilot"],
        }
    )
    return base.model_copy(update={"px4": px4, "ardupilot": ardupilot})
