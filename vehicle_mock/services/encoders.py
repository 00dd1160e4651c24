"""Telemetry encoders: the vehicle's state as MAVLink messages (ENU/FLU -> NED/FRD here).

:meth:`TelemetryEncoder.build` gives the message(s) for one message id, from the
reported estimate, the personality and the plant's tank.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from offboard.frames import (
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    flu_to_frd,
    quat_enu_flu_to_ned_frd,
    wrap_pi,
)
from offboard.mavlink import MAV_FUEL_TYPE_LIQUID, MAVLink_fuel_status_message
from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.services.streams import (
    ID_ATTITUDE,
    ID_ATTITUDE_QUATERNION,
    ID_AUTOPILOT_VERSION,
    ID_BATTERY_STATUS,
    ID_ESTIMATOR_STATUS,
    ID_EXTENDED_SYS_STATE,
    ID_FUEL_STATUS,
    ID_GLOBAL_POSITION_INT,
    ID_HEARTBEAT,
    ID_HOME_POSITION,
    ID_LOCAL_POSITION_NED,
    ID_RC_CHANNELS,
    ID_SYS_STATUS,
    ID_SYSTEM_TIME,
    ID_VFR_HUD,
)

if TYPE_CHECKING:
    from vehicle_mock.autopilot.types import Estimate, StatusText
    from vehicle_mock.services.context import Vehicle

MSG = mavlink
UINT16_MAX = 65535
INT16_MAX = 32767


class TelemetryEncoder:
    """Builds the vehicle's outgoing messages; holds no state of its own."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def build(self, msg_id: int, estimate: Estimate | None = None) -> list[Any]:
        """The message(s) for ``msg_id`` now (BATTERY_STATUS may be two; none if withheld)."""
        vehicle = self.vehicle
        estimate = estimate or vehicle.reported_estimate()
        ap = vehicle.ap
        time_boot_ms = vehicle.time_boot_ms
        if msg_id == ID_HEARTBEAT:
            return [
                MSG.MAVLink_heartbeat_message(
                    MSG.MAV_TYPE_QUADROTOR,
                    ap.autopilot_type,
                    ap.base_mode(),
                    ap.custom_mode,
                    ap.system_status(),
                    3,
                )
            ]
        if msg_id == ID_ATTITUDE:
            roll, pitch, yaw = euler_enu_flu_to_ned_frd(
                estimate.roll_rad, estimate.pitch_rad, estimate.yaw_rad
            )
            rates = flu_to_frd(estimate.omega_body_flu_radps)
            return [
                MSG.MAVLink_attitude_message(
                    time_boot_ms, roll, pitch, yaw, rates[0], rates[1], rates[2]
                )
            ]
        if msg_id == ID_ATTITUDE_QUATERNION:
            q = quat_enu_flu_to_ned_frd(estimate.q_body_to_enu)
            rates = flu_to_frd(estimate.omega_body_flu_radps)
            return [
                MSG.MAVLink_attitude_quaternion_message(
                    time_boot_ms, q[0], q[1], q[2], q[3], rates[0], rates[1], rates[2]
                )
            ]
        if msg_id == ID_LOCAL_POSITION_NED:
            # without a position estimate the stack withholds it; lockstep always sends
            if not ap.ekf_uses_gps() and not vehicle.lockstep:
                return []
            p = enu_to_ned(estimate.position_enu_m - ap.home_origin_enu_m)
            v = enu_to_ned(estimate.velocity_enu_mps)
            return [MSG.MAVLink_local_position_ned_message(time_boot_ms, *p, *v)]
        if msg_id == ID_GLOBAL_POSITION_INT:
            lat, lon, alt = vehicle.geodetic(estimate.position_enu_m)
            v = enu_to_ned(estimate.velocity_enu_mps)
            heading = round(math.degrees(wrap_pi(math.pi / 2 - estimate.yaw_rad)) * 100)
            relative_mm = round((estimate.position_enu_m[2] - ap.home_enu_m[2]) * 1000)
            return [
                MSG.MAVLink_global_position_int_message(
                    time_boot_ms,
                    lat,
                    lon,
                    alt,
                    relative_mm,
                    clip_int16(v[0] * 100),
                    clip_int16(v[1] * 100),
                    clip_int16(v[2] * 100),
                    heading % 36000,
                )
            ]
        if msg_id == ID_HOME_POSITION:
            lat, lon, alt = vehicle.geodetic(ap.home_enu_m)
            home_ned = enu_to_ned(ap.home_enu_m - ap.home_origin_enu_m)
            return [
                MSG.MAVLink_home_position_message(
                    lat,
                    lon,
                    alt,
                    *home_ned,
                    [1.0, 0.0, 0.0, 0.0],
                    0.0,
                    0.0,
                    0.0,
                    int(vehicle.t_s * 1e6),
                )
            ]
        if msg_id == ID_EXTENDED_SYS_STATE:
            return [
                MSG.MAVLink_extended_sys_state_message(
                    MSG.MAV_VTOL_STATE_UNDEFINED, ap.landed_state()
                )
            ]
        if msg_id == ID_SYS_STATUS:
            return [self.sys_status()]
        if msg_id == ID_SYSTEM_TIME:
            return [MSG.MAVLink_system_time_message(int(vehicle.wall_clock() * 1e6), time_boot_ms)]
        if msg_id == ID_VFR_HUD:
            v = estimate.velocity_enu_mps
            ground_speed = float(math.hypot(v[0], v[1]))
            heading = round(math.degrees(wrap_pi(math.pi / 2 - estimate.yaw_rad))) % 360
            _, _, alt_mm = vehicle.geodetic(estimate.position_enu_m)
            throttle = round(100.0 * ap.last_thrust_n / ap.thrust_max_n)
            return [
                MSG.MAVLink_vfr_hud_message(
                    ground_speed, ground_speed, heading, throttle, alt_mm / 1000.0, float(v[2])
                )
            ]
        if msg_id == ID_BATTERY_STATUS:
            return self.battery_messages()
        if msg_id == ID_FUEL_STATUS:
            if not ap.streams_fuel_status():
                return []
            return [self.fuel_status()]
        if msg_id == ID_ESTIMATOR_STATUS:
            flags = ap.estimator_flags()
            if flags is None:
                return []
            return [
                MSG.MAVLink_estimator_status_message(
                    int(vehicle.t_s * 1e6), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                )
            ]
        if msg_id == ID_AUTOPILOT_VERSION:
            return [self.autopilot_version()]
        if msg_id == ID_RC_CHANNELS:
            return [vehicle.rc.message()]
        return []

    def statustext(self, text: StatusText) -> Any:
        return MSG.MAVLink_statustext_message(text.severity, text.text.encode())

    def sys_status(self) -> Any:
        ap = self.vehicle.ap
        sensors = (
            MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | MSG.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | MSG.MAV_SYS_STATUS_SENSOR_3D_MAG
            | MSG.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | MSG.MAV_SYS_STATUS_SENSOR_GPS
            | MSG.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | MSG.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | MSG.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | MSG.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | MSG.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | MSG.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | MSG.MAV_SYS_STATUS_AHRS
            | MSG.MAV_SYS_STATUS_SENSOR_BATTERY
            | MSG.MAV_SYS_STATUS_PREARM_CHECK
        )
        present, unhealthy = ap.sensor_faults()
        sensors |= present
        health = sensors & ~MSG.MAV_SYS_STATUS_PREARM_CHECK & ~unhealthy
        if ap.prearm_ok():
            health |= MSG.MAV_SYS_STATUS_PREARM_CHECK
        battery = ap.battery.state()
        return MSG.MAVLink_sys_status_message(
            sensors,
            sensors,
            health,
            200,
            min(int(battery.voltage_v * 1000), UINT16_MAX - 1),
            clip_int16(battery.current_a * 100),
            round(battery.remaining_fraction * 100),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def battery_messages(self) -> list[Any]:
        ap = self.vehicle.ap
        battery = ap.battery.state()
        voltages = [UINT16_MAX] * 10
        voltages[0] = min(int(battery.voltage_v * 1000), UINT16_MAX - 1)
        messages = [
            MSG.MAVLink_battery_status_message(
                0,
                MSG.MAV_BATTERY_FUNCTION_ALL,
                MSG.MAV_BATTERY_TYPE_LIPO,
                INT16_MAX,
                voltages,
                clip_int16(battery.current_a * 100),
                int(battery.consumed_mah),
                -1,
                round(battery.remaining_fraction * 100),
                0,
                ap.battery_charge_state(),
            )
        ]
        if ap.tank_battery_monitor():
            # the tank as a fuel-level battery monitor: consumed in ml, voltage 1.0 V
            capacity_ml, remaining_ml, _ = self.tank_ml()
            tank_voltages = [UINT16_MAX] * 10
            tank_voltages[0] = 1000
            messages.append(
                MSG.MAVLink_battery_status_message(
                    1,
                    MSG.MAV_BATTERY_FUNCTION_UNKNOWN,
                    MSG.MAV_BATTERY_TYPE_UNKNOWN,
                    INT16_MAX,
                    tank_voltages,
                    -1,
                    round(capacity_ml - remaining_ml),
                    -1,
                    round(100.0 * remaining_ml / capacity_ml) if capacity_ml > 0 else -1,
                )
            )
        return messages

    def tank_ml(self) -> tuple[float, float, float]:
        """(capacity, remaining) in ml and the pump flow in ml/s."""
        plant = self.vehicle.plant
        state = plant.state
        capacity_ml = plant.params.tank.capacity_l * 1000.0
        remaining_ml = max(0.0, state.liquid_volume_l * 1000.0)
        flow_mlps = state.pump_flow_lpm * 1000.0 / 60.0
        return capacity_ml, remaining_ml, flow_mlps

    def fuel_status(self) -> Any:
        capacity_ml, remaining_ml, flow_mlps = self.tank_ml()
        percent = round(100.0 * remaining_ml / capacity_ml) if capacity_ml > 0 else 255
        return MAVLink_fuel_status_message(
            0,
            capacity_ml,
            capacity_ml - remaining_ml,
            remaining_ml,
            max(0, min(100, percent)),
            flow_mlps,
            math.nan,
            MAV_FUEL_TYPE_LIQUID,
        )

    def autopilot_version(self) -> Any:
        vehicle = self.vehicle
        ap = vehicle.ap
        capabilities = (
            MSG.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MSG.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MSG.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | MSG.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MSG.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | MSG.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
            | MSG.MAV_PROTOCOL_CAPABILITY_FTP
            | ap.protocol_capabilities
        )
        uid = 0x4D4F434B00000000 | vehicle.sysid  # "MOCK" + sysid
        return MSG.MAVLink_autopilot_version_message(
            capabilities, ap.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid
        )


def clip_int16(value: float) -> int:
    if not math.isfinite(value):
        return 0
    return int(max(-32768, min(32767, round(value))))
