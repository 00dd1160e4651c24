"""External setpoints in: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED
(NED/FRD -> ENU/FLU here), handed to the personality, which accepts or rejects them."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.frames import frd_to_flu, ned_to_enu, quat_ned_frd_to_enu_flu, wrap_pi
from offboard.mavlink import mavlink_dialect as mavlink

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle
    from vehicle_mock.services.link import Link

MSG = mavlink
ROLL_RATE_IGNORE = MSG.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
PITCH_RATE_IGNORE = MSG.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
YAW_RATE_IGNORE = MSG.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
RATES_IGNORE = ROLL_RATE_IGNORE | PITCH_RATE_IGNORE | YAW_RATE_IGNORE
# ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (common.xml, newer than this pymavlink dialect)
THRUST_BODY_SET = 32
POSITION_IGNORE = (
    MSG.POSITION_TARGET_TYPEMASK_X_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
VELOCITY_IGNORE = (
    MSG.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
TARGET_YAW_IGNORE = MSG.POSITION_TARGET_TYPEMASK_YAW_IGNORE
TARGET_YAW_RATE_IGNORE = MSG.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
ACCEL_IGNORE = (
    MSG.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | MSG.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)


def attitude_target_fields(
    type_mask: int, q_frd_to_ned: Any, body_rates_frd: Any, thrust: float
) -> tuple[np.ndarray | None, np.ndarray | None, float | None]:
    """SET_ATTITUDE_TARGET's fields as the personalities take them: ENU / FLU, None
    for an ignored attitude or thrust, NaN for an ignored body rate (each personality
    reads a partial set its own way)."""
    q_enu = None
    if not type_mask & MSG.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        q_wire = np.asarray(q_frd_to_ned, dtype=float)
        finite = all(map(math.isfinite, q_wire.ravel().tolist()))
        q_enu = quat_ned_frd_to_enu_flu(q_wire) if finite else q_wire
    rates_flu = None
    if (type_mask & RATES_IGNORE) != RATES_IGNORE:
        ignore = (ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE)
        rates_frd = np.array(
            [
                math.nan if type_mask & bit else float(v)
                for bit, v in zip(ignore, body_rates_frd, strict=True)
            ]
        )
        rates_flu = frd_to_flu(rates_frd)
    ignored = type_mask & MSG.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    return q_enu, rates_flu, None if ignored else float(thrust)


class SetpointService:
    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def on_set_attitude_target(self, link: Link, msg: Any) -> None:
        vehicle = self.vehicle
        if not vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        stats = vehicle.stats
        stats.setpoints_received += 1
        stats.setpoint_received_ms.append(vehicle.time_boot_ms)
        vehicle.note_setpoint_awaiting_tick()
        mask = msg.type_mask
        rates_frd = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        q_enu, rates_flu, thrust = attitude_target_fields(mask, msg.q, rates_frd, msg.thrust)
        thrust_body_z = None
        if mask & THRUST_BODY_SET and thrust is not None:
            thrust_body = getattr(msg, "thrust_body", None) or (0.0, 0.0, 0.0)
            thrust_body_z = float(thrust_body[2])
        if vehicle.ap.set_attitude_target(q_enu, rates_flu, thrust, thrust_body_z):
            stats.setpoints_accepted += 1
        if vehicle.on_setpoint is not None:
            vehicle.on_setpoint()

    def on_set_position_target_local_ned(self, link: Link, msg: Any) -> None:
        vehicle = self.vehicle
        if not vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        vehicle.stats.setpoints_received += 1
        ap = vehicle.ap
        if msg.coordinate_frame != MSG.MAV_FRAME_LOCAL_NED:
            ap.counters.count("position_target_unsupported_frame")
            if vehicle.on_setpoint is not None:
                vehicle.on_setpoint()
            return
        mask = msg.type_mask
        origin = ap.home_origin_enu_m
        position = (
            None if mask & POSITION_IGNORE else ned_to_enu(np.array([msg.x, msg.y, msg.z])) + origin
        )
        velocity = (
            None if mask & VELOCITY_IGNORE else ned_to_enu(np.array([msg.vx, msg.vy, msg.vz]))
        )
        accel = None if mask & ACCEL_IGNORE else ned_to_enu(np.array([msg.afx, msg.afy, msg.afz]))
        yaw = (
            None
            if mask & MSG.POSITION_TARGET_TYPEMASK_YAW_IGNORE
            else wrap_pi(math.pi / 2 - msg.yaw)
        )
        yaw_rate = None if mask & TARGET_YAW_RATE_IGNORE else -msg.yaw_rate
        if ap.set_position_target(position, velocity, accel, yaw, yaw_rate):
            vehicle.stats.setpoints_accepted += 1
        if vehicle.on_setpoint is not None:  # lockstep also steps on position targets
            vehicle.on_setpoint()
