"""The autopilot core shared by both personalities (pure: no I/O, no clocks).

It owns the plant and runs, on simulated time, what a flight stack runs: a
noisy state estimate, the flight-mode state machine, arming with pre-arm
checks, the position cascade and the attitude/rate inner loops (CONTROL's
``offboard.control`` PX4-style classes with each stack's gains), external
setpoints (offboard / guided), stream-loss failsafes, the landed detector,
the pump, and a propulsion battery. Personalities (``px4``, ``ardupilot``)
add the parts where the stacks differ: mode numbers, thrust semantics,
failsafe actions, commands and parameters.

All state here is world ENU / body FLU. The MAVLink boundary
(``vehicle_mock.link``) converts to NED/FRD.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from offboard.control import TiltThrustLimits, force_to_attitude_thrust
from offboard.frames import (
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    wrap_pi,
)
from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.autopilot.cascade import (
    AttitudeControl,
    CascadeGains,
    PositionCascade,
    RateControl,
)
from vehicle_mock.params import ParameterStore
from vehicle_mock.plant import QuadrotorPlant
from vehicle_mock.profile import BatterySettings, MockProfile

GRAVITY = 9.80665


class Behaviour(enum.Enum):
    """What the controllers do (the HEARTBEAT mode may say something else)."""

    MOTORS_OFF = "motors_off"
    IDLE = "idle"  # armed on the ground, motors at idle
    MANUAL = "manual"  # level attitude, pilot throttle (none without RC)
    ALT_HOLD = "alt_hold"  # level attitude, hold altitude
    HOLD = "hold"  # hold a position
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    EXTERNAL = "external"  # offboard / guided setpoints
    TERMINATED = "terminated"


class ModeKind(enum.Enum):
    MANUAL = "manual"
    ALT_HOLD = "alt_hold"
    POSITION = "position"
    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    EXTERNAL = "external"


@dataclass(frozen=True)
class ModeInfo:
    name: str
    kind: ModeKind
    base_mode_flags: int


class SetpointKind(enum.Enum):
    NONE = "none"
    ATTITUDE = "attitude"  # q (+ optional body rates ff) + thrust
    RATES = "rates"  # body rates + thrust
    POSITION = "position"  # position (+ velocity/accel ff)
    VELOCITY = "velocity"


@dataclass
class ExternalSetpoint:
    """The last accepted external setpoint, in ENU/FLU, stamped on receipt (sim time)."""

    kind: SetpointKind = SetpointKind.NONE
    received_t_s: float = -math.inf
    q_body_to_enu: np.ndarray | None = None
    rates_flu_radps: np.ndarray | None = None
    # PX4: collective thrust in N; ArduPilot climb-rate mode: climb_rate_mps instead
    thrust_n: float | None = None
    climb_rate_mps: float | None = None
    position_enu_m: np.ndarray | None = None
    velocity_enu_mps: np.ndarray | None = None
    accel_enu_mps2: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None


@dataclass(frozen=True)
class Estimate:
    """The autopilot's state estimate (truth plus sensor noise)."""

    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    acceleration_enu_mps2: np.ndarray
    q_body_to_enu: np.ndarray
    omega_body_flu_radps: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass
class StatusText:
    severity: int
    text: str


@dataclass
class BatteryState:
    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining_fraction: float


class Battery:
    """Propulsion pack: linear open-circuit voltage in state of charge, IR drop, and a
    current from the induced power of the thrust (momentum theory)."""

    def __init__(self, settings: BatterySettings) -> None:
        self.settings = settings
        self.consumed_mah = 0.0
        self.current_a = 0.0

    def step(self, dt_s: float, thrust_n: float, armed: bool) -> None:
        s = self.settings
        voltage = self.voltage_v
        if armed and voltage > 0.0:
            rho = 1.225
            induced_w = max(thrust_n, 0.0) ** 1.5 / math.sqrt(2.0 * rho * s.rotor_disk_area_m2)
            self.current_a = s.idle_current_a + s.power_factor * induced_w / voltage
        else:
            self.current_a = 0.3
        self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining_fraction(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.settings.capacity_mah)

    @property
    def voltage_v(self) -> float:
        s = self.settings
        cell = s.cell_empty_v + (s.cell_full_v - s.cell_empty_v) * self.remaining_fraction
        return max(0.0, s.cells * cell - self.current_a * s.internal_resistance_ohm)

    def state(self) -> BatteryState:
        return BatteryState(
            self.voltage_v, self.current_a, self.consumed_mah, self.remaining_fraction
        )


@dataclass
class Counters:
    """What the autopilot rejected or ignored, by reason."""

    rejected: Counter = field(default_factory=Counter)

    def count(self, reason: str) -> None:
        self.rejected[reason] += 1


class Autopilot:
    """Base autopilot; subclasses define the personality."""

    # MAVLink identity
    autopilot_type = mavlink.MAV_AUTOPILOT_GENERIC
    name = "generic"
    modes: dict[int, ModeInfo] = {}  # noqa: RUF012 (class-level table)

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
        self.home_enu_m = state.position_enu_m.copy()
        # the estimator's local origin (LOCAL_POSITION_NED zero): where it booted
        self.home_origin_enu_m = state.position_enu_m.copy()
        self.ground_z_m = float(state.position_enu_m[2])
        self.hold_position_enu_m = self.home_enu_m.copy()
        self.hold_yaw_rad = euler_from_quat(state.q_body_to_enu)[2]
        self.takeoff_target_z_m = self.ground_z_m
        self.landed = True
        self._landed_since_t_s = 0.0
        self._maybe_landed_since_t_s: float | None = 0.0
        self.took_off_since_arming = False
        # RTL: "start" -> "climb" (to the return altitude) -> "return" -> "land"
        self.rtl_phase = "start"
        self.rtl_altitude_z_m = self.ground_z_m
        self.last_thrust_n = 0.0
        self._last_q_sp = state.q_body_to_enu.copy()
        self._build_controllers()
        self.params.add_listener(self._on_param_changed)
        sensors = profile.sensors
        self._noise_sigma = np.repeat(
            [
                sensors.position_noise_m,
                sensors.velocity_noise_mps,
                sensors.gyro_noise_radps,
                sensors.attitude_noise_rad,
            ],
            3,
        )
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

    def _on_param_changed(self, name: str, value: float) -> None:
        self._build_controllers()

    # --- construction helpers ---------------------------------------------------------

    def _build_controllers(self) -> None:
        gains = self.cascade_gains()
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
        return self.hover_thrust_fraction() * self.thrust_max_n / GRAVITY

    # --- state queries ------------------------------------------------------------------

    @property
    def mode(self) -> ModeInfo:
        return self.modes[self.custom_mode]

    @property
    def time_since_boot_s(self) -> float:
        return self.t_s - self.boot_t_s

    def prearm_ok(self) -> bool:
        return self.time_since_boot_s >= self.prearm_delay_s() and not self.terminated

    def ekf_uses_gps(self) -> bool:
        return True

    def base_mode(self) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_mode_flags
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def system_status(self) -> int:
        if self.terminated:
            return mavlink.MAV_STATE_FLIGHT_TERMINATION
        if self.failsafe_active:
            return mavlink.MAV_STATE_CRITICAL
        if self.armed:
            return mavlink.MAV_STATE_ACTIVE
        return mavlink.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour is Behaviour.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour is Behaviour.LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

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
        if kind in (ModeKind.HOLD, ModeKind.POSITION) or (
            kind is ModeKind.EXTERNAL and previous_kind is not ModeKind.EXTERNAL
        ):
            self.hold_position_enu_m = estimate.position_enu_m.copy()
            self.hold_yaw_rad = estimate.yaw_rad
        if kind is ModeKind.TAKEOFF:
            self.hold_position_enu_m = estimate.position_enu_m.copy()
            self.hold_yaw_rad = estimate.yaw_rad
        if kind is ModeKind.RTL:
            self.rtl_phase = "start"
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
        self.took_off_since_arming = False
        self._landed_since_t_s = self.t_s
        self.home_enu_m = self.estimate.position_enu_m.copy()
        self.hold_position_enu_m = self.estimate.position_enu_m.copy()
        self.hold_yaw_rad = self.estimate.yaw_rad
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

    # --- external setpoints -----------------------------------------------------------

    def setpoint_age_s(self) -> float:
        return self.t_s - self.setpoint.received_t_s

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
        self.last_thrust_n = thrust_n
        self._update_pump()
        self.plant.step(dt_s, rotor_cmd)
        self.battery.step(dt_s, thrust_n, self.armed)
        self.t_s += dt_s
        self.estimate = self._make_estimate()

    def _make_estimate(self) -> Estimate:
        state = self.plant.state
        # one draw per tick (500 Hz): position, velocity, gyro, attitude noise in that order
        noise = self.rng.standard_normal(12) * self._noise_sigma
        position = state.position_enu_m + noise[0:3]
        velocity = state.velocity_enu_mps + noise[3:6]
        omega = state.omega_body_flu_radps + noise[6:9]
        q = state.q_body_to_enu
        if self._noise_sigma[9] > 0.0:
            small = noise[9:12] * 0.5
            q = quat_normalize(quat_multiply(q, np.array([1.0, *small])))
        roll, pitch, yaw = euler_from_quat(q)
        return Estimate(
            t_s=self.t_s,
            position_enu_m=position,
            velocity_enu_mps=velocity,
            acceleration_enu_mps2=state.acceleration_enu_mps2,
            q_body_to_enu=q,
            omega_body_flu_radps=omega,
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
        )

    def _update_landed(self, dt_s: float) -> None:
        """Landed detector: on the ground contact, slow, and not pushing up hard."""
        state = self.plant.state
        near_ground = state.on_ground or (
            state.position_enu_m[2] - self.ground_z_m < 0.05
            and abs(state.velocity_enu_mps[2]) < 0.3
        )
        weight_n = state.total_mass_kg * GRAVITY
        maybe = near_ground and (not self.armed or self.last_thrust_n < 1.05 * weight_n)
        if maybe:
            if self._maybe_landed_since_t_s is None:
                self._maybe_landed_since_t_s = self.t_s
            if not self.landed and self.t_s - self._maybe_landed_since_t_s >= 0.3:
                self.landed = True
                self._landed_since_t_s = self.t_s
                self.heartbeat_due = True
        else:
            self._maybe_landed_since_t_s = None
            if self.landed and state.position_enu_m[2] - self.ground_z_m > 0.1:
                self.landed = False
                self.took_off_since_arming = True
        # auto-disarm on the ground
        if self.armed and self.landed and self.behaviour is not Behaviour.TAKEOFF:
            delay = (
                self.auto_disarm_delay_s()
                if self.took_off_since_arming
                else self.preflight_disarm_delay_s()
            )
            if delay is not None and delay > 0 and self.t_s - self._landed_since_t_s >= delay:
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
        if behaviour is Behaviour.RTL and self.landed and self.rtl_phase == "land":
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
            self.hold_position_enu_m = estimate.position_enu_m.copy()
            return np.full(4, self.idle_rotor_speed_radps), self.thrust_min_n
        try:
            q_sp, thrust_n, rate_sp, yaw_rate_ff = self._outer_loop(dt_s, behaviour, estimate)
            if rate_sp is None:
                rate_sp = self.attitude_ctrl.update(estimate.q_body_to_enu, q_sp, yaw_rate_ff)
            torque = self.rate_ctrl.update(
                dt_s, estimate.omega_body_flu_radps, rate_sp, landed=self.landed
            )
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
        self.hold_position_enu_m = estimate.position_enu_m.copy()
        hover_n = self.believed_mass_kg * GRAVITY
        level = quat_from_euler(0.0, 0.0, estimate.yaw_rad)
        rate_sp = self.attitude_ctrl.update(estimate.q_body_to_enu, level, 0.0)
        torque = self.rate_ctrl.update(dt_s, estimate.omega_body_flu_radps, rate_sp)
        return self.plant.allocate(hover_n, torque), hover_n

    def _reset_loops(self) -> None:
        self.position_ctrl.reset()
        self.rate_ctrl.reset()

    def _position_force(
        self,
        dt_s: float,
        estimate: Estimate,
        position_sp: np.ndarray,
        velocity_ff: np.ndarray | None = None,
        accel_ff: np.ndarray | None = None,
    ) -> np.ndarray:
        acc = self.position_ctrl.update(
            dt_s,
            estimate.position_enu_m,
            estimate.velocity_enu_mps,
            position_sp,
            velocity_ff,
            accel_ff,
        )
        return self.believed_mass_kg * (acc + np.array([0.0, 0.0, GRAVITY]))

    def _hold_attitude_thrust(
        self,
        dt_s: float,
        estimate: Estimate,
        position_sp: np.ndarray,
        yaw_sp: float,
        velocity_ff: np.ndarray | None = None,
        accel_ff: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float]:
        force = self._position_force(dt_s, estimate, position_sp, velocity_ff, accel_ff)
        sp = force_to_attitude_thrust(force, yaw_sp, self.limits)
        return sp.q_body_to_enu, sp.thrust_n

    def climb_rate_thrust_n(
        self, dt_s: float, estimate: Estimate, climb_rate_mps: float, q_sp: np.ndarray
    ) -> float:
        """Collective thrust holding a climb rate at attitude ``q_sp`` (alt-hold style)."""
        position_sp = estimate.position_enu_m.copy()  # no position error: pure velocity loop
        force = self._position_force(
            dt_s, estimate, position_sp, np.array([0.0, 0.0, climb_rate_mps])
        )
        # tilt compensation: the vertical component must carry the weight
        cos_tilt = max(_body_z_up(q_sp), math.cos(self.gains.tilt_max_rad))
        return float(force[2]) / cos_tilt

    def _outer_loop(
        self, dt_s: float, behaviour: Behaviour, estimate: Estimate
    ) -> tuple[np.ndarray, float, np.ndarray | None, float]:
        """(q_sp, thrust_n, rate_sp or None, yaw_rate_ff) for the behaviour."""
        hold = self.hold_position_enu_m
        if behaviour is Behaviour.HOLD:
            q_sp, thrust = self._hold_attitude_thrust(dt_s, estimate, hold, self.hold_yaw_rad)
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.TAKEOFF:
            target = np.array([hold[0], hold[1], self.takeoff_target_z_m])
            climb = min(
                self.takeoff_climb_speed_mps(), 1.0 * (target[2] - estimate.position_enu_m[2])
            )
            position_sp = np.array([hold[0], hold[1], estimate.position_enu_m[2]])
            q_sp, thrust = self._hold_attitude_thrust(
                dt_s, estimate, position_sp, self.hold_yaw_rad, np.array([0.0, 0.0, climb])
            )
            if abs(target[2] - estimate.position_enu_m[2]) < 0.2:
                self.on_takeoff_complete()
            return q_sp, thrust, None, 0.0
        if behaviour in (Behaviour.LAND,):
            position_sp = np.array([hold[0], hold[1], estimate.position_enu_m[2]])
            q_sp, thrust = self._hold_attitude_thrust(
                dt_s,
                estimate,
                position_sp,
                self.hold_yaw_rad,
                np.array([0.0, 0.0, -self.land_speed_mps()]),
            )
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.ALT_HOLD:
            q_sp = quat_from_euler(0.0, 0.0, self.hold_yaw_rad)
            thrust = self.climb_rate_thrust_n(dt_s, estimate, 0.0, q_sp)
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.MANUAL:
            # no RC: level attitude, zero pilot throttle
            return quat_from_euler(0.0, 0.0, self.hold_yaw_rad), self.thrust_min_n, None, 0.0
        if behaviour is Behaviour.RTL:
            return self._rtl(dt_s, estimate)
        return self.external_outer_loop(dt_s, estimate)

    def on_takeoff_complete(self) -> None:
        """Takeoff altitude reached; personalities pick the next mode."""

    def _rtl(self, dt_s: float, estimate: Estimate):
        home = self.home_enu_m
        position = estimate.position_enu_m
        if self.rtl_phase == "start":
            # climb to the return altitude, or stay higher if already above it
            self.rtl_altitude_z_m = max(self.ground_z_m + self.rtl_altitude_m(), position[2])
            self.rtl_phase = "climb"
        target_z = self.rtl_altitude_z_m
        if self.rtl_phase == "climb":
            position_sp = np.array(
                [self.hold_position_enu_m[0], self.hold_position_enu_m[1], target_z]
            )
            if position[2] >= target_z - 0.5:
                self.rtl_phase = "return"
        elif self.rtl_phase == "return":
            to_home = home[:2] - position[:2]
            distance = float(np.linalg.norm(to_home))
            step = min(distance, self.cruise_speed_mps() / max(self.gains.xy_p, 1e-3))
            xy = position[:2] + (to_home / distance * step if distance > 1e-6 else 0.0)
            position_sp = np.array([xy[0], xy[1], target_z])
            if distance < 1.0:
                self.rtl_phase = "land"
                self.hold_position_enu_m = np.array([home[0], home[1], position[2]])
        else:
            hold = self.hold_position_enu_m
            position_sp = np.array([hold[0], hold[1], position[2]])
            q_sp, thrust = self._hold_attitude_thrust(
                dt_s,
                estimate,
                position_sp,
                self.hold_yaw_rad,
                np.array([0.0, 0.0, -self.land_speed_mps()]),
            )
            return q_sp, thrust, None, 0.0
        q_sp, thrust = self._hold_attitude_thrust(dt_s, estimate, position_sp, self.hold_yaw_rad)
        return q_sp, thrust, None, 0.0

    def external_outer_loop(self, dt_s: float, estimate: Estimate):
        """Offboard / guided: follow the external setpoint (personality-specific parts
        in ``attitude_thrust_from_setpoint``)."""
        sp = self.setpoint
        if sp.kind is SetpointKind.ATTITUDE or sp.kind is SetpointKind.RATES:
            return self.attitude_thrust_from_setpoint(dt_s, estimate, sp)
        if sp.kind is SetpointKind.POSITION or sp.kind is SetpointKind.VELOCITY:
            if sp.kind is SetpointKind.VELOCITY or sp.position_enu_m is None:
                # velocity only: track the moving point the velocity integrates to
                velocity = sp.velocity_enu_mps if sp.velocity_enu_mps is not None else np.zeros(3)
                self.hold_position_enu_m = self.hold_position_enu_m + velocity * dt_s
                position_sp = self.hold_position_enu_m
                velocity_ff = velocity
            else:
                position_sp = sp.position_enu_m
                velocity_ff = sp.velocity_enu_mps
            if sp.yaw_rad is not None:
                yaw = sp.yaw_rad
            else:
                # yaw ignored: a yaw rate turns the held heading
                self.hold_yaw_rad = wrap_pi(self.hold_yaw_rad + (sp.yaw_rate_radps or 0.0) * dt_s)
                yaw = self.hold_yaw_rad
            q_sp, thrust = self._hold_attitude_thrust(
                dt_s, estimate, position_sp, yaw, velocity_ff, sp.accel_enu_mps2
            )
            return q_sp, thrust, None, sp.yaw_rate_radps or 0.0
        # no setpoint yet: hold
        q_sp, thrust = self._hold_attitude_thrust(
            dt_s, estimate, self.hold_position_enu_m, self.hold_yaw_rad
        )
        return q_sp, thrust, None, 0.0

    def attitude_thrust_from_setpoint(self, dt_s: float, estimate: Estimate, sp: ExternalSetpoint):
        raise NotImplementedError

    def reposition(self, target_enu_m: np.ndarray) -> int:
        """MAV_CMD_DO_REPOSITION to an ENU point; MAV_RESULT."""
        return mavlink.MAV_RESULT_UNSUPPORTED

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


def within_setpoint_limits(
    position_enu_m: np.ndarray | None,
    velocity_enu_mps: np.ndarray | None,
    accel_enu_mps2: np.ndarray | None,
) -> bool:
    """Magnitudes no flight stack would act on (the loops would overflow on them)."""
    checks = ((position_enu_m, 1e6), (velocity_enu_mps, 100.0), (accel_enu_mps2, 100.0))
    return all(v is None or float(np.max(np.abs(v))) < limit for v, limit in checks)


def _body_z_up(q_body_to_enu: np.ndarray) -> float:
    """World-z component of the body z axis (cos of the tilt)."""
    _w, x, y, _z = q_body_to_enu
    return 1.0 - 2.0 * (x * x + y * y)
