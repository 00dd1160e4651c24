"""One control tick, pure: state + reference + mass -> attitude/thrust setpoint.

``estimate -> AIPI-SMC (translational, world force) -> force_to_attitude_thrust
-> learned thrust map -> normalised thrust``, then the attitude setpoint is
slew-limited and everything is checked once more by :func:`check_setpoint`
before it may leave the process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.autopilot.telemetry import VehicleState
from offboard.control import (
    ControlInput,
    Controller,
    ControllerError,
    TiltThrustLimits,
    force_to_attitude_thrust,
    state_vector,
)
from offboard.estimation import GRAVITY_MPS2, HoverThrustEstimator, MassEstimate
from offboard.frames import (
    quat_conjugate,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_to_rotation_matrix,
)
from offboard.missions import HoverReference, ReferenceSample


class ControlFault(RuntimeError):
    """The control law produced something that must not be flown."""


@dataclass(frozen=True)
class StepLimits:
    max_tilt_rad: float
    min_thrust_norm: float
    max_thrust_norm: float
    max_attitude_rate_radps: float


@dataclass(frozen=True)
class Command:
    q_body_to_enu: np.ndarray
    thrust_norm: float
    thrust_n: float
    force_world_n: np.ndarray
    saturated: bool
    slew_limited: bool


def slew_limit(
    q_prev: np.ndarray, q_new: np.ndarray, max_angle_rad: float
) -> tuple[np.ndarray, bool]:
    """Rotate from ``q_prev`` towards ``q_new`` by at most ``max_angle_rad``."""
    delta = quat_multiply(quat_conjugate(q_prev), q_new)
    if delta[0] < 0:
        delta = -delta
    angle = 2.0 * math.acos(min(1.0, float(delta[0])))
    if angle <= max_angle_rad or angle < 1e-9:
        return q_new, False
    axis = delta[1:] / math.sin(angle / 2.0)
    half = max_angle_rad / 2.0
    partial = np.concatenate([[math.cos(half)], math.sin(half) * axis])
    return quat_normalize(quat_multiply(q_prev, partial)), True


def clamp_tilt(q_body_to_enu: np.ndarray, max_tilt_rad: float) -> tuple[np.ndarray, bool]:
    """Tip an attitude back to ``max_tilt_rad`` about the horizontal axis that keeps
    its heading, if it leans further (a slew between two admissible attitudes, or
    one started from the vehicle's own, may pass outside the cone)."""
    q = np.asarray(q_body_to_enu, float)
    body_z = quat_to_rotation_matrix(q)[:, 2]
    if float(body_z[2]) >= math.cos(max_tilt_rad) - 1e-9:
        return q, False
    horizontal = float(np.hypot(body_z[0], body_z[1]))
    if horizontal < 1e-9:  # upside down: no heading to keep, fall back to level
        return np.array([1.0, 0.0, 0.0, 0.0]), True
    tilt = math.atan2(horizontal, float(body_z[2]))
    axis = np.cross(body_z, np.array([0.0, 0.0, 1.0]))
    axis /= float(np.linalg.norm(axis))
    back = tilt - max_tilt_rad + 1e-6
    correction = np.concatenate([[math.cos(back / 2)], math.sin(back / 2) * axis])
    return quat_normalize(quat_multiply(correction, q)), True


def fill_level(mass: MassEstimate) -> float | None:
    """The tank's fill level for the controller (0..1): the estimate's own fill
    fraction where it has one, else the liquid's share of the total mass."""
    fill = getattr(mass, "fill_fraction", None)
    if fill is not None:
        return float(fill)
    if not (mass.total_mass_kg > 0.0 and math.isfinite(mass.liquid_mass_kg)):
        return None
    return min(max(mass.liquid_mass_kg / mass.total_mass_kg, 0.0), 1.0)


class ControlStep:
    """Controller + thrust model + limits; :meth:`compute` once per tick."""

    def __init__(
        self,
        controller: Controller | None,
        thrust_model: HoverThrustEstimator,
        limits: StepLimits,
        learn_thrust: bool = True,
    ) -> None:
        self.controller = controller
        self.thrust_model = thrust_model
        self.limits = limits
        self.learn_thrust = learn_thrust
        self._q_prev: np.ndarray | None = None
        self._last_thrust_norm: float | None = None
        self._last_thrust_n: float | None = None
        self._last_velocity: np.ndarray | None = None
        self._ground_thrust: float | None = None
        self._ground_ramp_rate = 0.0

    def reset(self, q_body_to_enu: np.ndarray | None = None) -> None:
        if self.controller is not None:
            self.controller.reset()
        self._q_prev = None if q_body_to_enu is None else np.asarray(q_body_to_enu, float)
        self._last_thrust_norm = None
        self._last_thrust_n = None
        self._last_velocity = None
        self._ground_thrust = None

    def warm_up(self, mass: MassEstimate) -> None:
        """Run the control law once on a synthetic hover and reset it: the first call
        of a JIT-compiled law loads (or compiles) its machine code, which must not
        happen inside the flight loop's first period."""
        ref = HoverReference(position_enu_m=np.array([0.0, 0.0, 1.0])).sample(0.0)
        state = VehicleState(
            0.0,
            0.0,
            np.array([0.0, 0.0, 1.0]),
            np.zeros(3),
            np.array([1.0, 0.0, 0.0, 0.0]),
            np.zeros(3),
            0.0,
        )
        for _ in range(3):
            self.compute(0.01, state, ref, mass)
        self.reset()

    def applied_force_n(self, state: VehicleState) -> np.ndarray | None:
        """The force the rotors produced over the last interval: the measured thrust
        axis times the thrust we sent (through the learned thrust map)."""
        if self._last_thrust_n is None:
            return None
        body_z = quat_to_rotation_matrix(state.q_body_to_enu)[:, 2]
        force: np.ndarray = body_z * self._last_thrust_n
        return force

    def learn(self, dt_s: float, state: VehicleState, mass: MassEstimate, airborne: bool) -> None:
        """Thrust-map learning from the thrust we sent last tick and the acceleration seen."""
        velocity = state.velocity_enu_mps
        if self._last_velocity is not None and self._last_thrust_norm is not None and dt_s > 0:
            accel_up = (velocity[2] - self._last_velocity[2]) / dt_s
            tilt_cos = float(quat_to_rotation_matrix(state.q_body_to_enu)[2, 2])
            if self.learn_thrust:
                self.thrust_model.update(
                    dt_s, self._last_thrust_norm, tilt_cos, accel_up, mass.total_mass_kg, airborne
                )
        self._last_velocity = velocity.copy()

    def compute(
        self, dt_s: float, state: VehicleState, ref: ReferenceSample, mass: MassEstimate
    ) -> Command:
        if self.controller is None:
            raise ControlFault("no control law: the autopilot's own position loop flies")
        # an observer (AIPI-SMC's) must integrate the force actually produced, not the
        # one asked for (the autopilot's attitude loop lags, our clamps bite):
        # docs/control.md
        inp = ControlInput(
            dt_s=dt_s,
            xi=state_vector(state.position_enu_m, state.velocity_enu_mps),
            xi_ref=state_vector(ref.position_enu_m, ref.velocity_enu_mps),
            accel_ref=ref.acceleration_enu_mps2,
            mass_kg=mass.total_mass_kg,
            mass_rate_kgps=mass.liquid_mass_rate_kgps,
            applied_input_prev=self.applied_force_n(state),
            fill_fraction=fill_level(mass),
        )
        try:
            force = self.controller.step(inp)
        except (ControllerError, ValueError, FloatingPointError) as exc:
            raise ControlFault(f"controller: {exc}") from exc
        except Exception as exc:  # a bug in a control law must still end in a hand-back
            raise ControlFault(f"controller failed: {type(exc).__name__}: {exc}") from exc
        force = np.asarray(force, dtype=float)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            raise ControlFault(f"controller returned a non-finite force {force!r}")
        k = self.thrust_model.thrust_scale_n
        limits = TiltThrustLimits(
            tilt_max_rad=self.limits.max_tilt_rad,
            thrust_min_n=self.limits.min_thrust_norm * k,
            thrust_max_n=self.limits.max_thrust_norm * k,
        )
        setpoint = force_to_attitude_thrust(force, ref.yaw_rad, limits)
        q = setpoint.q_body_to_enu
        slewed = False
        if self._q_prev is not None:
            q, slewed = slew_limit(self._q_prev, q, self.limits.max_attitude_rate_radps * dt_s)
        q, _ = clamp_tilt(q, self.limits.max_tilt_rad)
        self._q_prev = q
        thrust_norm = self.thrust_model.thrust_to_normalised(setpoint.thrust_n)
        thrust_norm = min(
            max(thrust_norm, self.limits.min_thrust_norm), self.limits.max_thrust_norm
        )
        self._last_thrust_norm = thrust_norm
        self._last_thrust_n = thrust_norm * k
        return Command(q, thrust_norm, setpoint.thrust_n, force, setpoint.saturated, slewed)

    def idle(self, q_body_to_enu: np.ndarray, thrust_norm: float = 0.0) -> Command:
        """A level-ish setpoint for the pre-stream and the ground (thrust as given)."""
        self._last_thrust_norm = thrust_norm
        self._last_thrust_n = None
        return Command(
            np.asarray(q_body_to_enu, float),
            thrust_norm,
            thrust_norm * self.thrust_model.thrust_scale_n,
            np.zeros(3),
            False,
            False,
        )

    def ground(self, dt_s: float, yaw_rad: float, ramp_s: float) -> Command:
        """On ground contact: no control law (its integrators stop where they are), the
        attitude goes level at the vehicle's heading (slew-limited) and the thrust
        ramps from the last one flown down to zero over ``ramp_s``."""
        level = quat_from_euler(0.0, 0.0, yaw_rad)
        q = level
        if self._q_prev is not None:
            q, _ = slew_limit(self._q_prev, level, self.limits.max_attitude_rate_radps * dt_s)
        q, _ = clamp_tilt(q, self.limits.max_tilt_rad)
        self._q_prev = q
        if self._ground_thrust is None:
            self._ground_thrust = self._last_thrust_norm or 0.0
            self._ground_ramp_rate = max(self._ground_thrust, 0.05) / max(ramp_s, 1e-3)
        self._ground_thrust = max(0.0, self._ground_thrust - self._ground_ramp_rate * dt_s)
        thrust = min(self._ground_thrust, self.limits.max_thrust_norm)
        self._last_thrust_norm = thrust
        self._last_thrust_n = None
        return Command(
            q, thrust, thrust * self.thrust_model.thrust_scale_n, np.zeros(3), False, False
        )

    def hover_thrust_norm(self, total_mass_kg: float) -> float:
        return total_mass_kg * GRAVITY_MPS2 / self.thrust_model.thrust_scale_n


def check_setpoint(
    q_ned_frd: np.ndarray, thrust: float, max_tilt_rad: float, max_thrust: float
) -> str | None:
    """The final guard: why this setpoint must not be sent, or None if it may."""
    q = np.asarray(q_ned_frd, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return "non-finite attitude setpoint"
    if abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
        return "attitude quaternion not unit length"
    if not math.isfinite(thrust):
        return "non-finite thrust"
    if not 0.0 <= thrust <= max_thrust + 1e-9:
        return f"thrust {thrust:.3f} outside 0..{max_thrust:.3f}"
    # tilt: the angle between body down (FRD z) and world down (NED z)
    tilt_cos = float(quat_to_rotation_matrix(q)[2, 2])
    if tilt_cos < math.cos(max_tilt_rad) - 1e-6:
        return f"tilt {math.degrees(math.acos(max(-1.0, tilt_cos))):.1f} deg above the limit"
    return None
