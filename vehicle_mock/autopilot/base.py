"""The autopilot core shared by both personalities (pure: no I/O, no clocks).

It owns the plant and runs, on simulated time, what a flight stack runs: a
noisy state estimate (``estimator``), the flight-mode state machine, arming with
pre-arm checks, the navigator (``navigator``: takeoff, hold, land, RTL, external
setpoints) over the position cascade, the attitude/rate inner loops (the
PX4-style classes of ``offboard.control`` with each stack's gains), stream-loss
failsafes, the landed detector (``landed``), the pump, and a propulsion battery
(``battery``). Personalities (``px4``, ``ardupilot``) add the parts where the
stacks differ: mode numbers, thrust semantics, failsafe actions, commands,
parameters and the wire traits the MAVLink services ask them about.

All state here is world ENU / body FLU. The MAVLink services
(``vehicle_mock.services``) convert to NED/FRD.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from offboard.control import TiltThrustLimits
from offboard.frames import GRAVITY_MPS2, euler_from_quat, quat_from_euler
from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.autopilot.battery import Battery
from vehicle_mock.autopilot.cascade import (
    AttitudeControl,
    CascadeGains,
    PositionCascade,
    RateControl,
)
from vehicle_mock.autopilot.estimator import NoisyEstimator
from vehicle_mock.autopilot.faults import Fault, InjectedFaults
from vehicle_mock.autopilot.landed import LandedDetector
from vehicle_mock.autopilot.navigator import Navigator, OuterLoopOutput
from vehicle_mock.autopilot.parameter_table import ParameterStore
from vehicle_mock.autopilot.response import AttitudeResponse
from vehicle_mock.autopilot.types import (
    Behaviour,
    Counters,
    Estimate,
    ExternalSetpoint,
    MavResult,
    ModeInfo,
    ModeKind,
    StatusText,
)
from vehicle_mock.plant import QuadrotorPlant
from vehicle_mock.profile import AttitudeResponseSettings, MockProfile


class Autopilot:
    """Base autopilot; subclasses define the personality."""

    # MAVLink identity
    autopilot_type = mavlink.MAV_AUTOPILOT_GENERIC
    name = "generic"
    modes: dict[int, ModeInfo] = {}  # noqa: RUF012 (class-level table)
    # AUTOPILOT_VERSION: the stack's own capability bits (parameter encoding) and version
    protocol_capabilities = 0
    flight_sw_version = 0
    # whether SET_MESSAGE_INTERVAL may change the HEARTBEAT rate
    heartbeat_interval_settable = True
    # REQUEST_DATA_STREAM groups -> message ids; empty: the requests are ignored
    data_stream_groups: dict[int, tuple[int, ...]] = {}  # noqa: RUF012 (class-level table)

    def __init__(
        self,
        plant: QuadrotorPlant,
        params: ParameterStore,
        profile: MockProfile,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.plant = plant
        self.params = params
        self.profile = profile
        self.rng = rng if rng is not None else np.random.default_rng(profile.sim.seed)
        self.counters = Counters()
        self.statustexts: list[StatusText] = []
        self.heartbeat_due = False  # a mode/arming change wants an immediate HEARTBEAT
        self.t_s = 0.0
        self.boot_t_s = 0.0
        self.armed = False
        self.terminated = False
        self.custom_mode = self.boot_mode()
        self.behaviour = Behaviour.MOTORS_OFF
        self.failsafe_active = False
        self.setpoint = ExternalSetpoint()
        self.pump_cmd_lpm = 0.0
        self.battery = Battery(profile.battery)
        self.rate_dt_s = 1.0 / profile.sim.rate_loop_hz
        rotors = plant.params.rotors
        mixer = plant.mixer.matrix
        self.thrust_max_n = float(np.sum(mixer[0]) * rotors.max_speed_radps**2)
        self.thrust_min_n = float(np.sum(mixer[0]) * rotors.min_speed_radps**2)
        # a normalised torque of 1 = half the rotors at max, half at min (per axis)
        self.torque_scale_nm = (
            0.5
            * np.sum(np.abs(mixer[1:]), axis=1)
            * (rotors.max_speed_radps**2 - rotors.min_speed_radps**2)
        )
        self.idle_rotor_speed_radps = rotors.min_speed_radps
        state = plant.state
        # the estimator's local origin (LOCAL_POSITION_NED zero): where it booted
        self.home_origin_enu_m = state.position_enu_m.copy()
        self.landed_detector = LandedDetector()
        self.navigator = Navigator(
            self, state.position_enu_m, euler_from_quat(state.q_body_to_enu)[2]
        )
        self.last_thrust_n = 0.0
        self._last_q_sp = state.q_body_to_enu.copy()
        self.response = AttitudeResponse(self.attitude_response_settings(), self.rate_dt_s)
        self._build_controllers()
        self.params.add_listener(self._on_param_changed)
        self.estimator = NoisyEstimator(profile.sensors, self.rng)
        self.faults = InjectedFaults()
        self.estimate = self._make_estimate()

    # --- personality hooks ----------------------------------------------------------

    def boot_mode(self) -> int:
        raise NotImplementedError

    def hover_thrust_fraction(self) -> float:
        """The stack's hover-thrust parameter (MPC_THR_HOVER / MOT_THST_HOVER)."""
        raise NotImplementedError

    def cascade_gains(self) -> CascadeGains:
        return CascadeGains(hover_thrust=self.hover_thrust_fraction())

    def prearm_delay_s(self) -> float:
        raise NotImplementedError

    def check_failsafes(self) -> None:
        """Called every rate-loop tick."""

    def on_fault(self, fault: Fault, on: bool) -> None:
        """A fault was switched (:meth:`inject`); the personality says what it sees."""

    def battery_thresholds(self) -> tuple[float, float, float]:
        """Remaining fractions of the low / critical / emergency levels."""
        return 0.15, 0.07, 0.05

    def fence_breached(self) -> bool:
        """The stack's own fence: breached now (an injected breach, or its geometry)."""
        return self.faults.on(Fault.FENCE)

    def on_peer_heartbeat(self, system_id: int, component_id: int) -> None:
        """A HEARTBEAT from a ground station or a companion (not another autopilot)."""

    def land_speed_mps(self) -> float:
        return 0.7

    def takeoff_climb_speed_mps(self) -> float:
        return 1.5

    def rtl_altitude_m(self) -> float:
        return 30.0

    def cruise_speed_mps(self) -> float:
        return 5.0

    def auto_disarm_delay_s(self) -> float | None:
        return 2.0

    def preflight_disarm_delay_s(self) -> float | None:
        return 10.0

    def default_stream_rates_hz(self, link_mode: str) -> dict[int, float]:
        """Message id -> rate a new link of ``link_mode`` ("normal", "onboard") streams."""
        raise NotImplementedError

    def streams_fuel_status(self) -> bool:
        return True

    def tank_battery_monitor(self) -> bool:
        """Whether a second BATTERY_STATUS (id 1) reports the tank as a fuel level."""
        return False

    def attitude_response_settings(self) -> AttitudeResponseSettings:
        """How the attitude loop answers beyond the cascade (neutral unless the profile's
        personality section says otherwise; vehicle_mock/autopilot/response.py)."""
        return AttitudeResponseSettings()

    def _on_param_changed(self, name: str, value: float) -> None:
        self._build_controllers()

    # --- construction helpers ---------------------------------------------------------

    def _build_controllers(self) -> None:
        gains = self.cascade_gains()
        scale = self.response.settings.attitude_p_scale
        if scale != 1.0:
            gains = gains.model_copy(
                update={"roll_p": gains.roll_p * scale, "pitch_p": gains.pitch_p * scale}
            )
        self.gains = gains
        self.position_ctrl = PositionCascade(gains)
        self.attitude_ctrl = AttitudeControl(gains)
        self.rate_ctrl = RateControl(gains, torque_scale_nm=self.torque_scale_nm)
        self.limits = TiltThrustLimits(
            tilt_max_rad=gains.tilt_max_rad,
            thrust_min_n=max(self.thrust_min_n, 1e-3),
            thrust_max_n=self.thrust_max_n,
        )

    @property
    def believed_mass_kg(self) -> float:
        """The mass the position controller assumes: hover thrust parameter x max thrust."""
        return self.hover_thrust_fraction() * self.thrust_max_n / GRAVITY_MPS2

    # --- state queries ------------------------------------------------------------------

    @property
    def mode(self) -> ModeInfo:
        return self.modes[self.custom_mode]

    @property
    def time_since_boot_s(self) -> float:
        return self.t_s - self.boot_t_s

    @property
    def home_enu_m(self) -> np.ndarray:
        return self.navigator.home_enu_m

    @property
    def ground_z_m(self) -> float:
        return self.navigator.ground_z_m

    @property
    def hold_position_enu_m(self) -> np.ndarray:
        return self.navigator.hold_position_enu_m

    @property
    def landed(self) -> bool:
        return self.landed_detector.landed

    def prearm_ok(self) -> bool:
        return self.time_since_boot_s >= self.prearm_delay_s() and not self.terminated

    def ekf_uses_gps(self) -> bool:
        return True

    def base_mode(self) -> int:
        flags: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_mode_flags
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def system_status(self) -> int:
        if self.terminated:
            return int(mavlink.MAV_STATE_FLIGHT_TERMINATION)
        if self.failsafe_active:
            return int(mavlink.MAV_STATE_CRITICAL)
        if self.armed:
            return int(mavlink.MAV_STATE_ACTIVE)
        return int(mavlink.MAV_STATE_STANDBY)

    def landed_state(self) -> int:
        if self.landed:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self.behaviour is Behaviour.TAKEOFF:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if self.behaviour is Behaviour.LAND:
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    # --- the vehicle's own faults -----------------------------------------------------

    def inject(self, fault: Fault | str, on: bool = True) -> None:
        """Switch a fault of the vehicle on (or off): the plant or what the autopilot
        believes changes, and the personality answers as its stack does."""
        fault = Fault(fault)
        if not self.faults.set(fault, on, self.t_s):
            return
        if fault in (Fault.BATTERY_LOW, Fault.BATTERY_CRITICAL) and on:
            # the pack sags to just below the level
            low, critical, _ = self.battery_thresholds()
            level = low if fault is Fault.BATTERY_LOW else critical
            self.battery.force_remaining(level - 0.01)
        self.on_fault(fault, on)
        self.heartbeat_due = True

    def reset_position_estimate(self, step_enu_m: np.ndarray) -> None:
        """An estimator reset: the local position steps by ``step_enu_m`` from now on
        (the vehicle does not move; what the autopilot reports of it does)."""
        self.faults.position_reset_enu_m = self.faults.position_reset_enu_m + np.asarray(
            step_enu_m, dtype=float
        )
        self.navigator.hold_position_enu_m = self.navigator.hold_position_enu_m + np.asarray(
            step_enu_m, dtype=float
        )
        self.estimate = self._make_estimate()

    def gps_ok(self) -> bool:
        return not self.faults.on(Fault.GPS)

    def reports_gps_health(self) -> bool:
        """SYS_STATUS's GPS bit follows the GPS (ArduPilot); PX4 v1.16 leaves it set."""
        return True

    def horizontal_position_valid(self) -> bool:
        """The estimator still has a horizontal position (dead reckoning counts)."""
        return self.gps_ok()

    def estimator_flags(self) -> int | None:
        """ESTIMATOR_STATUS flags (None: the stack does not send the message)."""
        return None

    def battery_charge_state(self) -> int:
        """MAV_BATTERY_CHARGE_STATE of the propulsion pack."""
        low, critical, emergency = self.battery_thresholds()
        remaining = self.battery.remaining_fraction
        if remaining < emergency:
            return int(mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY)
        if remaining < critical:
            return int(mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL)
        if remaining < low:
            return int(mavlink.MAV_BATTERY_CHARGE_STATE_LOW)
        return int(mavlink.MAV_BATTERY_CHARGE_STATE_OK)

    def sensor_faults(self) -> tuple[int, int]:
        """SYS_STATUS bits: (present besides the standard set, not healthy)."""
        present = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER if self.has_rc() else 0
        unhealthy = 0
        if not self.gps_ok() and self.reports_gps_health():
            unhealthy |= mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if self.faults.on(Fault.RC):
            unhealthy |= mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        if self.fence_enabled():
            present |= mavlink.MAV_SYS_STATUS_GEOFENCE
            if self.fence_breached():
                unhealthy |= mavlink.MAV_SYS_STATUS_GEOFENCE
        if self.battery_charge_state() >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL:
            unhealthy |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        return int(present), int(unhealthy)

    def has_rc(self) -> bool:
        """An RC receiver is part of the vehicle (SITL: whether it simulates one)."""
        return False

    def fence_enabled(self) -> bool:
        return self.faults.on(Fault.FENCE)

    def say(self, severity: int, text: str) -> None:
        self.statustexts.append(StatusText(severity, text[:50]))

    # --- mode and arming ------------------------------------------------------------------

    def set_mode(self, custom_mode: int) -> bool:
        """Switch mode (already validated by the personality); True if it changed."""
        if custom_mode not in self.modes:
            return False
        changed = custom_mode != self.custom_mode
        previous_kind = self.mode.kind
        self.custom_mode = custom_mode
        kind = self.mode.kind
        estimate = self.estimate
        if kind in (ModeKind.HOLD, ModeKind.POSITION, ModeKind.TAKEOFF) or (
            kind is ModeKind.EXTERNAL and previous_kind is not ModeKind.EXTERNAL
        ):
            self.navigator.hold_here(estimate)
        if kind is ModeKind.RTL:
            self.navigator.rtl_phase = "start"
        if kind is not ModeKind.EXTERNAL:
            self.setpoint = ExternalSetpoint(received_t_s=self.setpoint.received_t_s)
        if changed:
            self.heartbeat_due = True
            self.position_ctrl.reset()
        return changed

    def arm(self, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, ""
        if self.terminated:
            return False, "flight terminated"
        if not force and not self.prearm_ok():
            return False, "pre-arm checks not yet passing"
        self.armed = True
        self.landed_detector.on_arming(self.t_s)
        self.navigator.home_enu_m = self.estimate.position_enu_m.copy()
        self.navigator.hold_here(self.estimate)
        self.position_ctrl.reset()
        self.rate_ctrl.reset()
        self.heartbeat_due = True
        return True, ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        if not self.armed:
            return True, ""
        if not force and not self.landed:
            return False, "not landed"
        self.armed = False
        self.pump_cmd_lpm = 0.0
        self.heartbeat_due = True
        return True, ""

    def terminate(self) -> None:
        self.terminated = True
        self.armed = False
        self.pump_cmd_lpm = 0.0
        self.heartbeat_due = True
        self.say(mavlink.MAV_SEVERITY_CRITICAL, "Flight termination active")

    # --- external setpoints and commands (the personality's reading) ----------------------

    def setpoint_age_s(self) -> float:
        return self.t_s - self.setpoint.received_t_s

    def set_attitude_target(
        self,
        q_body_to_enu: np.ndarray | None,
        rates_flu_radps: np.ndarray | None,
        thrust: float | None,
        thrust_body_z: float | None = None,
    ) -> bool:
        """SET_ATTITUDE_TARGET in ENU/FLU (None: an ignored field); True if accepted."""
        raise NotImplementedError

    def set_position_target(
        self,
        position_enu_m: np.ndarray | None,
        velocity_enu_mps: np.ndarray | None,
        accel_enu_mps2: np.ndarray | None,
        yaw_rad: float | None,
        yaw_rate_radps: float | None,
    ) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED in ENU (None: an ignored field); True if accepted."""
        raise NotImplementedError

    def handle_command(self, command: int, p: tuple[float, ...]) -> int:
        """MAV_RESULT for a COMMAND_LONG/INT already addressed to us."""
        raise NotImplementedError

    # --- simulation ---------------------------------------------------------------------

    def step(self, duration_s: float) -> None:
        """Advance ``duration_s`` of simulated time in rate-loop ticks."""
        ticks = max(1, round(duration_s / self.rate_dt_s))
        for _ in range(ticks):
            self._tick(self.rate_dt_s)

    def _tick(self, dt_s: float) -> None:
        # self.estimate is the state at the start of this tick (made at the end of the
        # previous one), so what is published after a step is the state at its end
        self._update_landed(dt_s)
        self.check_failsafes()
        self._select_behaviour()
        rotor_cmd, thrust_n = self._control(dt_s)
        if self.faults.on(Fault.MOTOR):
            rotor_cmd = rotor_cmd * self.faults.rotor_scale()  # the rotor is cut
        self.last_thrust_n = thrust_n
        self._update_pump()
        self.plant.step(dt_s, rotor_cmd)
        self.battery.step(dt_s, thrust_n, self.armed)
        self.t_s += dt_s
        self.estimate = self._make_estimate()

    def _make_estimate(self) -> Estimate:
        estimate = self.estimator.estimate(self.plant.state, self.t_s)
        offset = self.faults.position_reset_enu_m
        if self.faults.on(Fault.GPS):
            # dead reckoning: the horizontal position drifts off the truth
            offset = offset + self.faults.position_drift_m(self.t_s)
        if np.any(offset):
            estimate = dataclasses.replace(
                estimate, position_enu_m=estimate.position_enu_m + offset
            )
        return estimate

    def _update_landed(self, dt_s: float) -> None:
        """Landed detector, then auto-disarm on the ground."""
        detector = self.landed_detector
        if detector.update(
            self.plant.state, self.ground_z_m, self.t_s, self.armed, self.last_thrust_n
        ):
            self.heartbeat_due = True
        # auto-disarm on the ground
        if self.armed and self.landed and self.behaviour is not Behaviour.TAKEOFF:
            delay = (
                self.auto_disarm_delay_s()
                if detector.took_off_since_arming
                else self.preflight_disarm_delay_s()
            )
            if delay is not None and delay > 0 and self.t_s - detector.landed_since_t_s >= delay:
                self.disarm(force=True)
                self.say(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto-disarm on land")

    def _select_behaviour(self) -> None:
        if self.terminated:
            self.behaviour = Behaviour.TERMINATED
            return
        if not self.armed:
            self.behaviour = Behaviour.MOTORS_OFF
            return
        kind = self.mode.kind
        behaviour = {
            ModeKind.MANUAL: Behaviour.MANUAL,
            ModeKind.ALT_HOLD: Behaviour.ALT_HOLD,
            ModeKind.POSITION: Behaviour.HOLD,
            ModeKind.HOLD: Behaviour.HOLD,
            ModeKind.TAKEOFF: Behaviour.TAKEOFF,
            ModeKind.LAND: Behaviour.LAND,
            ModeKind.RTL: Behaviour.RTL,
            ModeKind.EXTERNAL: Behaviour.EXTERNAL,
        }[kind]
        behaviour = self.override_behaviour(behaviour)
        if (
            behaviour in (Behaviour.HOLD, Behaviour.ALT_HOLD, Behaviour.LAND, Behaviour.MANUAL)
            and self.landed
        ):
            behaviour = Behaviour.IDLE
        if behaviour is Behaviour.RTL and self.landed and self.navigator.rtl_phase == "land":
            behaviour = Behaviour.IDLE
        self.behaviour = behaviour

    def override_behaviour(self, behaviour: Behaviour) -> Behaviour:
        """Personalities replace what a mode does (PX4's hidden emergency descent)."""
        return behaviour

    # --- control ---------------------------------------------------------------------

    def _control(self, dt_s: float) -> tuple[np.ndarray, float]:
        """Rotor speed commands and the collective thrust they were allocated for."""
        behaviour = self.behaviour
        estimate = self.estimate
        if behaviour in (Behaviour.MOTORS_OFF, Behaviour.TERMINATED):
            self._reset_loops()
            return np.zeros(4), 0.0
        if behaviour is Behaviour.IDLE:
            self._reset_loops()
            self.navigator.hold_position_enu_m = estimate.position_enu_m.copy()
            return np.full(4, self.idle_rotor_speed_radps), self.thrust_min_n
        try:
            q_sp, thrust_n, rate_sp, yaw_rate_ff = self.navigator.outer_loop(
                dt_s, behaviour, estimate
            )
            if behaviour is Behaviour.EXTERNAL:
                q_sp, thrust_n, rate_sp, yaw_rate_ff = self.response.setpoint(
                    q_sp, thrust_n, rate_sp, yaw_rate_ff
                )
            if rate_sp is None:
                rate_sp = self.attitude_ctrl.update(estimate.q_body_to_enu, q_sp, yaw_rate_ff)
            torque = self.rate_ctrl.update(
                dt_s, estimate.omega_body_flu_radps, rate_sp, landed=self.landed
            )
            torque = self.response.torque(torque)
            thrust_n = float(np.clip(thrust_n, 0.0, self.thrust_max_n))
            rotor_cmd = self.plant.allocate(thrust_n, torque)
            if np.all(np.isfinite(rotor_cmd)):
                return rotor_cmd, thrust_n
        except (ValueError, ArithmeticError):
            pass
        # A setpoint the loops cannot digest must not stop the physics: level out
        # at the believed hover thrust, like a stack's own last-resort fallback.
        self.counters.count("controller_fault")
        self._reset_loops()
        self.setpoint = ExternalSetpoint(received_t_s=self.setpoint.received_t_s)
        self.navigator.hold_position_enu_m = estimate.position_enu_m.copy()
        hover_n = self.believed_mass_kg * GRAVITY_MPS2
        level = quat_from_euler(0.0, 0.0, estimate.yaw_rad)
        rate_sp = self.attitude_ctrl.update(estimate.q_body_to_enu, level, 0.0)
        torque = self.rate_ctrl.update(dt_s, estimate.omega_body_flu_radps, rate_sp)
        return self.plant.allocate(hover_n, torque), hover_n

    def _reset_loops(self) -> None:
        self.position_ctrl.reset()
        self.rate_ctrl.reset()
        self.response.reset()

    def climb_rate_thrust_n(
        self, dt_s: float, estimate: Estimate, climb_rate_mps: float, q_sp: np.ndarray
    ) -> float:
        """Collective thrust holding a climb rate at attitude ``q_sp`` (alt-hold style)."""
        return self.navigator.climb_rate_thrust_n(dt_s, estimate, climb_rate_mps, q_sp)

    def on_takeoff_complete(self) -> None:
        """Takeoff altitude reached; personalities pick the next mode."""

    def attitude_thrust_from_setpoint(
        self, dt_s: float, estimate: Estimate, sp: ExternalSetpoint
    ) -> OuterLoopOutput:
        """An attitude or rates setpoint as the stack reads it (its thrust semantics)."""
        raise NotImplementedError

    def reposition(self, target_enu_m: np.ndarray) -> int:
        """MAV_CMD_DO_REPOSITION to an ENU point; MAV_RESULT."""
        return MavResult.UNSUPPORTED

    # --- pump ------------------------------------------------------------------------

    def _update_pump(self) -> None:
        flow = self.pump_flow_demand_lpm() if self.armed or self.pump_runs_disarmed() else 0.0
        flow = max(0.0, float(flow))
        if flow > 0.0 and self.plant.params.discharge.nozzle_area_m2 <= 0.0:
            flow = 0.0
        self.plant.set_pump_flow_cmd_lpm(flow)

    def pump_flow_demand_lpm(self) -> float:
        return self.pump_cmd_lpm

    def pump_runs_disarmed(self) -> bool:
        return False
