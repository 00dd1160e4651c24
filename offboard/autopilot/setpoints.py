"""Our setpoints as MAVLink messages: the one place they leave the process.

The flight tick forms SET_ATTITUDE_TARGET's content in the wire's frames
(:mod:`offboard.wire`, pure, where the final guard checks it); this module packs
it. SET_POSITION_TARGET_LOCAL_NED (the autopilot's own position loop flies our
reference) wants NED vectors and a yaw from north, clockwise: converted here, on
the way out, as telemetry is in :mod:`offboard.autopilot.telemetry` on the way in.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from offboard.frames import enu_to_ned, wrap_pi
from offboard.mavlink import mavlink_dialect as mav
from offboard.wire import (
    BODY_PITCH_RATE_IGNORE,
    BODY_ROLL_RATE_IGNORE,
    BODY_YAW_RATE_IGNORE,
    AttitudeTarget,
)

# SET_POSITION_TARGET_LOCAL_NED: position + velocity + acceleration + yaw, no yaw rate
POSITION_TYPE_MASK = mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def attitude_target_message(
    target: AttitudeTarget, vehicle_time_s: float, target_system: int, target_component: int
) -> Any:
    """SET_ATTITUDE_TARGET for a target the flight tick formed and checked."""
    time_boot_ms = int(max(vehicle_time_s, 0.0) * 1000) & 0xFFFFFFFF
    mask = target.type_mask
    rates = [0.0, 0.0, 0.0]
    if target.body_rate_frd_radps is not None:
        ignore = (BODY_ROLL_RATE_IGNORE, BODY_PITCH_RATE_IGNORE, BODY_YAW_RATE_IGNORE)
        rates = [
            0.0 if mask & bit else float(v)
            for bit, v in zip(ignore, target.body_rate_frd_radps, strict=True)
        ]
    return mav.MAVLink_set_attitude_target_message(
        time_boot_ms,
        target_system,
        target_component,
        mask,
        [float(v) for v in target.q_frd_to_ned],
        *rates,
        float(target.thrust),
    )


def position_target_message(
    position_enu_m: np.ndarray,
    velocity_enu_mps: np.ndarray,
    acceleration_enu_mps2: np.ndarray,
    yaw_enu_rad: float,
    target_system: int,
    target_component: int,
    vehicle_time_s: float = 0.0,
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED for an ENU reference (``ValueError`` if not finite).

    ``time_boot_ms`` is the vehicle time of the state it was formed from, as in the
    attitude target: the autopilots stamp a setpoint on receipt and ignore it."""
    values = [
        *enu_to_ned(position_enu_m),
        *enu_to_ned(velocity_enu_mps),
        *enu_to_ned(acceleration_enu_mps2),
    ]
    yaw_ned = wrap_pi(math.pi / 2 - yaw_enu_rad)
    if not all(math.isfinite(x) for x in [*values, yaw_ned]):
        raise ValueError("non-finite position setpoint")
    return mav.MAVLink_set_position_target_local_ned_message(
        int(max(vehicle_time_s, 0.0) * 1000) & 0xFFFFFFFF if math.isfinite(vehicle_time_s) else 0,
        target_system,
        target_component,
        mav.MAV_FRAME_LOCAL_NED,
        POSITION_TYPE_MASK,
        *(float(v) for v in values),
        yaw_ned,
        0.0,
    )
