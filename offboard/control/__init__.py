"""Controllers as a pure library: AIPI-SMC, the PID and PID + DOB baselines, force -> thrust.

Everything here is plain numpy over world ENU / body FLU (see ``common`` for the state
layout); no I/O, no clocks. ``docs/control.md`` describes the control laws with the
paper's equation numbers and every departure from the printed text.
"""

from offboard.control.aipi_smc import AipiSmc, AipiSmcGains
from offboard.control.common import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    Controller,
    ControllerError,
    NonFiniteInputError,
    NonFiniteOutputError,
    state_vector,
)
from offboard.control.mapping import (
    AttitudeThrustSetpoint,
    TiltThrustLimits,
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    force_to_attitude_thrust,
)
from offboard.control.pid import PidController, PidGains
from offboard.control.pid_dob import PidDobController, PidDobGains

__all__ = [
    "GRAVITY_MPS2",
    "AipiSmc",
    "AipiSmcGains",
    "AttitudeThrustSetpoint",
    "Channels",
    "ControlInput",
    "Controller",
    "ControllerError",
    "NonFiniteInputError",
    "NonFiniteOutputError",
    "PidController",
    "PidDobController",
    "PidDobGains",
    "PidGains",
    "TiltThrustLimits",
    "body_rates_to_euler_rates",
    "euler_rates_to_body_rates",
    "force_to_attitude_thrust",
    "state_vector",
]
