"""ArduCopter personality (4.x-like): mode numbers, thrust = climb rate unless
GUID_OPTIONS bit 3, GUID_TIMEOUT, ANGLE_MAX, the sprayer, streams on request, and
the GCS failsafe keyed to the HEARTBEAT of system MAV_GCS_SYSID."""

from __future__ import annotations

import math

import numpy as np

from offboard.frames import quat_conjugate, quat_from_euler, quat_multiply
from offboard.mavlink import mavlink_dialect as mavlink
from offboard.mavlink.modes import ArduCopterMode, ardupilot_mode_name
from vehicle_mock.autopilot.base import Autopilot
from vehicle_mock.autopilot.cascade import CascadeGains
from vehicle_mock.autopilot.faults import Fault
from vehicle_mock.autopilot.navigator import OuterLoopOutput
from vehicle_mock.autopilot.parameter_table import (
    INT8,
    INT16,
    INT32,
    REAL32,
    ParameterStore,
    ParamSpec,
)
from vehicle_mock.autopilot.types import (
    Behaviour,
    Estimate,
    ExternalSetpoint,
    MavResult,
    ModeInfo,
    ModeKind,
    SetpointKind,
    within_setpoint_limits,
)
from vehicle_mock.plant import QuadrotorPlant
from vehicle_mock.profile import AttitudeResponseSettings, MockProfile

Mode = ArduCopterMode
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE, GUIDED_NOGPS = (
    int(Mode.STABILIZE),
    int(Mode.ALT_HOLD),
    int(Mode.AUTO),
    int(Mode.GUIDED),
    int(Mode.LOITER),
    int(Mode.RTL),
    int(Mode.LAND),
    int(Mode.POSHOLD),
    int(Mode.BRAKE),
    int(Mode.GUIDED_NOGPS),
)
GUID_OPTION_THRUST = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
# the GCS failsafe (ArduCopter's failsafe_gcs_check, in its 3.3 Hz loop): no HEARTBEAT
# from system MAV_GCS_SYSID for FS_GCS_TIMEOUT -> FS_GCS_ENABLE's action, unless
# FS_OPTIONS says to go on (bit 1 in Auto, bit 3 while landing, bit 4 in a mode the
# pilot flies). Measured on 4.7-dev SITL: Brake 0.74 s after the last HEARTBEAT with
# a 0.5 s timeout, 1.0-1.1 s with 1 s.
GCS_FAILSAFE_CHECK_PERIOD_S = 0.3
FS_OPTION_GCS_CONTINUE_IF_AUTO = 2
FS_OPTION_CONTINUE_IF_LANDING = 8
FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL = 16
FORCE_MAGIC = 21196

_STAB = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_MAN = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED

# only HEARTBEAT until the client asks (REQUEST_DATA_STREAM / SET_MESSAGE_INTERVAL)
ARDUPILOT_DEFAULT_RATES_HZ = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
# REQUEST_DATA_STREAM groups (ArduCopter's GCS_MAVLink stream sets, the part we send);
# EXTENDED_SYS_STATE and HOME_POSITION are in none of them: ArduCopter 4.7 SITL sends
# them only on SET_MESSAGE_INTERVAL / REQUEST_MESSAGE (and HOME_POSITION when home
# is set), tests/vehicle_mock/firmware/test_differential.py
ARDUPILOT_STREAM_GROUPS = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS,),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    ),
}
# the modes whose flight needs a position estimate (Mode::requires_GPS)
NEEDS_GPS = frozenset({GUIDED, LOITER, RTL, POSHOLD, BRAKE, AUTO})
# failsafe action parameters -> what follows (SmartRTL and DO_LAND_START as RTL)
BATT_FS_ACTIONS = {1: "land", 2: "rtl", 3: "rtl", 4: "rtl"}
THR_FS_ACTIONS = {1: "rtl", 2: "rtl", 3: "land", 4: "rtl", 5: "rtl", 6: "rtl", 7: "brake"}
FENCE_ACTIONS = {1: "rtl", 2: "land", 3: "rtl", 4: "brake", 5: "rtl"}
# RC_FS_TIMEOUT: how long without pulses before the radio failsafe
RC_FS_TIMEOUT_S = 1.0
# BATT2_MONITOR values that make the second monitor a fuel level (the tank)
FUEL_LEVEL_MONITORS = (11, 12, 24)


def _mode(number: int, kind: ModeKind, base_mode_flags: int) -> tuple[int, ModeInfo]:
    return int(number), ModeInfo(ardupilot_mode_name(number), kind, base_mode_flags)


# the modes the mock flies (names from the shared mode map)
ARDUPILOT_MODES = dict(
    [
        _mode(STABILIZE, ModeKind.MANUAL, _STAB | _MAN),
        _mode(ALT_HOLD, ModeKind.ALT_HOLD, _STAB | _MAN),
        _mode(GUIDED, ModeKind.EXTERNAL, _STAB | _GUIDED),
        _mode(LOITER, ModeKind.POSITION, _STAB | _MAN | _GUIDED),
        _mode(RTL, ModeKind.RTL, _STAB | _GUIDED | _AUTO),
        _mode(LAND, ModeKind.LAND, _STAB | _GUIDED | _AUTO),
        _mode(POSHOLD, ModeKind.POSITION, _STAB | _MAN | _GUIDED),
        _mode(BRAKE, ModeKind.HOLD, _STAB | _GUIDED),
        _mode(GUIDED_NOGPS, ModeKind.EXTERNAL, _STAB | _GUIDED),
    ]
)


def ardupilot_param_specs(
    hover_fraction: float,
    tank_capacity_ml: float,
    pump_max_lpm: float,
    battery_capacity_mah: float,
    sysid: int,
    cells: int = 12,
    cell_full_v: float = 4.2,
    cell_empty_v: float = 3.5,
) -> list[ParamSpec]:
    def pack_v(fraction: float) -> float:
        return round(cells * (cell_empty_v + (cell_full_v - cell_empty_v) * fraction), 2)

    return [
        ParamSpec("GUID_OPTIONS", INT32, 0, 0, 2**16, "bit 3 (8): thrust instead of climb rate"),
        ParamSpec("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0, "s"),
        ParamSpec("WPNAV_SPEED", REAL32, 1000.0, 20.0, 2000.0, "cm/s"),
        ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 1000.0, "cm/s"),
        ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 500.0, "cm/s"),
        ParamSpec("ANGLE_MAX", INT16, 3000, 1000, 8000, "cdeg"),
        ParamSpec("MOT_THST_HOVER", REAL32, round(hover_fraction, 4), 0.125, 0.6875),
        ParamSpec("MOT_HOVER_LEARN", INT8, 2, 0, 2),
        ParamSpec("LAND_SPEED", INT16, 50, 30, 200, "cm/s"),
        ParamSpec("LAND_ALT_LOW", INT16, 1000, 100, 10000, "cm"),
        ParamSpec("RTL_ALT", INT32, 1500, 200, 300000, "cm"),
        ParamSpec("PILOT_SPEED_UP", INT16, 250, 50, 500, "cm/s"),
        ParamSpec("DISARM_DELAY", INT8, 10, 0, 127, "s"),
        ParamSpec("ARMING_CHECK", INT32, 1, 0, 2**20),
        ParamSpec("FS_GCS_ENABLE", INT8, 0, 0, 7, "0 off, 1/2/3/6 RTL, 4/5 Land, 7 Brake"),
        ParamSpec("FS_GCS_TIMEOUT", REAL32, 5.0, 0.1, 120.0, "s"),
        ParamSpec("FS_OPTIONS", INT32, FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL, 0, 2**16),
        ParamSpec("MAV_GCS_SYSID", INT16, 255, 1, 255, "whose HEARTBEAT keys the failsafe"),
        ParamSpec("ATC_ANG_RLL_P", REAL32, 4.5, 0.0, 12.0),
        ParamSpec("ATC_ANG_PIT_P", REAL32, 4.5, 0.0, 12.0),
        ParamSpec("ATC_ANG_YAW_P", REAL32, 4.5, 0.0, 12.0),
        ParamSpec("ATC_RAT_RLL_P", REAL32, 0.135, 0.0, 0.5),
        ParamSpec("ATC_RAT_RLL_I", REAL32, 0.135, 0.0, 2.0),
        ParamSpec("ATC_RAT_RLL_D", REAL32, 0.0036, 0.0, 0.05),
        ParamSpec("ATC_RAT_PIT_P", REAL32, 0.135, 0.0, 0.5),
        ParamSpec("ATC_RAT_PIT_I", REAL32, 0.135, 0.0, 2.0),
        ParamSpec("ATC_RAT_PIT_D", REAL32, 0.0036, 0.0, 0.05),
        ParamSpec("ATC_RAT_YAW_P", REAL32, 0.18, 0.0, 2.5),
        ParamSpec("ATC_RAT_YAW_I", REAL32, 0.018, 0.0, 1.0),
        ParamSpec("PSC_POSXY_P", REAL32, 1.0, 0.5, 2.0),
        ParamSpec("PSC_VELXY_P", REAL32, 2.0, 0.1, 6.0),
        ParamSpec("PSC_VELXY_I", REAL32, 1.0, 0.02, 1.0),
        ParamSpec("PSC_VELXY_D", REAL32, 0.5, 0.0, 1.0),
        ParamSpec("PSC_POSZ_P", REAL32, 1.0, 1.0, 3.0),
        ParamSpec("PSC_VELZ_P", REAL32, 5.0, 1.0, 8.0),
        ParamSpec("PSC_VELZ_I", REAL32, 2.0, 0.0, 10.0, "accel-z I folded in"),
        ParamSpec("SPRAY_ENABLE", INT8, 1, 0, 1),
        ParamSpec("SPRAY_PUMP_RATE", REAL32, 10.0, 0.0, 100.0, "% at 1 m/s"),
        ParamSpec("SPRAY_PUMP_MIN", INT8, 0, 0, 100, "%"),
        ParamSpec("SPRAY_SPEED_MIN", INT16, 100, 0, 1000, "cm/s"),
        ParamSpec("SPRAY_SPINNER", INT16, 1300, 1000, 2000, "PWM"),
        ParamSpec("BATT_MONITOR", INT8, 4, 0, 30),
        ParamSpec("BATT_CAPACITY", INT32, int(battery_capacity_mah), 0, 10**7, "mAh"),
        ParamSpec("BATT2_MONITOR", INT8, 24, 0, 30, "24: fuel level analog (the tank)"),
        ParamSpec("BATT2_CAPACITY", INT32, round(tank_capacity_ml), 0, 10**7, "ml"),
        ParamSpec("SIM_PUMP_MAX", REAL32, pump_max_lpm, 0.0, 100.0, "L/min at 100 %"),
        ParamSpec("SYSID_THISMAV", INT16, sysid, 1, 255),
        # the vehicle's own failsafes (4.7 defaults; the battery levels for the mock's pack)
        ParamSpec("FS_EKF_ACTION", INT8, 1, 1, 3, "1 land, 2 alt-hold, 3 land even stabilize"),
        ParamSpec("FS_THR_ENABLE", INT8, 1, 0, 7, "RC failsafe: 1 RTL, 3 land, 7 brake"),
        ParamSpec("BATT_LOW_VOLT", REAL32, pack_v(0.15), 0.0, 120.0, "V"),
        ParamSpec("BATT_CRT_VOLT", REAL32, pack_v(0.07), 0.0, 120.0, "V"),
        ParamSpec("BATT_LOW_TIMER", INT8, 10, 0, 120, "s below the level"),
        ParamSpec("BATT_FS_LOW_ACT", INT8, 0, 0, 5, "0 none, 1 land, 2 RTL, 4 RTL or land"),
        ParamSpec("BATT_FS_CRT_ACT", INT8, 0, 0, 5),
        ParamSpec("FENCE_ENABLE", INT8, 0, 0, 1),
        ParamSpec("FENCE_TYPE", INT8, 7, 0, 15, "1 alt max, 2 circle, 4 polygon, 8 alt min"),
        ParamSpec("FENCE_RADIUS", REAL32, 300.0, 30.0, 10000.0, "m"),
        ParamSpec("FENCE_ACTION", INT8, 1, 0, 5, "0 report, 1 RTL or land, 2 land, 4 brake"),
        # SITL's fault injection (SIM_*): act before the physics, as the real SITL does
        ParamSpec("SIM_GPS1_ENABLE", INT8, 1, 0, 1),
        ParamSpec("SIM_BATT_VOLTAGE", REAL32, pack_v(1.0), 0.0, 120.0, "V"),
        ParamSpec("SIM_ENGINE_FAIL", INT32, 0, 0, 255, "motor bitmask"),
        ParamSpec("SIM_ENGINE_MUL", REAL32, 1.0, 0.0, 1.0, "their thrust scale"),
        ParamSpec("SIM_RC_FAIL", INT8, 0, 0, 2, "1 no pulses, 2 neutral"),
    ]


def clamp_lean(q_body_to_enu: np.ndarray, max_lean_rad: float) -> tuple[np.ndarray, bool]:
    """Limit the tilt of an attitude to ``max_lean_rad``, keeping its heading."""
    w, x, y, z = q_body_to_enu
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    q_yaw = quat_from_euler(0.0, 0.0, yaw)
    q_tilt = quat_multiply(quat_conjugate(q_yaw), q_body_to_enu)
    if q_tilt[0] < 0:
        q_tilt = -q_tilt
    angle = 2.0 * math.acos(min(1.0, q_tilt[0]))
    if angle <= max_lean_rad or angle < 1e-9:
        return q_body_to_enu, False
    axis = q_tilt[1:] / math.sin(angle / 2.0)
    half = max_lean_rad / 2.0
    limited = np.array([math.cos(half), *(axis * math.sin(half))])
    return quat_multiply(q_yaw, limited), True


class ArduPilotAutopilot(Autopilot):
    autopilot_type = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    name = "ardupilot"
    modes = ARDUPILOT_MODES
    protocol_capabilities = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    flight_sw_version = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0-dev
    data_stream_groups = ARDUPILOT_STREAM_GROUPS

    def __init__(
        self,
        plant: QuadrotorPlant,
        params: ParameterStore,
        profile: MockProfile,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.guided_takeoff = False
        self.sprayer_running = False
        self.guided_timeout_z_m: float | None = None  # the altitude held after GUID_TIMEOUT
        self.gcs_last_seen_t_s: float | None = None  # never heard: no GCS failsafe
        self.failsafe_gcs = False
        self._next_gcs_check_t_s = 0.0
        self._battery_failsafe = 0  # 0 none, 1 low, 2 critical
        self._battery_below_since: dict[int, float] = {}
        self._ekf_failsafe = False
        self._rc_failsafe = False
        self._fence_breached = False
        super().__init__(plant, params, profile, rng)

    # --- hooks ------------------------------------------------------------------------

    def boot_mode(self) -> int:
        return STABILIZE

    def default_stream_rates_hz(self, link_mode: str) -> dict[int, float]:
        return ARDUPILOT_DEFAULT_RATES_HZ

    def streams_fuel_status(self) -> bool:
        return self.profile.ardupilot.send_fuel_status

    def tank_battery_monitor(self) -> bool:
        return self.params.int("BATT2_MONITOR") in FUEL_LEVEL_MONITORS

    def hover_thrust_fraction(self) -> float:
        return self.params["MOT_THST_HOVER"]

    def prearm_delay_s(self) -> float:
        return self.profile.ardupilot.prearm_delay_s

    def attitude_response_settings(self) -> AttitudeResponseSettings:
        return self.profile.ardupilot.attitude_response

    def ekf_uses_gps(self) -> bool:
        return self.time_since_boot_s >= self.profile.ardupilot.ekf_gps_delay_s

    def cascade_gains(self) -> CascadeGains:
        p = self.params
        return CascadeGains(
            xy_p=p["PSC_POSXY_P"],
            xy_vel_p=p["PSC_VELXY_P"],
            xy_vel_i=p["PSC_VELXY_I"],
            xy_vel_d=p["PSC_VELXY_D"],
            z_p=p["PSC_POSZ_P"],
            z_vel_p=p["PSC_VELZ_P"],
            z_vel_i=p["PSC_VELZ_I"],
            xy_vel_max_mps=p["WPNAV_SPEED"] / 100.0,
            z_vel_max_up_mps=p["WPNAV_SPEED_UP"] / 100.0,
            z_vel_max_down_mps=p["WPNAV_SPEED_DN"] / 100.0,
            tilt_max_rad=math.radians(p["ANGLE_MAX"] / 100.0),
            hover_thrust=p["MOT_THST_HOVER"],
            roll_p=p["ATC_ANG_RLL_P"],
            pitch_p=p["ATC_ANG_PIT_P"],
            yaw_p=p["ATC_ANG_YAW_P"],
            roll_rate_p=p["ATC_RAT_RLL_P"],
            roll_rate_i=p["ATC_RAT_RLL_I"],
            roll_rate_d=p["ATC_RAT_RLL_D"],
            pitch_rate_p=p["ATC_RAT_PIT_P"],
            pitch_rate_i=p["ATC_RAT_PIT_I"],
            pitch_rate_d=p["ATC_RAT_PIT_D"],
            yaw_rate_p=p["ATC_RAT_YAW_P"],
            yaw_rate_i=p["ATC_RAT_YAW_I"],
        )

    def land_speed_mps(self) -> float:
        height = self.estimate.position_enu_m[2] - self.ground_z_m
        if height > self.params["LAND_ALT_LOW"] / 100.0:
            return self.params["WPNAV_SPEED_DN"] / 100.0
        return self.params["LAND_SPEED"] / 100.0

    def takeoff_climb_speed_mps(self) -> float:
        return self.params["PILOT_SPEED_UP"] / 100.0

    def rtl_altitude_m(self) -> float:
        return self.params["RTL_ALT"] / 100.0

    def cruise_speed_mps(self) -> float:
        return self.params["WPNAV_SPEED"] / 100.0

    def auto_disarm_delay_s(self) -> float | None:
        if self.mode.kind in (ModeKind.LAND, ModeKind.RTL):
            return 1.0  # land complete disarms
        return float(self.params["DISARM_DELAY"])

    def preflight_disarm_delay_s(self) -> float | None:
        return float(self.params["DISARM_DELAY"])

    def set_mode(self, custom_mode: int) -> bool:
        self.guided_takeoff = False
        changed = super().set_mode(custom_mode)
        if changed and custom_mode == BRAKE:
            # Brake holds ArduCopter's stopping point, v / PSC_POSXY_P ahead (the position
            # controller's linear region), not the point where it was switched on
            ahead = self.estimate.velocity_enu_mps[:2] / self.params["PSC_POSXY_P"]
            self.navigator.hold_position_enu_m[:2] = self.estimate.position_enu_m[:2] + ahead
        return changed

    # --- the vehicle's own faults ----------------------------------------------------

    def _on_param_changed(self, name: str, value: float) -> None:
        super()._on_param_changed(name, value)
        if name == "SIM_GPS1_ENABLE":
            self.inject(Fault.GPS, int(value) == 0)
        elif name == "SIM_RC_FAIL":
            self.inject(Fault.RC, int(value) != 0)
        elif name in ("SIM_ENGINE_FAIL", "SIM_ENGINE_MUL"):
            self._engine_fail()

    def _engine_fail(self) -> None:
        mask = self.params.int("SIM_ENGINE_FAIL")
        failed = [i for i in range(4) if mask & (1 << i)]
        if failed and self.params["SIM_ENGINE_MUL"] < 1.0:
            self.faults.failed_rotor = failed[0]
            self.inject(Fault.MOTOR, True)
        else:
            self.inject(Fault.MOTOR, False)

    def has_rc(self) -> bool:
        return True  # SITL simulates an RC input

    def battery_voltage_v(self) -> float:
        """What the monitor reads: the pack, or SIM_BATT_VOLTAGE once lowered below it."""
        return min(self.battery.voltage_v, self.params["SIM_BATT_VOLTAGE"])

    def battery_thresholds(self) -> tuple[float, float, float]:
        s = self.profile.battery

        def fraction(volts: float) -> float:
            return (volts / s.cells - s.cell_empty_v) / (s.cell_full_v - s.cell_empty_v)

        low = fraction(self.params["BATT_LOW_VOLT"])
        critical = fraction(self.params["BATT_CRT_VOLT"])
        return low, critical, critical * 0.7

    def battery_charge_state(self) -> int:
        # BATTERY_STATUS.charge_state follows the monitor's failsafe, not the voltage
        return int(mavlink.MAV_BATTERY_CHARGE_STATE_OK) + self._battery_failsafe

    def fence_enabled(self) -> bool:
        return bool(self.params.int("FENCE_ENABLE")) or super().fence_enabled()

    def fence_breached(self) -> bool:
        if self.params.int("FENCE_ENABLE") and self.params.int("FENCE_TYPE") & 2 and self.armed:
            offset = self.estimate.position_enu_m[:2] - self.home_enu_m[:2]
            if float(np.hypot(*offset)) > self.params["FENCE_RADIUS"]:
                return True
        return super().fence_breached()

    def on_fault(self, fault: Fault, on: bool) -> None:
        if fault is Fault.GPS and not on:
            self._ekf_failsafe = False
        if fault is Fault.RC and not on and self._rc_failsafe:
            self._rc_failsafe = False
            self.say(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
        if fault in (Fault.BATTERY_LOW, Fault.BATTERY_CRITICAL) and on:
            # a sagging pack reads below the level at once
            self.params.set("SIM_BATT_VOLTAGE", self.battery.voltage_v, persist=False)

    def _failsafe_action(self, action: str, why: str) -> None:
        """Copter's do_failsafe_action: RTL needs a position estimate, else it lands."""
        positioned = self.ekf_uses_gps() and self.gps_ok()
        mode = {"rtl": RTL if positioned else LAND, "land": LAND, "brake": BRAKE}[action]
        if mode == BRAKE and not positioned:
            mode = LAND
        self.failsafe_active = True
        if self.custom_mode != mode:
            self.set_mode(mode)
            self.say(mavlink.MAV_SEVERITY_WARNING, f"{why}: changed to {self.mode.name} Mode")
        self.heartbeat_due = True

    def _check_vehicle_faults(self) -> None:
        flying = self.armed and not self.landed
        # EKF: without GPS the variances grow past FS_EKF_THRESH within about a second
        if self.faults.age_s(Fault.GPS, self.t_s) >= 1.0 and not self._ekf_failsafe:
            self._ekf_failsafe = True
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "EKF variance")
            ekf_action = self.params.int("FS_EKF_ACTION")
            if flying and (self.custom_mode in NEEDS_GPS or ekf_action == 3):
                self._failsafe_action("land", "EKF Failsafe")
        # battery: below the level for BATT_LOW_TIMER
        voltage = self.battery_voltage_v()
        for level, name, act in (
            (1, "BATT_LOW_VOLT", "BATT_FS_LOW_ACT"),
            (2, "BATT_CRT_VOLT", "BATT_FS_CRT_ACT"),
        ):
            threshold = self.params[name]
            if threshold <= 0.0 or voltage >= threshold:
                self._battery_below_since.pop(level, None)
                continue
            since = self._battery_below_since.setdefault(level, self.t_s)
            if self._battery_failsafe >= level or self.t_s - since < self.params["BATT_LOW_TIMER"]:
                continue
            self._battery_failsafe = level
            kind = "low" if level == 1 else "critical"
            severity = mavlink.MAV_SEVERITY_WARNING if level == 1 else mavlink.MAV_SEVERITY_CRITICAL
            used = self.battery.consumed_mah
            self.say(severity, f"Battery 1 is {kind} {voltage:.2f}V used {used:.0f} mAh")
            action = BATT_FS_ACTIONS.get(self.params.int(act))
            if flying and action is not None:
                self._failsafe_action(action, "Battery failsafe")
        # RC: no pulses (or the failsafe throttle) -> FS_THR_ENABLE
        if self.faults.age_s(Fault.RC, self.t_s) >= RC_FS_TIMEOUT_S and not self._rc_failsafe:
            self._rc_failsafe = True
            self.say(mavlink.MAV_SEVERITY_WARNING, "Radio Failsafe")
            action = THR_FS_ACTIONS.get(self.params.int("FS_THR_ENABLE"))
            if flying and action is not None:
                self._failsafe_action(action, "Radio Failsafe")
        # the fence
        breached = self.fence_breached()
        if breached and not self._fence_breached and self.armed:
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "Geofence Breach")
            action = FENCE_ACTIONS.get(self.params.int("FENCE_ACTION"))
            if flying and action is not None:
                self._failsafe_action(action, "Fence")
        self._fence_breached = breached

    # --- the GCS failsafe -----------------------------------------------------------------

    def on_peer_heartbeat(self, system_id: int, component_id: int) -> None:
        if system_id == self.params.int("MAV_GCS_SYSID"):
            self.gcs_last_seen_t_s = self.t_s

    def check_failsafes(self) -> None:
        self._check_vehicle_faults()
        if self.t_s < self._next_gcs_check_t_s:
            return
        self._next_gcs_check_t_s = self.t_s + GCS_FAILSAFE_CHECK_PERIOD_S
        enable = self.params.int("FS_GCS_ENABLE")
        if enable == 0 or self.gcs_last_seen_t_s is None:
            return
        if self.t_s - self.gcs_last_seen_t_s < self.params["FS_GCS_TIMEOUT"]:
            if self.failsafe_gcs:
                self.failsafe_gcs = False
                self.say(mavlink.MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")
            return
        if self.failsafe_gcs:
            return
        self.failsafe_gcs = True
        if self.armed:
            self._gcs_failsafe_event(enable)

    def _gcs_failsafe_event(self, enable: int) -> None:
        options = self.params.int("FS_OPTIONS")
        kind = self.mode.kind
        warn = mavlink.MAV_SEVERITY_WARNING
        if self.landed:
            self.say(warn, "GCS Failsafe - Disarming")
            self.disarm(force=True)
        elif kind is ModeKind.LAND and options & FS_OPTION_CONTINUE_IF_LANDING:
            self.say(warn, "GCS Failsafe - Continuing Landing")
        elif self.custom_mode == AUTO and options & FS_OPTION_GCS_CONTINUE_IF_AUTO:
            self.say(warn, "GCS Failsafe - Continuing Auto Mode")
        elif (
            kind in (ModeKind.MANUAL, ModeKind.ALT_HOLD, ModeKind.POSITION)
            and options & FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL
        ):
            self.say(warn, "GCS Failsafe - Continuing Pilot Control")
        else:
            # GUIDED and GUIDED_NOGPS are autopilot modes: the action applies
            self.say(warn, "GCS Failsafe")
            positioned = self.ekf_uses_gps()
            if enable == 7 and positioned:
                self.set_mode(BRAKE)
            elif enable in (1, 2, 3, 6) and positioned:
                self.set_mode(RTL)  # SmartRTL and DO_LAND_START are not simulated: RTL
            else:
                self.set_mode(LAND)  # 4, 5, and any action without a position estimate
        self.heartbeat_due = True

    def override_behaviour(self, behaviour: Behaviour) -> Behaviour:
        if behaviour is Behaviour.EXTERNAL:
            if self.guided_takeoff:
                return Behaviour.TAKEOFF
            if self.landed and not self._external_wants_lift():
                return Behaviour.IDLE
        return behaviour

    def _external_wants_lift(self) -> bool:
        sp = self.setpoint
        if sp.kind in (SetpointKind.ATTITUDE, SetpointKind.RATES):
            if self.setpoint_age_s() > self.params["GUID_TIMEOUT"]:
                return False
            if sp.climb_rate_mps is not None:
                return sp.climb_rate_mps > 0.0
            return (sp.thrust_n or 0.0) > self.thrust_min_n
        # position and velocity targets never lift a landed vehicle: GUIDED needs
        # MAV_CMD_NAV_TAKEOFF first (ModeGuided::pos_control_run)
        return False

    def on_takeoff_complete(self) -> None:
        self.guided_takeoff = False
        self.navigator.hold_position_enu_m = self.estimate.position_enu_m.copy()
        self.navigator.hold_position_enu_m[2] = self.navigator.takeoff_target_z_m
        self.setpoint = ExternalSetpoint(received_t_s=self.setpoint.received_t_s)

    def pump_flow_demand_lpm(self) -> float:
        p = self.params
        if not (self.sprayer_running and p.int("SPRAY_ENABLE")):
            return 0.0
        speed = float(np.linalg.norm(self.estimate.velocity_enu_mps[:2]))
        if speed < p["SPRAY_SPEED_MIN"] / 100.0:
            return 0.0
        percent = min(100.0, max(p["SPRAY_PUMP_RATE"] * speed, p["SPRAY_PUMP_MIN"]))
        return percent / 100.0 * p["SIM_PUMP_MAX"]

    # --- setpoints ------------------------------------------------------------------------

    def set_attitude_target(
        self,
        q_body_to_enu: np.ndarray | None,
        rates_flu_radps: np.ndarray | None,
        thrust: float | None,
        thrust_body_z: float | None = None,
    ) -> bool:
        """SET_ATTITUDE_TARGET (ENU/FLU; None = ignored), ArduCopter's rules."""
        if self.mode.kind is not ModeKind.EXTERNAL:
            self.counters.count("attitude_target_not_guided")
            return False
        if thrust is None:
            # throttle ignored: ArduCopter re-initialises guided (back to position hold)
            self.counters.count("attitude_target_throttle_ignored")
            self.navigator.hold_position_enu_m = self.estimate.position_enu_m.copy()
            self.setpoint = ExternalSetpoint(received_t_s=self.t_s)
            return False
        if not math.isfinite(thrust):
            self.counters.count("attitude_target_nan_thrust")
            return False
        if q_body_to_enu is not None:
            norm = float(np.linalg.norm(q_body_to_enu))
            if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
                self.counters.count("attitude_target_bad_quaternion")
                return False
        else:
            q_body_to_enu = self.estimate.q_body_to_enu.copy()
        if rates_flu_radps is not None:
            rates_flu_radps = np.asarray(rates_flu_radps, dtype=float)
            if np.all(np.isnan(rates_flu_radps)):
                rates_flu_radps = None
            elif np.any(np.isnan(rates_flu_radps)):
                # GCS_Mavlink: body rates are all three or none; a partial set is
                # ill-defined and re-initialises guided (back to position hold)
                self.counters.count("attitude_target_rates_ill_defined")
                self.navigator.hold_position_enu_m = self.estimate.position_enu_m.copy()
                self.setpoint = ExternalSetpoint(received_t_s=self.t_s)
                return False
            elif not (
                np.all(np.isfinite(rates_flu_radps)) and np.all(np.abs(rates_flu_radps) < 50.0)
            ):
                self.counters.count("attitude_target_bad_rates")
                return False
        q_body_to_enu, _ = clamp_lean(q_body_to_enu, math.radians(self.params["ANGLE_MAX"] / 100))
        thrust = min(1.0, max(-1.0, thrust))
        sp = ExternalSetpoint(
            kind=SetpointKind.ATTITUDE,
            received_t_s=self.t_s,
            q_body_to_enu=q_body_to_enu,
            rates_flu_radps=rates_flu_radps,
        )
        if self.params.int("GUID_OPTIONS") & GUID_OPTION_THRUST:
            sp.thrust_n = max(0.0, thrust) * self.thrust_max_n
        else:
            sp.climb_rate_mps = self.climb_rate_from_thrust(thrust)
        self.setpoint = sp
        self.guided_takeoff = False
        return True

    def climb_rate_from_thrust(self, thrust: float) -> float:
        """0.5 holds altitude; 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN."""
        thrust = min(1.0, max(0.0, thrust))
        if thrust >= 0.5:
            return (thrust - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] / 100.0
        return (thrust - 0.5) * 2.0 * self.params["WPNAV_SPEED_DN"] / 100.0

    def set_position_target(
        self,
        position_enu_m: np.ndarray | None,
        velocity_enu_mps: np.ndarray | None,
        accel_enu_mps2: np.ndarray | None,
        yaw_rad: float | None,
        yaw_rate_radps: float | None,
    ) -> bool:
        if self.custom_mode != GUIDED:
            self.counters.count("position_target_not_guided")
            return False
        values = [v for v in (position_enu_m, velocity_enu_mps, accel_enu_mps2) if v is not None]
        if not values or not all(np.all(np.isfinite(v)) for v in values):
            self.counters.count("position_target_invalid")
            return False
        if not within_setpoint_limits(position_enu_m, velocity_enu_mps, accel_enu_mps2):
            self.counters.count("position_target_out_of_range")
            return False
        self.setpoint = ExternalSetpoint(
            kind=SetpointKind.POSITION if position_enu_m is not None else SetpointKind.VELOCITY,
            received_t_s=self.t_s,
            position_enu_m=position_enu_m,
            velocity_enu_mps=velocity_enu_mps,
            accel_enu_mps2=accel_enu_mps2,
            yaw_rad=yaw_rad if yaw_rad is not None and math.isfinite(yaw_rad) else None,
            yaw_rate_radps=yaw_rate_radps
            if yaw_rate_radps is not None and math.isfinite(yaw_rate_radps)
            else None,
        )
        if not self.landed:  # a take-off in progress ends once off the ground
            self.guided_takeoff = False
        return True

    def attitude_thrust_from_setpoint(
        self, dt_s: float, estimate: Estimate, sp: ExternalSetpoint
    ) -> OuterLoopOutput:
        if self.setpoint_age_s() > self.params["GUID_TIMEOUT"]:
            # GUID_TIMEOUT: level, no yaw rate, climb rate 0 - ArduCopter's position
            # controller holds the altitude where it timed out; nothing holds the position
            if self.guided_timeout_z_m is None:
                self.guided_timeout_z_m = float(estimate.position_enu_m[2])
            level = quat_from_euler(0.0, 0.0, estimate.yaw_rad)
            position_sp = estimate.position_enu_m.copy()
            position_sp[2] = self.guided_timeout_z_m
            force = self.navigator.position_force(dt_s, estimate, position_sp, np.zeros(3))
            return level, float(force[2]), None, 0.0
        self.guided_timeout_z_m = None
        q_sp = sp.q_body_to_enu
        assert q_sp is not None  # GUIDED's attitude setpoints always carry one (clamp_lean)
        if sp.climb_rate_mps is not None:
            thrust = self.climb_rate_thrust_n(dt_s, estimate, sp.climb_rate_mps, q_sp)
        else:
            thrust = sp.thrust_n or 0.0
        if sp.rates_flu_radps is not None:
            rate_sp = self.attitude_ctrl.update(estimate.q_body_to_enu, q_sp, 0.0)
            return q_sp, thrust, rate_sp + sp.rates_flu_radps, 0.0
        return q_sp, thrust, None, 0.0

    def reposition(self, target_enu_m: np.ndarray) -> int:
        if self.custom_mode != GUIDED:
            return MavResult.FAILED
        self.setpoint = ExternalSetpoint(
            kind=SetpointKind.POSITION,
            received_t_s=self.t_s,
            position_enu_m=np.asarray(target_enu_m, dtype=float).copy(),
        )
        return MavResult.ACCEPTED

    # --- commands ------------------------------------------------------------------------

    def handle_command(self, command: int, p: tuple[float, ...]) -> int:
        R = mavlink
        if command == R.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
            if p[0] > 0.5:
                if self.mode.kind in (ModeKind.LAND, ModeKind.RTL) and not force:
                    self.say(R.MAV_SEVERITY_CRITICAL, f"Arm: Mode not armable ({self.mode.name})")
                    return MavResult.FAILED
                if self.failsafe_gcs and not force:
                    self.say(R.MAV_SEVERITY_CRITICAL, "PreArm: GCS failsafe on")
                    return MavResult.FAILED
                ok, why = self.arm(force)
                if not ok:
                    self.say(R.MAV_SEVERITY_CRITICAL, f"PreArm: {why}")
                    return MavResult.FAILED
                return MavResult.ACCEPTED
            ok, _ = self.disarm(force)
            return MavResult.ACCEPTED if ok else MavResult.FAILED
        if command == R.MAV_CMD_DO_SET_MODE:
            mode = int(p[1]) if math.isfinite(p[1]) else -1
            if mode not in self.modes:
                return MavResult.FAILED
            if mode == LOITER and not self.ekf_uses_gps():
                return MavResult.FAILED
            self.set_mode(mode)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_NAV_TAKEOFF:
            if self.custom_mode != GUIDED or not self.armed or not self.landed:
                return MavResult.FAILED
            altitude = p[6] if math.isfinite(p[6]) else 0.0
            if altitude <= 0.0:
                return MavResult.FAILED
            self.navigator.takeoff_target_z_m = self.home_enu_m[2] + altitude
            self.navigator.hold_position_enu_m = self.estimate.position_enu_m.copy()
            self.guided_takeoff = True
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_NAV_LAND:
            self.set_mode(LAND)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_mode(RTL)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                self.terminate()
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_DO_SPRAYER:
            if not self.params.int("SPRAY_ENABLE"):
                return MavResult.FAILED
            self.sprayer_running = p[0] > 0.5
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED
