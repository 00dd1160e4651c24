"""One control tick, pure: state + reference + mass -> attitude/thrust setpoint.

``estimate -> AIPI-SMC (translational, world force) -> force_to_attitude_thrust
-> learned thrust map -> normalised thrust`` (with the optional slosh stage of
``offboard.control.shaping`` on the reference or the force), then the attitude setpoint is
slew-limited and everything is checked once more by :func:`offboard.wire.check_setpoint`
before it may leave the process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from offboard import vec
from offboard.control import (
    ControlInput,
    Controller,
    ControllerError,
    TiltThrustLimits,
    force_to_attitude_thrust,
    state_vector,
)
from offboard.control.mapping import CheckedLimits, ThrustLimits
from offboard.control.shaping import SloshShaper
from offboard.estimation import GRAVITY_MPS2, HoverThrustEstimator, MassEstimate
from offboard.estimation.attitude_response import (
    AttitudeResponseConfig,
    AttitudeResponseEstimator,
    tilt_vector,
)
from offboard.estimation.delay import (
    CommandHistory,
    PredictorConfig,
    SentCommand,
    StatePredictor,
)
from offboard.frames import (
    body_z_axis,
    body_z_up,
    quat_conjugate,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_to_rotation_matrix,
)
from offboard.missions import HoverReference, ReferenceSample
from offboard.state import VehicleState


class ControlFault(RuntimeError):
    """The control law produced something that must not be flown."""


@dataclass(frozen=True)
class StepLimits:
    max_tilt_rad: float
    min_thrust_norm: float
    max_thrust_norm: float
    max_attitude_rate_radps: float


@dataclass(frozen=True)
class LagCompensation:
    """How the tick leads the autopilot's attitude lag (docs/control.md, "Through the
    attitude lag"). ``off`` with no rate feed-forward leaves the tick as it was."""

    mode: Literal["off", "fixed", "identified"] = "off"
    time_constant_s: float = 0.15  # fixed: the lag; identified: the prior
    delay_s: float = 0.0
    lead_source: Literal["command", "reference"] = "command"
    max_lead_rad: float = math.radians(10.0)
    rate_feedforward: bool = False
    derivative_filter_s: float = 0.2  # first-order filter on the tilt-rate / jerk estimate


@dataclass(frozen=True)
class LinkDelay:
    """How the tick accounts for the link's round trip (docs/control.md, "Through the
    link's delay"). ``delay_s = 0`` leaves the tick as it was; ``measured`` lets the
    flight set the delay from the TIMESYNC round trip (:meth:`ControlStep.set_link_delay`).
    ``align`` only hands the observers the command that produced the state received;
    ``predict`` also propagates that state over the commands still in flight."""

    delay_s: float = 0.0
    measured: bool = False
    mode: Literal["align", "predict"] = "predict"
    max_delay_s: float = 0.5
    predictor: PredictorConfig = field(default_factory=PredictorConfig)


@dataclass(frozen=True)
class Command:
    q_body_to_enu: np.ndarray
    thrust_norm: float
    thrust_n: float
    force_world_n: np.ndarray
    saturated: bool
    slew_limited: bool
    # body-rate feed-forward (FLU, rad/s) to send with the attitude; None: rates ignored
    body_rate_flu_radps: np.ndarray | None = None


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
    body_z = body_z_axis(q)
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


class ControlStep:
    """Controller + thrust model + limits; :meth:`compute` once per tick."""

    def __init__(
        self,
        controller: Controller | None,
        thrust_model: HoverThrustEstimator,
        limits: StepLimits,
        learn_thrust: bool = True,
        shaper: SloshShaper | None = None,
        lag: LagCompensation | None = None,
        link: LinkDelay | None = None,
        rates_reach_attitude_loop: bool = True,
    ) -> None:
        """``rates_reach_attitude_loop``: the stack adds roll/pitch rate feed-forward to its
        attitude loop (ArduPilot; PX4 drops them when an attitude is given), from the
        stack's traits (:mod:`offboard.wire`)."""
        self.controller = controller
        self.shaper = shaper
        self.thrust_model = thrust_model
        self.limits = limits
        self.learn_thrust = learn_thrust
        self.lag = lag or LagCompensation()
        self.rates_reach_attitude_loop = rates_reach_attitude_loop
        self.attitude_response: AttitudeResponseEstimator | None = None
        self._reset_lag()
        self.link = link or LinkDelay()
        self.link_delay_s = min(max(self.link.delay_s, 0.0), self.link.max_delay_s)
        self.predictor = StatePredictor(self.link.predictor)
        self._sent = CommandHistory(256)
        self._reset_link()
        self._q_prev: np.ndarray | None = None
        self._last_thrust_norm: float | None = None
        self._last_thrust_n: float | None = None
        self._last_velocity: np.ndarray | None = None
        self._ground_thrust: float | None = None
        self._ground_ramp_rate = 0.0

    def reset(self, q_body_to_enu: np.ndarray | None = None) -> None:
        if self.controller is not None:
            self.controller.reset()
        if self.shaper is not None:
            self.shaper.reset()
        self._q_prev = None if q_body_to_enu is None else np.asarray(q_body_to_enu, float)
        self._last_thrust_norm = None
        self._last_thrust_n = None
        self._last_velocity = None
        self._ground_thrust = None
        self._reset_lag()
        self._reset_link()

    def _reset_lag(self) -> None:
        self._accel_ref_prev: np.ndarray | None = None
        self._jerk_f = np.zeros(3)
        self._z_des_prev: np.ndarray | None = None
        self._tilt_rate_f = np.zeros(3)
        if self.attitude_response is not None:
            self.attitude_response.restart()

    def _reset_link(self) -> None:
        self._sent.clear()
        self.predictor.reset()
        self._offset_prev: list[float] | None = None
        self._mass_prev: float | None = None

    def set_link_delay(self, round_trip_s: float) -> None:
        """The round trip measured on the link (``control.link_delay_s = "measured"``);
        ignored unless the profile asks for it or if not finite; bounded."""
        if not self.link.measured or not math.isfinite(round_trip_s):
            return
        self.link_delay_s = min(max(float(round_trip_s), 0.0), self.link.max_delay_s)

    def delay_ticks(self, dt_s: float) -> int:
        """The round trip in control ticks (0: no delay handling, today's tick)."""
        if dt_s <= 0.0 or self.link_delay_s <= 0.0:
            return 0
        return min(round(self.link_delay_s / dt_s), self._sent.capacity - 1)

    def aligned_command(self, ticks: int) -> SentCommand | None:
        """The command whose interval ended when the state now received was measured:
        sent ``ticks + 1`` ticks ago (the last one when there is no delay)."""
        return self._sent.ago(ticks)

    def aligned_applied_force_n(self, state: VehicleState, ticks: int) -> np.ndarray | None:
        """:meth:`applied_force_n` with the thrust sent one round trip (``ticks``)
        earlier than the last: the measured thrust axis (of the state received) times
        the thrust that was then acting."""
        sent = self.aligned_command(ticks)
        if sent is None or sent.thrust_n is None:
            return None
        body_z = body_z_axis(state.q_body_to_enu)
        force: np.ndarray = body_z * sent.thrust_n
        return force

    def predicted_input(
        self,
        dt_s: float,
        state: VehicleState,
        ticks: int,
        applied: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Position, velocity and the observers' applied input for a law acting on the
        state at the time its command lands (Smith predictor).

        The received state is propagated over the ``ticks`` commands in flight. The
        applied input is shifted by the change of the prediction's velocity offset
        (times the mass the law was told last tick), so that an observer fed the
        predicted velocity sees, to the bit, the residual it would see on the measured
        one with the aligned input: the prediction is never taken for a disturbance."""
        position, velocity = state.position_enu_m, state.velocity_enu_mps
        aligned = self.aligned_command(ticks)
        self.predictor.observe(
            dt_s, velocity, applied, aligned.mass_kg if aligned is not None else math.nan
        )
        try:
            p_pred, v_pred = self.predictor.predict(position, velocity, self._sent.newest(ticks))
        except ValueError as exc:
            raise ControlFault(f"state predictor: {exc}") from exc
        # in floats, the arrays' arithmetic in its order (3-vectors: numpy's dispatch
        # was most of the cost)
        v_now, v_ahead = velocity.tolist(), v_pred.tolist()
        offset = [v_ahead[i] - v_now[i] for i in range(3)]
        offset_prev, self._offset_prev = self._offset_prev, offset
        if applied is not None and offset_prev is not None and self._mass_prev is not None:
            a, mass = applied.tolist(), self._mass_prev
            applied = np.array(
                [a[i] + mass * (offset[i] - offset_prev[i]) / dt_s for i in range(3)]
            )
        elif applied is not None and offset_prev is None:
            applied = None  # first predicted tick: nothing consistent to hand over
        return p_pred, v_pred, applied

    def _record_sent(
        self, dt_s: float, q_axis: np.ndarray, thrust_norm: float, thrust_n: float, mass_kg: float
    ) -> None:
        force = body_z_axis(q_axis) * thrust_n
        self._sent.push(SentCommand(force, thrust_n, thrust_norm, mass_kg, dt_s))

    def lead_s(self) -> float:
        """How far ahead the attitude is sent: the lag's time constant plus its delay
        (identified, or the profile's), less the time constant when the stack's attitude
        loop takes the rate feed-forward (which then cancels the first-order part)."""
        lag = self.lag
        if lag.mode == "off":
            return 0.0
        tau, delay = lag.time_constant_s, lag.delay_s
        if lag.mode == "identified" and self.attitude_response is not None:
            response = self.attitude_response.estimate()
            tau, delay = response.tau_s, response.delay_s
        if lag.rate_feedforward and self.rates_reach_attitude_loop:
            return delay
        return tau + delay

    def compensate_lag(
        self,
        dt_s: float,
        state: VehicleState,
        ref: ReferenceSample,
        q_des: np.ndarray,
        force_world_n: np.ndarray,
        mass_kg: float,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The attitude to send so that the autopilot's lagged response meets ``q_des``,
        and the body-rate feed-forward (None unless asked for).

        The thrust axis must turn at ``omega = z_b x jerk / |a|`` (``a`` the specific
        thrust) to follow the reference; the attitude is sent rotated ahead by
        ``lead_s * omega`` (bounded by ``max_lead_rad``; the slew and tilt limits apply
        after this). With ``lead_source = "command"`` the rotation rate is the filtered
        derivative of the desired thrust axis itself."""
        lag = self.lag
        if dt_s <= 0.0:
            return q_des, None
        if lag.mode == "identified":
            if self.attitude_response is None:
                self.attitude_response = AttitudeResponseEstimator(
                    AttitudeResponseConfig(
                        dt_s=dt_s, tau_prior_s=lag.time_constant_s, delay_prior_s=lag.delay_s
                    )
                )
            if self._q_prev is not None:
                self.attitude_response.update(
                    tilt_vector(self._q_prev), tilt_vector(state.q_body_to_enu)
                )
        alpha = dt_s / (lag.derivative_filter_s + dt_s)
        accel = ref.acceleration_enu_mps2
        if self._accel_ref_prev is not None:
            self._jerk_f += alpha * ((accel - self._accel_ref_prev) / dt_s - self._jerk_f)
        self._accel_ref_prev = accel.copy()
        z_des = body_z_axis(q_des)
        force_n = vec.norm(np.asarray(force_world_n, dtype=float))
        specific = max(force_n / mass_kg, 0.5 * GRAVITY_MPS2)
        omega_ref = np.cross(z_des, self._jerk_f) / specific  # world, rad/s
        if self._z_des_prev is not None:
            turn = np.cross(self._z_des_prev, z_des) / dt_s
            self._tilt_rate_f += alpha * (turn - self._tilt_rate_f)
        self._z_des_prev = z_des
        q_cmd = q_des
        lead = self.lead_s()
        if lead > 0.0:
            omega = omega_ref if lag.lead_source == "reference" else self._tilt_rate_f
            theta = lead * omega
            angle = vec.norm(theta)
            if angle > lag.max_lead_rad:
                theta *= lag.max_lead_rad / angle
                angle = lag.max_lead_rad
            if angle > 1e-12:
                axis = theta / angle
                turn_q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
                q_cmd = quat_normalize(quat_multiply(turn_q, q_des))
        if not lag.rate_feedforward:
            return q_cmd, None
        omega_world = omega_ref + np.array([0.0, 0.0, ref.yaw_rate_radps])
        rates = quat_to_rotation_matrix(q_cmd).T @ omega_world
        limit = self.limits.max_attitude_rate_radps
        norm = vec.norm(rates)
        if norm > limit:
            rates *= limit / norm
        return q_cmd, rates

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
        body_z = body_z_axis(state.q_body_to_enu)
        force: np.ndarray = body_z * self._last_thrust_n
        return force

    def learn(self, dt_s: float, state: VehicleState, mass: MassEstimate, airborne: bool) -> None:
        """Thrust-map learning from the thrust we sent last tick and the acceleration seen."""
        velocity = state.velocity_enu_mps
        thrust_norm = self._last_thrust_norm
        ticks = self.delay_ticks(dt_s)
        if ticks:  # the thrust that produced the velocity received, one round trip back
            aligned = self.aligned_command(ticks)
            thrust_norm = None if aligned is None else aligned.thrust_norm
        if self._last_velocity is not None and thrust_norm is not None and dt_s > 0:
            accel_up = (velocity[2] - self._last_velocity[2]) / dt_s
            tilt_cos = body_z_up(state.q_body_to_enu)
            if self.learn_thrust:
                self.thrust_model.update(
                    dt_s, thrust_norm, tilt_cos, accel_up, mass.total_mass_kg, airborne
                )
        self._last_velocity = velocity.copy()

    def compute(
        self, dt_s: float, state: VehicleState, ref: ReferenceSample, mass: MassEstimate
    ) -> Command:
        if self.controller is None:
            raise ControlFault("no control law: the autopilot's own position loop flies")
        ref = self._shaped_reference(dt_s, ref, mass)
        # an observer (AIPI-SMC's) must integrate the force actually produced, not the
        # one asked for (the autopilot's attitude loop lags, our clamps bite):
        # docs/control.md
        position, velocity = state.position_enu_m, state.velocity_enu_mps
        ticks = self.delay_ticks(dt_s)
        if ticks == 0:
            applied = self.applied_force_n(state)
        else:  # the link's round trip (docs/control.md, "Through the link's delay")
            applied = self.aligned_applied_force_n(state, ticks)
            if self.link.mode == "predict":
                position, velocity, applied = self.predicted_input(dt_s, state, ticks, applied)
        inp = ControlInput(
            dt_s=dt_s,
            xi=state_vector(position, velocity),
            xi_ref=state_vector(ref.position_enu_m, ref.velocity_enu_mps),
            accel_ref=ref.acceleration_enu_mps2,
            mass_kg=mass.total_mass_kg,
            mass_rate_kgps=mass.liquid_mass_rate_kgps,
            applied_input_prev=applied,
            fill_fraction=mass.fill_fraction,
        )
        try:
            force = self.controller.step(inp)
        except (ControllerError, ValueError, FloatingPointError) as exc:
            raise ControlFault(f"controller: {exc}") from exc
        except Exception as exc:  # a bug in a control law must still end in a hand-back
            raise ControlFault(f"controller failed: {type(exc).__name__}: {exc}") from exc
        force = np.asarray(force, dtype=float)
        if force.shape != (3,) or not vec.all_finite(force):
            raise ControlFault(f"controller returned a non-finite force {force!r}")
        force = self._shaped_force(dt_s, force, ref, mass)
        k = self.thrust_model.thrust_scale_n
        setpoint = force_to_attitude_thrust(force, ref.yaw_rad, self._force_limits(k))
        q = setpoint.q_body_to_enu
        rates: np.ndarray | None = None
        if self.lag.mode != "off" or self.lag.rate_feedforward:
            q, rates = self.compensate_lag(dt_s, state, ref, q, force, mass.total_mass_kg)
            if rates is not None and not vec.all_finite(rates):
                raise ControlFault(f"non-finite body-rate feed-forward {rates!r}")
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
        self._mass_prev = mass.total_mass_kg
        # the attitude the vehicle is to hold: the one sent, or the lead's target
        q_axis = q if self.lag.mode == "off" else setpoint.q_body_to_enu
        self._record_sent(dt_s, q_axis, thrust_norm, thrust_norm * k, mass.total_mass_kg)
        return Command(q, thrust_norm, setpoint.thrust_n, force, setpoint.saturated, slewed, rates)

    def _force_limits(self, thrust_scale_n: float) -> ThrustLimits:
        """The force mapping's limits at this thrust scale: what ``TiltThrustLimits``
        would accept, checked here in floats (the scale moves every tick the thrust map
        learns); anything else goes through its validation, which raises as before."""
        tilt = float(self.limits.max_tilt_rad)
        low = float(self.limits.min_thrust_norm * thrust_scale_n)
        high = float(self.limits.max_thrust_norm * thrust_scale_n)
        if 0.0 < tilt < math.pi / 2 and 0.0 <= low < high and math.isfinite(high):
            return CheckedLimits(tilt, low, high)
        return TiltThrustLimits(tilt_max_rad=tilt, thrust_min_n=low, thrust_max_n=high)

    def _shaped_reference(
        self, dt_s: float, ref: ReferenceSample, mass: MassEstimate
    ) -> ReferenceSample:
        """The slosh stage on the reference (``control.shaper = "zv"``), else ``ref``."""
        if self.shaper is None:
            return ref
        return self.shaper.shape_reference(dt_s, ref, mass.liquid_volume_l)

    def _shaped_force(
        self, dt_s: float, force: np.ndarray, ref: ReferenceSample, mass: MassEstimate
    ) -> np.ndarray:
        """The slosh stage on the commanded force (``control.shaper = "notch"``)."""
        if self.shaper is None:
            return force
        return self.shaper.shape_force(dt_s, force, ref.yaw_rad, mass.liquid_volume_l)

    def idle(self, q_body_to_enu: np.ndarray, thrust_norm: float = 0.0) -> Command:
        """A level-ish setpoint for the pre-stream and the ground (thrust as given)."""
        self._last_thrust_norm = thrust_norm
        self._last_thrust_n = None
        self._reset_link()  # the law's history restarts with its first tick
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
        self._reset_link()
        return Command(
            q, thrust, thrust * self.thrust_model.thrust_scale_n, np.zeros(3), False, False
        )

    def hover_thrust_norm(self, total_mass_kg: float) -> float:
        return total_mass_kg * GRAVITY_MPS2 / self.thrust_model.thrust_scale_n
