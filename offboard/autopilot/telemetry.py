"""Vehicle state from MAVLink telemetry, converted NED/FRD -> ENU/FLU here, once.

Pure: messages in (any object with the pymavlink field attributes), state out.
Every field keeps the vehicle time (``time_boot_ms``) it was measured at and
the local receive time the caller passes in, so the app can check staleness
on either clock. Readings that are non-finite or physically implausible are
counted and dropped, never stored.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.frames import (
    euler_ned_frd_to_enu_flu,
    frd_to_flu,
    ned_to_enu,
    quat_from_euler,
    quat_ned_frd_to_enu_flu,
)
from offboard.mavlink import mavlink_dialect as _mav
from offboard.state import StatusText, VehicleHealth, VehicleState

MAV_AUTOPILOT_ARDUPILOTMEGA = _mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4 = _mav.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID = _mav.MAV_AUTOPILOT_INVALID
MAV_MODE_FLAG_SAFETY_ARMED = _mav.MAV_MODE_FLAG_SAFETY_ARMED
MAV_FUEL_TYPE_UNKNOWN = _mav.MAV_FUEL_TYPE_UNKNOWN
MAV_FUEL_TYPE_LIQUID = _mav.MAV_FUEL_TYPE_LIQUID
MAV_SYS_STATUS_PREARM_CHECK = _mav.MAV_SYS_STATUS_PREARM_CHECK
MAV_LANDED_STATE_ON_GROUND = _mav.MAV_LANDED_STATE_ON_GROUND
# ATTITUDE_TARGET type_mask bit: the attitude field is not set
ATTITUDE_TARGET_IGNORE_ATTITUDE = 128
# BATTERY_STATUS id of the pack that flies the vehicle
PROPULSION_BATTERY_ID = 0
# the latest STATUSTEXTs kept for the vehicle-fault monitor
STATUSTEXTS_KEPT = 16


@dataclass
class Stamped:
    vehicle_time_s: float = math.nan  # time_boot_ms / 1000 of the measurement
    received_s: float = math.nan  # caller's clock at receipt
    count: int = 0


@dataclass
class HeartbeatInfo:
    autopilot: int
    vehicle_type: int
    base_mode: int
    custom_mode: int
    system_status: int
    system_id: int
    component_id: int
    received_s: float
    vehicle_time_s: float = math.nan  # newest vehicle time seen when it arrived

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True)
class TankReading:
    vehicle_time_s: float
    received_s: float
    liquid_volume_l: float
    source: str


@dataclass
class TelemetryDecoder:
    """Keeps the latest valid telemetry of one autopilot."""

    max_speed_mps: float = 30.0
    tank_capacity_l: float = 16.0
    fuel_status_id: int = 0
    battery_id: int = 1
    position: Stamped = field(default_factory=Stamped)
    attitude: Stamped = field(default_factory=Stamped)
    rejected: dict[str, int] = field(default_factory=dict)
    latest_vehicle_time_s: float = math.nan  # newest time_boot_ms seen on any message
    _position_enu_m: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    _velocity_enu_mps: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    _q_body_to_enu: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    _omega_flu: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _quaternion_seen: bool = False
    tank: TankReading | None = None
    heartbeat: HeartbeatInfo | None = None
    # SYS_STATUS pre-arm bit: None while the autopilot does not report it
    prearm_ok: bool | None = None
    # HOME_POSITION's local position (ENU): the take-off ground; None until it arrives
    home_enu_m: np.ndarray | None = None
    # HOME_POSITION's latitude / longitude (degrees): where home_enu_m is on the globe
    home_lat_lon_deg: tuple[float, float] | None = None
    # EXTENDED_SYS_STATE's MAV_LANDED_STATE (None: not reported)
    landed_state: int | None = None
    # ATTITUDE_TARGET: the collective thrust the autopilot is flying now (0..1)
    thrust_target: float = math.nan
    thrust_target_stamp: Stamped = field(default_factory=Stamped)
    # ... and the attitude it is flying (ENU/FLU; None: not reported), same stamp
    attitude_target_q_enu: np.ndarray | None = None
    # what the autopilot reports about itself (offboard.app.vehicle_faults reads it)
    sensors_present: int | None = None  # SYS_STATUS
    sensors_health: int | None = None
    battery_remaining_pct: int | None = None
    battery_charge_state: int | None = None  # BATTERY_STATUS id 0 (the propulsion pack)
    estimator_flags: int | None = None  # ESTIMATOR_STATUS
    statustexts: deque[StatusText] = field(default_factory=lambda: deque(maxlen=STATUSTEXTS_KEPT))
    # RC_CHANNELS: the PWM of each channel the autopilot reports (us; index 0 is channel 1)
    rc_pwm: tuple[int, ...] = ()
    rc_stamp: Stamped = field(default_factory=Stamped)

    def _reject(self, what: str) -> None:
        self.rejected[what] = self.rejected.get(what, 0) + 1

    def _vehicle_time(self, msg: Any) -> float:
        t = getattr(msg, "time_boot_ms", None)
        if t is None:
            return self.latest_vehicle_time_s
        t_s = float(t) / 1000.0
        if not math.isfinite(self.latest_vehicle_time_s) or t_s > self.latest_vehicle_time_s:
            self.latest_vehicle_time_s = t_s
        return t_s

    def handle(self, msg: Any, received_s: float) -> str | None:
        """Decode one message; returns which part was updated ('position', 'attitude',
        'tank', 'heartbeat') or None."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            return self._local_position(msg, received_s)
        if kind == "ATTITUDE_QUATERNION":
            return self._attitude_quaternion(msg, received_s)
        if kind == "ATTITUDE":
            return self._attitude_euler(msg, received_s)
        if kind == "FUEL_STATUS":
            return self._fuel_status(msg, received_s)
        if kind == "BATTERY_STATUS":
            return self._battery_status(msg, received_s)
        if kind == "HEARTBEAT":
            return self._heartbeat(msg, received_s)
        if kind == "SYS_STATUS":
            present = int(msg.onboard_control_sensors_present)
            health = int(msg.onboard_control_sensors_health)
            if present & MAV_SYS_STATUS_PREARM_CHECK:
                self.prearm_ok = bool(health & MAV_SYS_STATUS_PREARM_CHECK)
            self.sensors_present, self.sensors_health = present, health
            self.battery_remaining_pct = int(msg.battery_remaining)
            return "sys_status"
        if kind in ("ESTIMATOR_STATUS", "EKF_STATUS_REPORT"):
            # PX4's and ArduPilot's: the same flag bits (attitude, velocity, position)
            self.estimator_flags = int(msg.flags)
            return "estimator_status"
        if kind == "STATUSTEXT":
            text = (
                bytes(msg.text).decode("utf-8", "replace")
                if isinstance(msg.text, bytes | bytearray)
                else str(msg.text)
            )
            text = "".join(c for c in text.split("\x00", 1)[0] if c.isprintable())[:50]
            self.statustexts.append(StatusText(received_s, int(msg.severity), text))
            return "statustext"
        if kind == "HOME_POSITION":
            home_ned = np.array([msg.x, msg.y, msg.z], dtype=float)
            if not np.all(np.isfinite(home_ned)):
                self._reject("home_nonfinite")
                return None
            self.home_enu_m = ned_to_enu(home_ned)
            lat, lon = float(msg.latitude) * 1e-7, float(msg.longitude) * 1e-7
            # 0, 0 is what a stack without a global position sends
            if -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and (lat, lon) != (0.0, 0.0):
                self.home_lat_lon_deg = (lat, lon)
            return "home"
        if kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
            return "landed_state"
        if kind == "ATTITUDE_TARGET":
            thrust = float(msg.thrust)
            if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
                self._reject("attitude_target_thrust")
                return None
            self.thrust_target = thrust
            self._stamp(self.thrust_target_stamp, self._vehicle_time(msg), received_s)
            q = np.asarray(msg.q, dtype=float)
            norm = float(np.linalg.norm(q))
            if not int(msg.type_mask) & ATTITUDE_TARGET_IGNORE_ATTITUDE and abs(norm - 1.0) < 0.01:
                self.attitude_target_q_enu = quat_ned_frd_to_enu_flu(q / norm)
            return "thrust_target"
        if kind == "RC_CHANNELS":
            return self._rc_channels(msg, received_s)
        if hasattr(msg, "time_boot_ms"):
            self._vehicle_time(msg)
        return None

    def _rc_channels(self, msg: Any, received_s: float) -> str | None:
        count = min(int(msg.chancount), 18)
        raw = [int(getattr(msg, f"chan{i}_raw")) for i in range(1, count + 1)]
        # UINT16_MAX: a channel the receiver does not have
        self.rc_pwm = tuple(0 if pwm == 65535 else pwm for pwm in raw)
        self._stamp(self.rc_stamp, self._vehicle_time(msg), received_s)
        return "rc"

    def rc_channel_pwm(self, channel: int) -> int | None:
        """The PWM of RC ``channel`` (1-based) in the latest RC_CHANNELS (None: absent)."""
        if not 1 <= channel <= len(self.rc_pwm) or self.rc_pwm[channel - 1] <= 0:
            return None
        return self.rc_pwm[channel - 1]

    @property
    def on_ground(self) -> bool | None:
        """The autopilot's land detector says on the ground (None: it does not report)."""
        if self.landed_state is None or self.landed_state == 0:  # 0: UNDEFINED
            return None
        return bool(self.landed_state == MAV_LANDED_STATE_ON_GROUND)

    def _local_position(self, msg: Any, received_s: float) -> str | None:
        # in floats: numpy's per-call overhead is most of the cost on 3-vectors
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
        if not all(map(math.isfinite, (x, y, z, vx, vy, vz))):
            self._reject("position_nonfinite")
            return None
        if math.hypot(vx, vy, vz) > self.max_speed_mps:
            self._reject("position_implausible_speed")
            return None
        t_s = self._vehicle_time(msg)
        if math.isfinite(self.position.vehicle_time_s) and t_s < self.position.vehicle_time_s:
            self._reject("position_out_of_order")
            return None
        self._position_enu_m = np.array([y, x, -z])  # ned_to_enu
        self._velocity_enu_mps = np.array([vy, vx, -vz])
        self._stamp(self.position, t_s, received_s)
        return "position"

    def _attitude_quaternion(self, msg: Any, received_s: float) -> str | None:
        q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
        rates = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
        finite = all(map(math.isfinite, q)) and all(map(math.isfinite, rates))
        norm = math.hypot(*q)
        if not finite or abs(norm - 1.0) > 0.01:
            self._reject("attitude_quaternion_invalid")
            return None
        self._q_body_to_enu = quat_ned_frd_to_enu_flu(np.array(q) / norm)
        self._omega_flu = np.array([rates[0], -rates[1], -rates[2]])  # frd_to_flu
        self._quaternion_seen = True
        self._stamp(self.attitude, self._vehicle_time(msg), received_s)
        return "attitude"

    def _attitude_euler(self, msg: Any, received_s: float) -> str | None:
        values = np.array(
            [msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed]
        )
        if not np.all(np.isfinite(values)):
            self._reject("attitude_nonfinite")
            return None
        t_s = self._vehicle_time(msg)
        if self._quaternion_seen:
            return None  # the quaternion is the better source; ATTITUDE only keeps time
        roll, pitch, yaw = euler_ned_frd_to_enu_flu(msg.roll, msg.pitch, msg.yaw)
        self._q_body_to_enu = quat_from_euler(roll, pitch, yaw)
        self._omega_flu = frd_to_flu(values[3:])
        self._stamp(self.attitude, t_s, received_s)
        return "attitude"

    def _fuel_status(self, msg: Any, received_s: float) -> str | None:
        if int(msg.id) != self.fuel_status_id:
            return None
        remaining = float(msg.remaining_fuel)
        if int(msg.fuel_type) == MAV_FUEL_TYPE_LIQUID:
            volume_l = remaining / 1000.0  # ml
        elif int(msg.fuel_type) == MAV_FUEL_TYPE_UNKNOWN and float(msg.maximum_fuel) > 0:
            volume_l = remaining / float(msg.maximum_fuel) * self.tank_capacity_l  # normalised
        else:
            self._reject("fuel_status_units")
            return None
        # out-of-range values go to the estimator, which flags them
        self.tank = TankReading(self.latest_vehicle_time_s, received_s, volume_l, "fuel_status")
        return "tank"

    def _battery_status(self, msg: Any, received_s: float) -> str | None:
        if int(msg.id) == PROPULSION_BATTERY_ID and self.battery_id != PROPULSION_BATTERY_ID:
            state = getattr(msg, "charge_state", 0)  # MAVLink 2 extension
            self.battery_charge_state = int(state) if state else None
            return None  # no tank reading; the health is read by the tick
        if int(msg.id) != self.battery_id:
            return None
        consumed_ml = float(msg.current_consumed)
        if consumed_ml < 0:  # -1: the monitor does not know
            self._reject("battery_consumed_unknown")
            return None
        volume_l = self.tank_capacity_l - consumed_ml / 1000.0
        self.tank = TankReading(self.latest_vehicle_time_s, received_s, volume_l, "battery")
        return "tank"

    def _heartbeat(self, msg: Any, received_s: float) -> str | None:
        if int(msg.autopilot) == MAV_AUTOPILOT_INVALID:
            return None  # a GCS or another companion, not the vehicle
        self.heartbeat = HeartbeatInfo(
            autopilot=int(msg.autopilot),
            vehicle_type=int(msg.type),
            base_mode=int(msg.base_mode),
            custom_mode=int(msg.custom_mode),
            system_status=int(msg.system_status),
            system_id=int(msg.get_srcSystem()),
            component_id=int(msg.get_srcComponent()),
            received_s=received_s,
            vehicle_time_s=self.latest_vehicle_time_s,
        )
        return "heartbeat"

    @staticmethod
    def _stamp(stamp: Stamped, vehicle_time_s: float, received_s: float) -> None:
        stamp.vehicle_time_s = vehicle_time_s
        stamp.received_s = received_s
        stamp.count += 1

    def health(self) -> VehicleHealth:
        """What the autopilot reports about itself, for the vehicle-fault monitor."""
        return VehicleHealth(
            sensors_present=self.sensors_present,
            sensors_health=self.sensors_health,
            battery_charge_state=self.battery_charge_state,
            battery_remaining_pct=self.battery_remaining_pct,
            estimator_flags=self.estimator_flags,
            system_status=None if self.heartbeat is None else self.heartbeat.system_status,
            texts=tuple(self.statustexts),
        )

    @property
    def has_state(self) -> bool:
        return self.position.count > 0 and self.attitude.count > 0

    def state(self) -> VehicleState:
        if not self.has_state:
            raise LookupError("no position and attitude telemetry yet")
        return VehicleState(
            vehicle_time_s=self.position.vehicle_time_s,
            received_s=self.position.received_s,
            position_enu_m=self._position_enu_m.copy(),
            velocity_enu_mps=self._velocity_enu_mps.copy(),
            q_body_to_enu=self._q_body_to_enu.copy(),
            omega_body_flu_radps=self._omega_flu.copy(),
            attitude_vehicle_time_s=self.attitude.vehicle_time_s,
        )
