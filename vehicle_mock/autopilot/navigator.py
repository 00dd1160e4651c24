"""The navigator: what each behaviour asks of the attitude loop (attitude and
collective thrust, or body rates), from the position cascade and the targets it
holds (home, ground, hold point and heading, takeoff altitude, the return-to-launch
phase). The autopilot reads those targets from it and sets them on mode changes,
commands and arming; the navigator sees the autopilot only as a :class:`FlightStack`."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from offboard.control import TiltThrustLimits, force_to_attitude_thrust
from offboard.frames import GRAVITY_MPS2, quat_from_euler, wrap_pi
from vehicle_mock.autopilot.cascade import CascadeGains, PositionCascade
from vehicle_mock.autopilot.types import Behaviour, Estimate, ExternalSetpoint, SetpointKind

# (q_sp, thrust_n, rate_sp or None, yaw_rate_ff)
OuterLoopOutput = tuple[np.ndarray, float, np.ndarray | None, float]


class FlightStack(Protocol):
    """What the navigator reads of the autopilot: its position loop, limits and mass
    belief, the external setpoint, and the personality's speeds and hooks."""

    @property
    def position_ctrl(self) -> PositionCascade: ...

    @property
    def gains(self) -> CascadeGains: ...

    @property
    def limits(self) -> TiltThrustLimits: ...

    @property
    def believed_mass_kg(self) -> float: ...

    @property
    def thrust_min_n(self) -> float: ...

    @property
    def setpoint(self) -> ExternalSetpoint: ...

    def takeoff_climb_speed_mps(self) -> float: ...

    def land_speed_mps(self) -> float: ...

    def rtl_altitude_m(self) -> float: ...

    def cruise_speed_mps(self) -> float: ...

    def on_takeoff_complete(self) -> None: ...

    def attitude_thrust_from_setpoint(
        self, dt_s: float, estimate: Estimate, sp: ExternalSetpoint
    ) -> OuterLoopOutput: ...


class Navigator:
    """Outer loops over the targets it holds; owns the return-to-launch phase."""

    def __init__(self, stack: FlightStack, home_enu_m: np.ndarray, yaw_rad: float) -> None:
        self.stack = stack
        self.home_enu_m = np.array(home_enu_m, dtype=float)
        self.ground_z_m = float(home_enu_m[2])
        self.hold_position_enu_m = self.home_enu_m.copy()
        self.hold_yaw_rad = yaw_rad
        self.takeoff_target_z_m = self.ground_z_m
        # RTL: "start" -> "climb" (to the return altitude) -> "return" -> "land"
        self.rtl_phase = "start"
        self.rtl_altitude_z_m = self.ground_z_m

    def hold_here(self, estimate: Estimate) -> None:
        """Hold the estimated position and heading."""
        self.hold_position_enu_m = estimate.position_enu_m.copy()
        self.hold_yaw_rad = estimate.yaw_rad

    def position_force(
        self,
        dt_s: float,
        estimate: Estimate,
        position_sp: np.ndarray,
        velocity_ff: np.ndarray | None = None,
        accel_ff: np.ndarray | None = None,
    ) -> np.ndarray:
        stack = self.stack
        acc = stack.position_ctrl.update(
            dt_s,
            estimate.position_enu_m,
            estimate.velocity_enu_mps,
            position_sp,
            velocity_ff,
            accel_ff,
        )
        force: np.ndarray = stack.believed_mass_kg * (acc + np.array([0.0, 0.0, GRAVITY_MPS2]))
        return force

    def hold_attitude_thrust(
        self,
        dt_s: float,
        estimate: Estimate,
        position_sp: np.ndarray,
        yaw_sp: float,
        velocity_ff: np.ndarray | None = None,
        accel_ff: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float]:
        force = self.position_force(dt_s, estimate, position_sp, velocity_ff, accel_ff)
        sp = force_to_attitude_thrust(force, yaw_sp, self.stack.limits)
        return sp.q_body_to_enu, sp.thrust_n

    def climb_rate_thrust_n(
        self, dt_s: float, estimate: Estimate, climb_rate_mps: float, q_sp: np.ndarray
    ) -> float:
        """Collective thrust holding a climb rate at attitude ``q_sp`` (alt-hold style)."""
        position_sp = estimate.position_enu_m.copy()  # no position error: pure velocity loop
        force = self.position_force(
            dt_s, estimate, position_sp, np.array([0.0, 0.0, climb_rate_mps])
        )
        # tilt compensation: the vertical component must carry the weight
        cos_tilt = max(_body_z_up(q_sp), math.cos(self.stack.gains.tilt_max_rad))
        return float(force[2]) / cos_tilt

    def outer_loop(self, dt_s: float, behaviour: Behaviour, estimate: Estimate) -> OuterLoopOutput:
        """(q_sp, thrust_n, rate_sp or None, yaw_rate_ff) for the behaviour."""
        stack = self.stack
        hold = self.hold_position_enu_m
        if behaviour is Behaviour.HOLD:
            q_sp, thrust = self.hold_attitude_thrust(dt_s, estimate, hold, self.hold_yaw_rad)
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.TAKEOFF:
            target = np.array([hold[0], hold[1], self.takeoff_target_z_m])
            climb = min(
                stack.takeoff_climb_speed_mps(), 1.0 * (target[2] - estimate.position_enu_m[2])
            )
            position_sp = np.array([hold[0], hold[1], estimate.position_enu_m[2]])
            q_sp, thrust = self.hold_attitude_thrust(
                dt_s, estimate, position_sp, self.hold_yaw_rad, np.array([0.0, 0.0, climb])
            )
            if abs(target[2] - estimate.position_enu_m[2]) < 0.2:
                stack.on_takeoff_complete()
            return q_sp, thrust, None, 0.0
        if behaviour in (Behaviour.LAND,):
            position_sp = np.array([hold[0], hold[1], estimate.position_enu_m[2]])
            q_sp, thrust = self.hold_attitude_thrust(
                dt_s,
                estimate,
                position_sp,
                self.hold_yaw_rad,
                np.array([0.0, 0.0, -stack.land_speed_mps()]),
            )
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.ALT_HOLD:
            q_sp = quat_from_euler(0.0, 0.0, self.hold_yaw_rad)
            thrust = self.climb_rate_thrust_n(dt_s, estimate, 0.0, q_sp)
            return q_sp, thrust, None, 0.0
        if behaviour is Behaviour.MANUAL:
            # no RC: level attitude, zero pilot throttle
            return quat_from_euler(0.0, 0.0, self.hold_yaw_rad), stack.thrust_min_n, None, 0.0
        if behaviour is Behaviour.RTL:
            return self.rtl(dt_s, estimate)
        return self.external(dt_s, estimate)

    def rtl(self, dt_s: float, estimate: Estimate) -> OuterLoopOutput:
        stack = self.stack
        home = self.home_enu_m
        position = estimate.position_enu_m
        if self.rtl_phase == "start":
            # climb to the return altitude, or stay higher if already above it
            self.rtl_altitude_z_m = max(self.ground_z_m + stack.rtl_altitude_m(), position[2])
            self.rtl_phase = "climb"
        target_z = self.rtl_altitude_z_m
        if self.rtl_phase == "climb":
            hold = self.hold_position_enu_m
            position_sp = np.array([hold[0], hold[1], target_z])
            if position[2] >= target_z - 0.5:
                self.rtl_phase = "return"
        elif self.rtl_phase == "return":
            to_home = home[:2] - position[:2]
            distance = float(np.linalg.norm(to_home))
            step = min(distance, stack.cruise_speed_mps() / max(stack.gains.xy_p, 1e-3))
            xy = position[:2] + (to_home / distance * step if distance > 1e-6 else 0.0)
            position_sp = np.array([xy[0], xy[1], target_z])
            if distance < 1.0:
                self.rtl_phase = "land"
                self.hold_position_enu_m = np.array([home[0], home[1], position[2]])
        else:
            hold = self.hold_position_enu_m
            position_sp = np.array([hold[0], hold[1], position[2]])
            q_sp, thrust = self.hold_attitude_thrust(
                dt_s,
                estimate,
                position_sp,
                self.hold_yaw_rad,
                np.array([0.0, 0.0, -stack.land_speed_mps()]),
            )
            return q_sp, thrust, None, 0.0
        q_sp, thrust = self.hold_attitude_thrust(dt_s, estimate, position_sp, self.hold_yaw_rad)
        return q_sp, thrust, None, 0.0

    def external(self, dt_s: float, estimate: Estimate) -> OuterLoopOutput:
        """Offboard / guided: follow the external setpoint (the personality turns
        attitude setpoints into attitude and thrust)."""
        stack = self.stack
        sp = stack.setpoint
        if sp.kind is SetpointKind.ATTITUDE or sp.kind is SetpointKind.RATES:
            return stack.attitude_thrust_from_setpoint(dt_s, estimate, sp)
        if sp.kind is SetpointKind.POSITION or sp.kind is SetpointKind.VELOCITY:
            velocity_ff: np.ndarray | None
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
            q_sp, thrust = self.hold_attitude_thrust(
                dt_s, estimate, position_sp, yaw, velocity_ff, sp.accel_enu_mps2
            )
            return q_sp, thrust, None, sp.yaw_rate_radps or 0.0
        # no setpoint yet: hold
        q_sp, thrust = self.hold_attitude_thrust(
            dt_s, estimate, self.hold_position_enu_m, self.hold_yaw_rad
        )
        return q_sp, thrust, None, 0.0


def _body_z_up(q_body_to_enu: np.ndarray) -> float:
    """World-z component of the body z axis (cos of the tilt)."""
    _w, x, y, _z = q_body_to_enu
    return float(1.0 - 2.0 * (x * x + y * y))
