"""PX4 personality (v1.16-like): modes in custom_mode bits, normalised thrust,
offboard stream rules and COM_OF_LOSS_T / COM_OBL_RC_ACT failsafe."""

from __future__ import annotations

import math

import numpy as np

from offboard.mavlink import MAVLINK_MSG_ID_FUEL_STATUS
from offboard.mavlink import mavlink_dialect as mavlink
from offboard.mavlink.modes import (
    Px4AutoSubMode,
    Px4MainMode,
    px4_custom_mode,
    px4_mode_name,
)
from vehicle_mock.autopilot.base import Autopilot
from vehicle_mock.autopilot.cascade import CascadeGains
from vehicle_mock.autopilot.faults import Fault
from vehicle_mock.autopilot.navigator import OuterLoopOutput
from vehicle_mock.autopilot.parameter_table import INT32, REAL32, ParameterStore, ParamSpec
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

Main = Px4MainMode
Sub = Px4AutoSubMode

_MANUAL_INPUT = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_MANUAL = _MANUAL_INPUT | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)

OFFBOARD = px4_custom_mode(Main.OFFBOARD)
HOLD = px4_custom_mode(Main.AUTO, Sub.LOITER)
POSCTL = px4_custom_mode(Main.POSCTL)
ALTCTL = px4_custom_mode(Main.ALTCTL)
STABILIZED = px4_custom_mode(Main.STABILIZED)
TAKEOFF = px4_custom_mode(Main.AUTO, Sub.TAKEOFF)
LAND = px4_custom_mode(Main.AUTO, Sub.LAND)
RTL = px4_custom_mode(Main.AUTO, Sub.RTL)


def _mode(custom_mode: int, kind: ModeKind, base_mode_flags: int) -> tuple[int, ModeInfo]:
    return custom_mode, ModeInfo(px4_mode_name(custom_mode), kind, base_mode_flags)


# the modes the mock flies (names from the shared mode map: OFFBOARD, AUTO.LOITER, ...)
PX4_MODES = dict(
    [
        _mode(px4_custom_mode(Main.MANUAL), ModeKind.MANUAL, _MANUAL),
        _mode(ALTCTL, ModeKind.ALT_HOLD, _MANUAL),
        _mode(POSCTL, ModeKind.POSITION, _MANUAL | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED),
        _mode(
            px4_custom_mode(Main.ACRO), ModeKind.MANUAL, mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        ),
        _mode(STABILIZED, ModeKind.MANUAL, _MANUAL),
        _mode(OFFBOARD, ModeKind.EXTERNAL, _AUTO),
        _mode(px4_custom_mode(Main.AUTO, Sub.READY), ModeKind.HOLD, _AUTO),
        _mode(TAKEOFF, ModeKind.TAKEOFF, _AUTO),
        _mode(HOLD, ModeKind.HOLD, _AUTO),
        _mode(RTL, ModeKind.RTL, _AUTO),
        _mode(LAND, ModeKind.LAND, _AUTO),
    ]
)

# COM_OBL_RC_ACT: what follows an offboard loss
OBL_ACTIONS = {
    0: POSCTL,
    1: ALTCTL,
    2: STABILIZED,
    3: RTL,
    4: LAND,
    5: HOLD,
}
OBL_TERMINATE, OBL_DISARM = 6, 7
# GF_ACTION: the mode a geofence breach switches to (1 warns, 4 terminates)
GF_ACTIONS = {2: HOLD, 3: RTL, 5: LAND}
# battery warning level -> what commander says (v1.16's events)
BATTERY_WARNINGS = {
    1: (mavlink.MAV_SEVERITY_WARNING, "Low battery level, return advised"),
    2: (mavlink.MAV_SEVERITY_CRITICAL, "Critical battery level, land now"),
    3: (mavlink.MAV_SEVERITY_EMERGENCY, "Emergency battery level, land immediately"),
}

FORCE_MAGIC = 21196

# stream rates (Hz) per MAVLink instance mode, after mavlink_main.cpp
_M = mavlink
PX4_STREAM_RATES_HZ = {
    "onboard": {
        _M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        _M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
        _M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        _M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        # PX4 v1.16 SITL's onboard link: LOCAL_POSITION_NED 30 Hz, BATTERY_STATUS 0.5 Hz
        # (tests/vehicle_mock/firmware/test_differential.py)
        _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
        _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        MAVLINK_MSG_ID_FUEL_STATUS: 1.0,
    },
    "normal": {
        _M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        _M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        _M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        _M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
        _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
        _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        MAVLINK_MSG_ID_FUEL_STATUS: 1.0,
    },
}

_D = CascadeGains()


def px4_param_specs(
    hover_fraction: float,
    tank_capacity_l: float,
    pump_max_lpm: float,
    battery_capacity_mah: float,
    cells: int,
    sysid: int,
) -> list[ParamSpec]:
    return [
        ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout s"),
        ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss action"),
        ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing s"),
        ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0, "auto-disarm before takeoff s"),
        ParamSpec("MPC_THR_HOVER", REAL32, round(hover_fraction, 4), 0.1, 0.8, "hover thrust"),
        ParamSpec("MPC_THR_MIN", REAL32, 0.12, 0.05, 0.5),
        ParamSpec("MPC_THR_MAX", REAL32, 1.0, 0.5, 1.0),
        ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 80.0, "takeoff altitude m"),
        ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 0.1, 5.0),
        ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.1, 3.0),
        ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, 1.0, 20.0),
        ParamSpec("RTL_RETURN_ALT", REAL32, 60.0, 0.0, 150.0),
        ParamSpec("MPC_XY_P", REAL32, _D.xy_p, 0.0, 2.0),
        ParamSpec("MPC_XY_VEL_P_ACC", REAL32, _D.xy_vel_p, 0.0, 10.0),
        ParamSpec("MPC_XY_VEL_I_ACC", REAL32, _D.xy_vel_i, 0.0, 10.0),
        ParamSpec("MPC_XY_VEL_D_ACC", REAL32, _D.xy_vel_d, 0.0, 10.0),
        ParamSpec("MPC_Z_P", REAL32, _D.z_p, 0.0, 2.0),
        ParamSpec("MPC_Z_VEL_P_ACC", REAL32, _D.z_vel_p, 0.0, 15.0),
        ParamSpec("MPC_Z_VEL_I_ACC", REAL32, _D.z_vel_i, 0.0, 15.0),
        ParamSpec("MPC_XY_VEL_MAX", REAL32, _D.xy_vel_max_mps, 0.0, 20.0),
        ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, _D.z_vel_max_up_mps, 0.5, 8.0),
        ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, _D.z_vel_max_down_mps, 0.5, 4.0),
        ParamSpec("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "deg"),
        ParamSpec("MC_ROLL_P", REAL32, _D.roll_p, 0.0, 12.0),
        ParamSpec("MC_PITCH_P", REAL32, _D.pitch_p, 0.0, 12.0),
        ParamSpec("MC_YAW_P", REAL32, _D.yaw_p, 0.0, 5.0),
        ParamSpec("MC_ROLLRATE_P", REAL32, _D.roll_rate_p, 0.01, 0.5),
        ParamSpec("MC_ROLLRATE_I", REAL32, _D.roll_rate_i, 0.0, 1.0),
        ParamSpec("MC_ROLLRATE_D", REAL32, _D.roll_rate_d, 0.0, 0.01),
        ParamSpec("MC_PITCHRATE_P", REAL32, _D.pitch_rate_p, 0.01, 0.6),
        ParamSpec("MC_PITCHRATE_I", REAL32, _D.pitch_rate_i, 0.0, 1.0),
        ParamSpec("MC_PITCHRATE_D", REAL32, _D.pitch_rate_d, 0.0, 0.01),
        ParamSpec("MC_YAWRATE_P", REAL32, _D.yaw_rate_p, 0.0, 0.6),
        ParamSpec("MC_YAWRATE_I", REAL32, _D.yaw_rate_i, 0.0, 0.6),
        ParamSpec("MAV_SYS_ID", INT32, sysid, 1, 250),
        ParamSpec("SYS_AUTOSTART", INT32, 10040, 0, 9999999),
        ParamSpec("BAT1_CAPACITY", REAL32, battery_capacity_mah, -1.0, 1e6),
        ParamSpec("BAT1_N_CELLS", INT32, cells, 1, 24),
        # mock-specific (PX4 has no sprayer module): which DO_SET_ACTUATOR slot drives
        # the pump, the pump's full-scale flow, the tank capacity
        ParamSpec("SIM_PUMP_ACT", INT32, 1, 1, 6, "DO_SET_ACTUATOR index of the pump"),
        ParamSpec("SIM_PUMP_MAX", REAL32, pump_max_lpm, 0.0, 100.0, "L/min at actuator 1"),
        ParamSpec("SIM_TANK_CAP", REAL32, tank_capacity_l, 0.0, 1000.0, "L"),
        # the vehicle's own faults and failsafes (v1.16 defaults; rcS sets SYS_FAILURE_EN
        # 1 in SITL)
        ParamSpec("SYS_FAILURE_EN", INT32, 1, 0, 1, "MAV_CMD_INJECT_FAILURE accepted"),
        ParamSpec("COM_LOW_BAT_ACT", INT32, 0, 0, 3, "0 warn, 2 land, 3 return/land"),
        ParamSpec("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.5),
        ParamSpec("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.5),
        ParamSpec("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.5),
        ParamSpec("EKF2_NOAID_TOUT", INT32, 5_000_000, 500_000, 10_000_000, "us"),
        ParamSpec("GF_ACTION", INT32, 2, 0, 5, "0 none, 1 warn, 2 hold, 3 return, 4 term, 5 land"),
        ParamSpec("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "m from home, 0: off"),
    ]


class Px4Autopilot(Autopilot):
    autopilot_type = mavlink.MAV_AUTOPILOT_PX4
    name = "px4"
    modes = PX4_MODES
    protocol_capabilities = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    flight_sw_version = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0 official
    heartbeat_interval_settable = False  # PX4 refuses to change the heartbeat rate
    # the deprecated REQUEST_DATA_STREAM is ignored (no groups)

    def __init__(
        self,
        plant: QuadrotorPlant,
        params: ParameterStore,
        profile: MockProfile,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.stream_started_t_s = -math.inf
        self.last_proof_of_life_t_s = -math.inf
        self.no_rc_descend = False
        self._battery_level = 0  # 0 none, 1 low, 2 critical, 3 emergency (warned)
        self._navigation_failsafe = False
        self._fence_breached = False
        super().__init__(plant, params, profile, rng)

    # --- hooks ------------------------------------------------------------------------

    def boot_mode(self) -> int:
        return HOLD

    def default_stream_rates_hz(self, link_mode: str) -> dict[int, float]:
        return PX4_STREAM_RATES_HZ[link_mode]

    def hover_thrust_fraction(self) -> float:
        return self.params["MPC_THR_HOVER"]

    def prearm_delay_s(self) -> float:
        return self.profile.px4.prearm_delay_s

    def attitude_response_settings(self) -> AttitudeResponseSettings:
        return self.profile.px4.attitude_response

    def cascade_gains(self) -> CascadeGains:
        p = self.params
        return CascadeGains(
            xy_p=p["MPC_XY_P"],
            xy_vel_p=p["MPC_XY_VEL_P_ACC"],
            xy_vel_i=p["MPC_XY_VEL_I_ACC"],
            xy_vel_d=p["MPC_XY_VEL_D_ACC"],
            z_p=p["MPC_Z_P"],
            z_vel_p=p["MPC_Z_VEL_P_ACC"],
            z_vel_i=p["MPC_Z_VEL_I_ACC"],
            xy_vel_max_mps=max(p["MPC_XY_VEL_MAX"], 0.1),
            z_vel_max_up_mps=p["MPC_Z_VEL_MAX_UP"],
            z_vel_max_down_mps=p["MPC_Z_VEL_MAX_DN"],
            tilt_max_rad=math.radians(p["MPC_TILTMAX_AIR"]),
            hover_thrust=p["MPC_THR_HOVER"],
            thrust_min=p["MPC_THR_MIN"],
            thrust_max=p["MPC_THR_MAX"],
            roll_p=p["MC_ROLL_P"],
            pitch_p=p["MC_PITCH_P"],
            yaw_p=p["MC_YAW_P"],
            roll_rate_p=p["MC_ROLLRATE_P"],
            roll_rate_i=p["MC_ROLLRATE_I"],
            roll_rate_d=p["MC_ROLLRATE_D"],
            pitch_rate_p=p["MC_PITCHRATE_P"],
            pitch_rate_i=p["MC_PITCHRATE_I"],
            pitch_rate_d=p["MC_PITCHRATE_D"],
            yaw_rate_p=p["MC_YAWRATE_P"],
            yaw_rate_i=p["MC_YAWRATE_I"],
        )

    def land_speed_mps(self) -> float:
        return self.params["MPC_LAND_SPEED"]

    def takeoff_climb_speed_mps(self) -> float:
        return self.params["MPC_TKO_SPEED"]

    def rtl_altitude_m(self) -> float:
        return self.params["RTL_RETURN_ALT"]

    def cruise_speed_mps(self) -> float:
        return self.params["MPC_XY_CRUISE"]

    def auto_disarm_delay_s(self) -> float | None:
        return self.params["COM_DISARM_LAND"]

    def preflight_disarm_delay_s(self) -> float | None:
        return self.params["COM_DISARM_PRFLT"]

    def pump_runs_disarmed(self) -> bool:
        return True  # an actuator-set output is not tied to the motors' arming

    def override_behaviour(self, behaviour: Behaviour) -> Behaviour:
        # No RC on a simulator: a manual mode (reached only by failsafe) really runs an
        # emergency descent while HEARTBEAT shows the mode (COM_OBL_RC_ACT 0..2).
        if self.mode.kind in (ModeKind.MANUAL, ModeKind.ALT_HOLD, ModeKind.POSITION):
            return Behaviour.LAND
        return behaviour

    # --- offboard stream ----------------------------------------------------------------

    def note_setpoint(self, proof_of_life: bool) -> None:
        """A setpoint arrived (sim time now); only thrust-bearing ones prove life."""
        if not proof_of_life:
            return
        if self.t_s - self.last_proof_of_life_t_s > 0.5:  # below 2 Hz: a new stream
            self.stream_started_t_s = self.t_s
        self.last_proof_of_life_t_s = self.t_s

    def offboard_stream_ok(self) -> bool:
        recent = self.t_s - self.last_proof_of_life_t_s <= min(self.params["COM_OF_LOSS_T"], 0.5)
        long_enough = self.t_s - self.stream_started_t_s >= self.profile.px4.offboard_stream_min_s
        return recent and long_enough

    # --- the vehicle's own faults ----------------------------------------------------

    def battery_thresholds(self) -> tuple[float, float, float]:
        p = self.params
        return p["BAT_LOW_THR"], p["BAT_CRIT_THR"], p["BAT_EMERGEN_THR"]

    def fence_enabled(self) -> bool:
        return self.params["GF_MAX_HOR_DIST"] > 0.0 or super().fence_enabled()

    def fence_breached(self) -> bool:
        limit = self.params["GF_MAX_HOR_DIST"]
        if limit > 0.0 and self.armed:
            offset = self.estimate.position_enu_m[:2] - self.home_enu_m[:2]
            if float(np.hypot(*offset)) > limit:
                return True
        return super().fence_breached()

    def on_fault(self, fault: Fault, on: bool) -> None:
        if fault is Fault.GPS:
            # ekf2 dead-reckons until EKF2_NOAID_TOUT, then has no horizontal position.
            # On v1.16 SITL nothing shows before that (SYS_STATUS keeps its GPS bit, no
            # STATUSTEXT; "GNSS data fusion stopped" is an event only): then the
            # ESTIMATOR_STATUS flags drop velocity and horizontal position
            # (831 -> 805, benchmarks/firmware_faults.py)
            self._navigation_failsafe = False

    def reports_gps_health(self) -> bool:
        return False

    def horizontal_position_valid(self) -> bool:
        timeout_s = self.params["EKF2_NOAID_TOUT"] * 1e-6
        return self.faults.age_s(Fault.GPS, self.t_s) < timeout_s

    def estimator_flags(self) -> int:
        m = mavlink
        flags = (
            m.ESTIMATOR_ATTITUDE
            | m.ESTIMATOR_VELOCITY_VERT
            | m.ESTIMATOR_POS_VERT_ABS
            | m.ESTIMATOR_PRED_POS_HORIZ_REL
            | m.ESTIMATOR_PRED_POS_HORIZ_ABS
        )
        if self.horizontal_position_valid():
            flags |= (
                m.ESTIMATOR_VELOCITY_HORIZ | m.ESTIMATOR_POS_HORIZ_REL | m.ESTIMATOR_POS_HORIZ_ABS
            )
        return int(flags)

    def _failsafe_to(self, custom_mode: int, why: str) -> None:
        """Commander's failsafe: the mode, and the message it sends."""
        self.failsafe_active = True
        self.say(
            mavlink.MAV_SEVERITY_CRITICAL,
            f"Failsafe activated: {why}, switching to {px4_mode_name(custom_mode)}",
        )
        self.set_mode(custom_mode)
        self.heartbeat_due = True

    def _check_vehicle_faults(self) -> None:
        # battery: the warning level rises only (a pack does not recover in flight)
        charge = self.battery_charge_state()
        level = max(0, charge - int(mavlink.MAV_BATTERY_CHARGE_STATE_OK))
        if level > self._battery_level:
            self._battery_level = level
            severity, text = BATTERY_WARNINGS[level]
            self.say(severity, text)
            action = self.params.int("COM_LOW_BAT_ACT")
            if self.armed and not self.landed and level >= 2 and action in (2, 3):
                # 2: land at critical; 3: return at critical, land at emergency
                target = RTL if action == 3 and level == 2 else LAND
                if self.custom_mode != target:
                    self._failsafe_to(target, "low battery")
        # GPS: once the dead reckoning has timed out a mode that needs a position lands
        # (COM_POSCTL_NAVL); OFFBOARD with attitude setpoints needs none
        position_setpoints = self.custom_mode == OFFBOARD and self.setpoint.kind in (
            SetpointKind.POSITION,
            SetpointKind.VELOCITY,
        )
        needs_position = (
            self.mode.kind in (ModeKind.HOLD, ModeKind.POSITION, ModeKind.RTL) or position_setpoints
        )
        if (
            not self.horizontal_position_valid()
            and not self._navigation_failsafe
            and self.armed
            and needs_position
        ):
            self._navigation_failsafe = True
            self._failsafe_to(LAND, "no valid position estimate")
        # the geofence (GF_ACTION)
        breached = self.fence_breached()
        if breached and not self._fence_breached and self.armed:
            self.say(
                mavlink.MAV_SEVERITY_CRITICAL,
                "Geofence violation: exceeding maximum distance to Home",
            )
            fence_mode = GF_ACTIONS.get(self.params.int("GF_ACTION"))
            if fence_mode is not None and self.custom_mode != fence_mode:
                self._failsafe_to(fence_mode, "geofence breached")
            elif self.params.int("GF_ACTION") == 4:
                self.terminate()
        self._fence_breached = breached

    def _inject_failure(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_INJECT_FAILURE (420): what v1.16's simulator side honours."""
        R = mavlink
        if self.params.int("SYS_FAILURE_EN") != 1:
            self.say(R.MAV_SEVERITY_WARNING, "Failure injection disabled")
            return MavResult.DENIED
        unit = int(p[0]) if math.isfinite(p[0]) else -1
        kind = int(p[1]) if math.isfinite(p[1]) else -1
        if kind not in (R.FAILURE_TYPE_OK, R.FAILURE_TYPE_OFF):
            return MavResult.UNSUPPORTED
        off = kind == R.FAILURE_TYPE_OFF
        if unit == R.FAILURE_UNIT_SENSOR_GPS:
            self.inject(Fault.GPS, off)
            return MavResult.ACCEPTED
        if unit == R.FAILURE_UNIT_SYSTEM_BATTERY:
            # battery_simulator: "off" forces the empty-cell voltage
            if off:
                self.battery.force_remaining(0.0)
            return MavResult.ACCEPTED
        if unit == R.FAILURE_UNIT_SYSTEM_MOTOR:
            # v1.16 only edits the esc_status the failure detector reads: the output is
            # not cut (cut a rotor in the plant instead: Autopilot.inject("motor"))
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def check_failsafes(self) -> None:
        self._check_vehicle_faults()
        if self.custom_mode != OFFBOARD or not self.armed:
            return
        if self.t_s - self.last_proof_of_life_t_s > self.params["COM_OF_LOSS_T"]:
            self.failsafe_active = True
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated: offboard signal lost")
            action = self.params.int("COM_OBL_RC_ACT")
            if action == OBL_TERMINATE:
                self.terminate()
            elif action == OBL_DISARM:
                self.disarm(force=True)
                self.set_mode(HOLD)
            else:
                self.set_mode(OBL_ACTIONS.get(action, POSCTL))
            self.heartbeat_due = True

    # --- setpoints ------------------------------------------------------------------------

    def set_attitude_target(
        self,
        q_body_to_enu: np.ndarray | None,
        rates_flu_radps: np.ndarray | None,
        thrust: float | None,
        thrust_body_z: float | None = None,
    ) -> bool:
        """SET_ATTITUDE_TARGET, already in ENU/FLU; None marks an ignored field.

        PX4 stamps it on receipt; a non-finite field rejects the message; a non-unit
        quaternion is normalised; thrust is clamped to 0..1.
        """
        if thrust_body_z is not None:
            thrust = -thrust_body_z  # THRUST_BODY_SET: FRD z, up is negative
        if thrust is not None and not math.isfinite(thrust):
            self.counters.count("attitude_target_nan_thrust")
            return False
        if q_body_to_enu is not None:
            q_body_to_enu = np.asarray(q_body_to_enu, dtype=float)
            # np.linalg.norm of a real vector, to the bit, without its dispatch
            norm = math.sqrt(float(q_body_to_enu.dot(q_body_to_enu)))
            if not math.isfinite(norm) or norm < 1e-3:
                self.counters.count("attitude_target_bad_quaternion")
                return False
            q_body_to_enu = q_body_to_enu / norm
        if rates_flu_radps is not None:
            rates_flu_radps = np.asarray(rates_flu_radps, dtype=float)
            given = [v for v in rates_flu_radps.tolist() if not math.isnan(v)]
            if not all(math.isfinite(v) and abs(v) < 50.0 for v in given):
                self.counters.count("attitude_target_bad_rates")
                return False
            if q_body_to_enu is not None:
                # mavlink_receiver: with an attitude, roll and pitch rates are dropped and
                # the yaw rate becomes the attitude setpoint's yaw_sp_move_rate (a yaw
                # feed-forward about world up); NaN when its ignore bit is set
                rates_flu_radps = np.array([math.nan, math.nan, rates_flu_radps[2]])
            elif math.isnan(rates_flu_radps[0]) or math.isnan(rates_flu_radps[1]):
                # a rates setpoint needs both roll and pitch rates
                self.counters.count("attitude_target_rates_ill_defined")
                return False
            else:
                rates_flu_radps = np.nan_to_num(rates_flu_radps, nan=0.0)
        if q_body_to_enu is None and rates_flu_radps is None:
            self.counters.count("attitude_target_nothing_set")
            return False
        self.note_setpoint(proof_of_life=thrust is not None)
        if thrust is None:
            return True  # PX4 keeps the previous setpoint: not proof of life
        sp = ExternalSetpoint(
            kind=SetpointKind.ATTITUDE if q_body_to_enu is not None else SetpointKind.RATES,
            received_t_s=self.t_s,
            q_body_to_enu=q_body_to_enu,
            rates_flu_radps=rates_flu_radps,
            thrust_n=min(max(float(thrust), 0.0), 1.0) * self.thrust_max_n,
        )
        self.setpoint = sp
        return True

    def set_position_target(
        self,
        position_enu_m: np.ndarray | None,
        velocity_enu_mps: np.ndarray | None,
        accel_enu_mps2: np.ndarray | None,
        yaw_rad: float | None,
        yaw_rate_radps: float | None,
    ) -> bool:
        values = [v for v in (position_enu_m, velocity_enu_mps, accel_enu_mps2) if v is not None]
        if not values:
            self.counters.count("position_target_nothing_set")
            return False
        if not all(np.all(np.isfinite(v)) for v in values):
            self.counters.count("position_target_non_finite")
            return False
        if not within_setpoint_limits(position_enu_m, velocity_enu_mps, accel_enu_mps2):
            self.counters.count("position_target_out_of_range")
            return False
        self.note_setpoint(proof_of_life=True)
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
        return True

    def attitude_thrust_from_setpoint(
        self, dt_s: float, estimate: Estimate, sp: ExternalSetpoint
    ) -> OuterLoopOutput:
        thrust = sp.thrust_n or 0.0
        q_sp = sp.q_body_to_enu
        if sp.kind is SetpointKind.RATES or q_sp is None:
            return estimate.q_body_to_enu, thrust, np.asarray(sp.rates_flu_radps), 0.0
        yaw_rate_ff = 0.0
        if sp.rates_flu_radps is not None and math.isfinite(sp.rates_flu_radps[2]):
            yaw_rate_ff = float(sp.rates_flu_radps[2])  # AttitudeControl: yawspeed feed-forward
        return q_sp, thrust, None, yaw_rate_ff

    def on_takeoff_complete(self) -> None:
        self.set_mode(HOLD)
        self.navigator.hold_position_enu_m[2] = self.navigator.takeoff_target_z_m

    # --- commands ------------------------------------------------------------------------

    def handle_command(self, command: int, p: tuple[float, ...]) -> int:
        """MAV_RESULT for a COMMAND_LONG/INT already addressed to us."""
        R = mavlink
        if command == R.MAV_CMD_COMPONENT_ARM_DISARM:
            force = round(p[1]) == FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] > 0.5:
                if self.custom_mode == OFFBOARD and not self.offboard_stream_ok() and not force:
                    self.say(R.MAV_SEVERITY_CRITICAL, "Arming denied: offboard signal lost")
                    return MavResult.TEMPORARILY_REJECTED
                ok, why = self.arm(force)
                if not ok:
                    self.say(R.MAV_SEVERITY_CRITICAL, f"Arming denied: {why}")
                    return MavResult.TEMPORARILY_REJECTED
                self.say(R.MAV_SEVERITY_INFO, "Armed by external command")
                return MavResult.ACCEPTED
            ok, why = self.disarm(force)
            if not ok:
                self.say(R.MAV_SEVERITY_CRITICAL, f"Disarming denied: {why}")
                return MavResult.TEMPORARILY_REJECTED
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_DO_SET_MODE:
            return self._do_set_mode(p)
        if command == R.MAV_CMD_NAV_TAKEOFF:
            # a mode change (PX4 accepts it disarmed too: the climb starts on arming)
            home_amsl = self.profile.home.altitude_amsl_m
            altitude = p[6] - home_amsl if math.isfinite(p[6]) else self.params["MIS_TAKEOFF_ALT"]
            self.navigator.takeoff_target_z_m = self.home_enu_m[2] + max(altitude, 1.0)
            self.set_mode(TAKEOFF)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_NAV_LAND:
            self.set_mode(LAND)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_mode(RTL)
            return MavResult.ACCEPTED
        if command == R.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5 and self.armed:
                self.terminate()
                return MavResult.ACCEPTED
            return MavResult.DENIED
        if command == R.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            # 0: nothing for the autopilot; a simulated reboot is not offered
            return MavResult.ACCEPTED if int(p[0]) == 0 else MavResult.DENIED
        if command == R.MAV_CMD_INJECT_FAILURE:
            return self._inject_failure(p)
        if command == R.MAV_CMD_DO_SET_ACTUATOR:
            index = self.params.int("SIM_PUMP_ACT") - 1
            value = p[index]
            if math.isfinite(value):
                value = max(-1.0, min(1.0, value))
                self.pump_cmd_lpm = max(0.0, value) * self.params["SIM_PUMP_MAX"]
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def reposition(self, target_enu_m: np.ndarray) -> int:
        self.set_mode(HOLD)
        self.navigator.hold_position_enu_m = np.asarray(target_enu_m, dtype=float).copy()
        return MavResult.ACCEPTED

    def _do_set_mode(self, p: tuple[float, ...]) -> int:
        R = mavlink
        base = int(p[0]) if math.isfinite(p[0]) else 0
        if not base & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.DENIED
        main = int(p[1]) if math.isfinite(p[1]) else 0
        sub = int(p[2]) if math.isfinite(p[2]) and main == Main.AUTO else 0
        if main == Main.AUTO and sub == 0:
            sub = Sub.LOITER
        if not (0 <= main <= 0xFF and 0 <= sub <= 0xFF):
            return MavResult.UNSUPPORTED  # no such custom_mode word
        custom = px4_custom_mode(main, sub)
        if custom not in self.modes:
            if main == Main.AUTO and sub == Sub.MISSION:
                self.say(R.MAV_SEVERITY_CRITICAL, "Mission mode denied: no valid mission")
                return MavResult.TEMPORARILY_REJECTED
            return MavResult.UNSUPPORTED
        kind = self.modes[custom].kind
        if kind in (ModeKind.MANUAL, ModeKind.ALT_HOLD, ModeKind.POSITION):
            self.say(R.MAV_SEVERITY_CRITICAL, "Switching to mode denied: no RC")
            return MavResult.TEMPORARILY_REJECTED
        if custom == OFFBOARD and not self.offboard_stream_ok():
            self.say(R.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return MavResult.TEMPORARILY_REJECTED
        if custom == TAKEOFF:
            self.navigator.takeoff_target_z_m = self.home_enu_m[2] + self.params["MIS_TAKEOFF_ALT"]
        self.failsafe_active = False
        self.set_mode(custom)
        return MavResult.ACCEPTED
