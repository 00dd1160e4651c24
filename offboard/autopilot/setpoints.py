"""Our setpoints as MAVLink messages: the one place they leave ENU / FLU.

The flight speaks of attitudes as ``q_body_to_enu`` (FLU body) and of positions
in ENU; SET_ATTITUDE_TARGET wants the FRD -> NED quaternion and
SET_POSITION_TARGET_LOCAL_NED wants NED vectors and a yaw from north,
clockwise. The conversion happens here, on the way out, as telemetry's does in
:mod:`offboard.autopilot.telemetry` on the way in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd, wrap_pi
from offboard.mavlink import mavlink_dialect as mav

# SET_ATTITUDE_TARGET type_mask: ignore the three body rates, use attitude + thrust
ATTITUDE_TYPE_MASK_IGNORE_RATES = (
    mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
# SET_POSITION_TARGET_LOCAL_NED: position + velocity + acceleration + yaw, no yaw rate
POSITION_TYPE_MASK = mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


@dataclass(frozen=True)
class AttitudeTarget:
    """One SET_ATTITUDE_TARGET's content, in the wire's frames."""

    q_frd_to_ned: np.ndarray
    thrust: float  # the stack's own thrust meaning (see AutopilotDriver.thrust_to_wire)
    body_rate_frd_radps: np.ndarray | None = None  # None: all three rates ignored
    # the rate ignore bits when rates are sent (the stack's choice, AutopilotDriver)
    rate_ignore_mask: int = 0

    @property
    def type_mask(self) -> int:
        if self.body_rate_frd_radps is None:
            return int(ATTITUDE_TYPE_MASK_IGNORE_RATES)
        return int(self.rate_ignore_mask & ATTITUDE_TYPE_MASK_IGNORE_RATES)

    def message(self, vehicle_time_s: float, target_system: int, target_component: int) -> Any:
        time_boot_ms = int(max(vehicle_time_s, 0.0) * 1000) & 0xFFFFFFFF
        mask = self.type_mask
        rates = [0.0, 0.0, 0.0]
        if self.body_rate_frd_radps is not None:
            ignore = (
                mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            )
            rates = [
                0.0 if mask & bit else float(v)
                for bit, v in zip(ignore, self.body_rate_frd_radps, strict=True)
            ]
        return mav.MAVLink_set_attitude_target_message(
            time_boot_ms,
            target_system,
            target_component,
            mask,
            [float(v) for v in self.q_frd_to_ned],
            *rates,
            float(self.thrust),
        )


def attitude_target(
    q_body_to_enu: np.ndarray,
    thrust: float,
    body_rate_flu_radps: np.ndarray | None = None,
    rate_ignore_mask: int = 0,
) -> AttitudeTarget:
    """The attitude target for an FLU -> ENU attitude, a wire thrust and, optionally,
    a body-rate feed-forward in FLU (sent in FRD; ``rate_ignore_mask`` marks the rates
    the stack should ignore, ``ValueError`` if a rate is not finite)."""
    rates = None
    if body_rate_flu_radps is not None:
        rates = flu_to_frd(np.asarray(body_rate_flu_radps, dtype=float))
        if rates.shape != (3,) or not np.all(np.isfinite(rates)):
            raise ValueError(f"non-finite body-rate setpoint {body_rate_flu_radps!r}")
    return AttitudeTarget(
        quat_enu_flu_to_ned_frd(q_body_to_enu), float(thrust), rates, rate_ignore_mask
    )


def position_target_message(
    position_enu_m: np.ndarray,
    velocity_enu_mps: np.ndarray,
    acceleration_enu_mps2: np.ndarray,
    yaw_enu_rad: float,
    target_system: int,
    target_component: int,
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED for an ENU reference (``ValueError`` if not finite)."""
    values = [
        *enu_to_ned(position_enu_m),
        *enu_to_ned(velocity_enu_mps),
        *enu_to_ned(acceleration_enu_mps2),
    ]
    yaw_ned = wrap_pi(math.pi / 2 - yaw_enu_rad)
    if not all(math.isfinite(x) for x in [*values, yaw_ned]):
        raise ValueError("non-finite position setpoint")
    return mav.MAVLink_set_position_target_local_ned_message(
        0,
        target_system,
        target_component,
        mav.MAV_FRAME_LOCAL_NED,
        POSITION_TYPE_MASK,
        *(float(v) for v in values),
        yaw_ned,
        0.0,
    )
