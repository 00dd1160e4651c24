"""The PX4-style inner loops in plain numpy: the slow path kept as the reference.

:mod:`vehicle_mock.autopilot.cascade` flies compiled kernels (numba) of the same
laws; these classes are the readable originals, line for line PX4's
``PositionControl``, ``AttitudeControl`` and ``RateControl`` over numpy, kept so the
tests can check that the compiled loops give the same outputs within floating-point
noise (``tests/vehicle_mock/autopilot/test_cascade_kernels.py``). Nothing flies them.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.control.common import checked_vector
from offboard.frames import quat_normalize
from vehicle_mock.autopilot.cascade import CascadeGains

_DEG = math.pi / 180.0


def _low_pass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """Discrete first-order low-pass coefficient (exact for a held input)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def _constrain_xy(v0: np.ndarray, v1: np.ndarray, max_norm: float) -> np.ndarray:
    """PX4 ``ControlMath::constrainXY``: limit ``|v0 + v1|``, giving ``v0`` priority."""
    total: np.ndarray = v0 + v1
    if np.linalg.norm(total) <= max_norm:
        return total
    norm0 = float(np.linalg.norm(v0))
    if norm0 >= max_norm or np.linalg.norm(v1 - v0) < 1e-3:
        along_v0: np.ndarray = v0 / norm0 * max_norm
        return along_v0
    u1 = v1 / float(np.linalg.norm(v1))
    if norm0 < 1e-3:
        along_v1: np.ndarray = u1 * max_norm
        return along_v1
    m = float(u1 @ v0)
    c = float(v0 @ v0) - max_norm * max_norm
    s = -m + math.sqrt(m * m - c)
    on_limit: np.ndarray = v0 + u1 * s
    return on_limit


def _limit_tilt(body_z: np.ndarray, max_angle_rad: float) -> np.ndarray:
    """PX4 ``ControlMath::limitTilt`` against world up."""
    cos_tilt = float(np.clip(body_z[2], -1.0, 1.0))
    angle = min(math.acos(cos_tilt), max_angle_rad)
    rejection = body_z - cos_tilt * np.array([0.0, 0.0, 1.0])
    norm = float(np.linalg.norm(rejection))
    if norm * norm < 1e-7:
        rejection, norm = np.array([1.0, 0.0, 0.0]), 1.0
    limited: np.ndarray = (
        math.cos(angle) * np.array([0.0, 0.0, 1.0]) + math.sin(angle) * rejection / norm
    )
    return limited


class ReferencePositionCascade:
    """Position P -> velocity PID -> acceleration setpoint (PX4 ``PositionControl``).

    Works in specific-force units (m/s^2) instead of PX4's normalised thrust: a
    normalised thrust ``t`` is ``t * g / hover_thrust`` here. The returned
    acceleration excludes gravity and already respects the tilt and thrust limits, so
    ``force = mass * (acc + [0, 0, g])`` can be sent as is.
    """

    def __init__(self, gains: CascadeGains | None = None) -> None:
        self.gains = gains or CascadeGains()
        g = self.gains
        self._pos_p = np.array([g.xy_p, g.xy_p, g.z_p])
        self._vel_p = np.array([g.xy_vel_p, g.xy_vel_p, g.z_vel_p])
        self._vel_i = np.array([g.xy_vel_i, g.xy_vel_i, g.z_vel_i])
        self._vel_d = np.array([g.xy_vel_d, g.xy_vel_d, g.z_vel_d])
        scale = g.gravity_mps2 / g.hover_thrust
        self._specific_thrust_min = max(g.thrust_min, 1e-3) * scale
        self._specific_thrust_max = g.thrust_max * scale
        self._xy_margin = g.thrust_xy_margin * scale
        self.reset()

    def reset(self) -> None:
        self.velocity_integral = np.zeros(3)
        self.velocity_sp_enu_mps = np.zeros(3)
        self.thrust_specific_enu_mps2 = np.array([0.0, 0.0, self.gains.gravity_mps2])
        self.saturated = False
        self._previous_velocity: np.ndarray | None = None
        self._velocity_derivative = np.zeros(3)

    def update(
        self,
        dt_s: float,
        position_enu_m: np.ndarray,
        velocity_enu_mps: np.ndarray,
        position_sp_enu_m: np.ndarray,
        velocity_ff_enu_mps: np.ndarray | None = None,
        accel_ff_enu_mps2: np.ndarray | None = None,
        acceleration_enu_mps2: np.ndarray | None = None,
    ) -> np.ndarray:
        """One cascade step; returns the acceleration setpoint (ENU, gravity excluded).

        ``acceleration_enu_mps2`` is the measured acceleration for the velocity D term
        (PX4's ``vel_dot``); without it the velocity is differentiated and low-passed
        at ``velocity_derivative_cutoff_hz``.
        """
        g = self.gains
        gravity = g.gravity_mps2
        dt = float(dt_s)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
        position = checked_vector("position_enu_m", position_enu_m, 3)
        velocity = checked_vector("velocity_enu_mps", velocity_enu_mps, 3)
        position_sp = checked_vector("position_sp_enu_m", position_sp_enu_m, 3)
        velocity_ff = (
            np.zeros(3)
            if velocity_ff_enu_mps is None
            else checked_vector("velocity_ff_enu_mps", velocity_ff_enu_mps, 3)
        )
        accel_ff = (
            np.zeros(3)
            if accel_ff_enu_mps2 is None
            else checked_vector("accel_ff_enu_mps2", accel_ff_enu_mps2, 3)
        )
        if acceleration_enu_mps2 is not None:
            self._velocity_derivative = checked_vector(
                "acceleration_enu_mps2", acceleration_enu_mps2, 3
            )
        elif self._previous_velocity is not None:
            raw = (velocity - self._previous_velocity) / dt
            alpha = _low_pass_alpha(dt, g.velocity_derivative_cutoff_hz)
            self._velocity_derivative = self._velocity_derivative + alpha * (
                raw - self._velocity_derivative
            )
        self._previous_velocity = velocity.copy()

        # _positionControl
        vel_sp_position = (position_sp - position) * self._pos_p
        vel_sp = velocity_ff + vel_sp_position
        vel_sp_xy = _constrain_xy(vel_sp_position[:2], velocity_ff[:2], g.xy_vel_max_mps)
        vel_sp_z = min(max(vel_sp[2], -g.z_vel_max_down_mps), g.z_vel_max_up_mps)
        vel_sp = np.array([vel_sp_xy[0], vel_sp_xy[1], vel_sp_z])
        self.velocity_sp_enu_mps = vel_sp

        # _velocityControl
        vel_error = vel_sp - velocity
        acc_sp = (
            accel_ff
            + vel_error * self._vel_p
            + self.velocity_integral
            - self._velocity_derivative * self._vel_d
        )
        # _accelerationControl: attitude from the horizontal demand against gravity.
        body_z = np.array([acc_sp[0], acc_sp[1], gravity])
        body_z = _limit_tilt(body_z / np.linalg.norm(body_z), g.tilt_max_rad)
        collective = (acc_sp[2] + gravity) / body_z[2]
        collective = max(collective, self._specific_thrust_min)
        thrust = body_z * collective

        # Vertical anti-windup (ENU: up is positive).
        if (thrust[2] <= self._specific_thrust_min and vel_error[2] <= 0.0) or (
            thrust[2] >= self._specific_thrust_max and vel_error[2] >= 0.0
        ):
            vel_error[2] = 0.0
        # Vertical priority with a horizontal margin.
        thrust_xy_norm = float(np.hypot(thrust[0], thrust[1]))
        thrust_max_sq = self._specific_thrust_max**2
        allocated_xy = min(thrust_xy_norm, self._xy_margin)
        thrust[2] = min(thrust[2], math.sqrt(thrust_max_sq - allocated_xy**2))
        thrust_max_xy_sq = thrust_max_sq - thrust[2] ** 2
        thrust_max_xy = math.sqrt(thrust_max_xy_sq) if thrust_max_xy_sq > 0.0 else 0.0
        saturated = False
        if thrust_xy_norm > thrust_max_xy:
            thrust[:2] = thrust[:2] / thrust_xy_norm * thrust_max_xy
            saturated = True
        # Tracking anti-windup for the horizontal integrator (Rundqwist 1990, as PX4).
        acc_xy_produced = thrust[:2]
        arw_gain = 2.0 / g.xy_vel_p if g.xy_vel_p > 0.0 else 0.0
        acc_xy = acc_sp[:2]
        acc_xy_limited = (
            acc_xy_produced if acc_xy @ acc_xy > acc_xy_produced @ acc_xy_produced else acc_xy
        )
        vel_error[:2] = vel_error[:2] - arw_gain * (acc_xy - acc_xy_limited)
        self.velocity_integral = self.velocity_integral + vel_error * self._vel_i * dt
        self.velocity_integral[2] = min(abs(self.velocity_integral[2]), gravity) * math.copysign(
            1.0, self.velocity_integral[2]
        )
        self.thrust_specific_enu_mps2 = thrust
        self.saturated = saturated or bool(
            np.linalg.norm(thrust - acc_sp - np.array([0.0, 0.0, gravity])) > 1e-9
        )
        acceleration: np.ndarray = thrust - np.array([0.0, 0.0, gravity])
        return acceleration


def quat_shortest_arc(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Quaternion rotating vector ``src`` onto ``dst`` by the shortest arc (PX4 matrix lib)."""
    cross = np.cross(src, dst)
    dot = float(src @ dst)
    if np.linalg.norm(cross) < 1e-5 and dot < 0.0:
        # Opposite vectors: any axis perpendicular to src, 180 deg.
        magnitudes = np.abs(src)
        if magnitudes[0] < magnitudes[1]:
            if magnitudes[0] < magnitudes[2]:
                axis = np.array([0.0, src[2], -src[1]])
            else:
                axis = np.array([src[1], -src[0], 0.0])
        elif magnitudes[1] < magnitudes[2]:
            axis = np.array([-src[2], 0.0, src[0]])
        else:
            axis = np.array([src[1], -src[0], 0.0])
        q = np.array([0.0, *axis])
    else:
        q = np.array([dot + math.sqrt(float(src @ src) * float(dst @ dst)), *cross])
    return quat_normalize(q)


class ReferenceAttitudeControl:
    """PX4 quaternion attitude controller: reduced (tilt-first) attitude, yaw weight."""

    def __init__(self, gains: CascadeGains | None = None) -> None:
        self.gains = gains or CascadeGains()
        g = self.gains
        self._yaw_weight = g.yaw_weight
        self._p = np.array([g.roll_p, g.pitch_p, g.yaw_p])
        # PX4 compensates the yaw weight's rescaling of the output in the yaw gain.
        if self._yaw_weight > 1e-4:
            self._p[2] /= self._yaw_weight
        self._rate_limit = np.array(
            [g.roll_rate_max_radps, g.pitch_rate_max_radps, g.yaw_rate_max_radps]
        )

    def reset(self) -> None:
        """Stateless; present for symmetry with the other loops."""

    def update(
        self,
        q_body_to_enu: np.ndarray,
        q_sp_body_to_enu: np.ndarray,
        yaw_rate_ff_radps: float = 0.0,
    ) -> np.ndarray:
        """Body FLU rate setpoint (rad/s) driving ``q_body_to_enu`` to the setpoint."""
        # Scalar quaternion algebra (tuples): the same operations as PX4's matrix
        # library, an order of magnitude cheaper than 4-element numpy arrays.
        q = _unit_tuple("q_body_to_enu", q_body_to_enu)
        qd = _unit_tuple("q_sp_body_to_enu", q_sp_body_to_enu)
        e_z = _dcm_z(q)
        e_z_d = _dcm_z(qd)
        qd_red = _shortest_arc(e_z, e_z_d)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            # Thrust exactly opposite: full attitude control already gives the answer.
            qd_red = qd
        else:
            qd_red = _qmul(qd_red, q)
        # Mix full and reduced attitude: only a fraction (yaw weight) of the yaw error.
        q_mix = _qmul(_qconj(qd_red), qd)
        if q_mix[0] < 0.0:
            q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
        w = min(max(q_mix[0], -1.0), 1.0)
        z = min(max(q_mix[3], -1.0), 1.0)
        yaw_w = self._yaw_weight
        qd = _qmul(
            qd_red, (math.cos(yaw_w * math.acos(w)), 0.0, 0.0, math.sin(yaw_w * math.asin(z)))
        )
        qe = _qmul(_qconj(q), qd)
        sign = -2.0 if qe[0] < 0.0 else 2.0
        gain = self._p
        rate_sp = np.array([sign * qe[1] * gain[0], sign * qe[2] * gain[1], sign * qe[3] * gain[2]])
        yaw_rate_ff = float(yaw_rate_ff_radps)
        if math.isfinite(yaw_rate_ff):
            # World-up axis expressed in body axes (third row of R), times the yaw rate.
            qw, qx, qy, qz = q
            up_in_body = np.array(
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]
            )
            rate_sp = rate_sp + up_in_body * yaw_rate_ff
        limited: np.ndarray = np.clip(rate_sp, -self._rate_limit, self._rate_limit)
        return limited


Quat = tuple[float, float, float, float]


def _unit_tuple(name: str, value: np.ndarray) -> Quat:
    w, x, y, z = (float(v) for v in checked_vector(name, value, 4))
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-9:
        raise ValueError(f"{name} has zero norm")
    return (w / norm, x / norm, y / norm, z / norm)


def _qmul(a: Quat, b: Quat) -> Quat:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def _qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _dcm_z(q: Quat) -> tuple[float, float, float]:
    """Third column of the rotation matrix: the body z axis in world axes."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def _shortest_arc(src: tuple[float, float, float], dst: tuple[float, float, float]) -> Quat:
    q = quat_shortest_arc(np.array(src), np.array(dst)) if _nearly_opposite(src, dst) else None
    if q is not None:
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    ns = src[0] ** 2 + src[1] ** 2 + src[2] ** 2
    nd = dst[0] ** 2 + dst[1] ** 2 + dst[2] ** 2
    w = dot + math.sqrt(ns * nd)
    norm = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / norm, cx / norm, cy / norm, cz / norm)


def _nearly_opposite(src: tuple[float, float, float], dst: tuple[float, float, float]) -> bool:
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    return math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0


class ReferenceRateControl:
    """PX4 rate PID on normalised torque, scaled to N m per axis by ``torque_scale_nm``.

    Anti-windup as PX4: the integrator does not grow further in a direction in which the
    output is saturated, its gain fades for large errors (``i_factor``), and it is
    clamped to ``*_rate_int_lim``. The D term acts on the measured angular acceleration
    (rate differentiated and low-passed at ``rate_derivative_cutoff_hz``).
    """

    def __init__(
        self, gains: CascadeGains | None = None, torque_scale_nm: np.ndarray | None = None
    ) -> None:
        self.gains = gains or CascadeGains()
        g = self.gains
        scale = torque_scale_nm if torque_scale_nm is not None else g.torque_scale_nm
        if scale is None:
            raise ValueError("RateControl needs torque_scale_nm (the vehicle's max torque)")
        self.torque_scale_nm = checked_vector("torque_scale_nm", scale, 3)
        if np.any(self.torque_scale_nm <= 0.0):
            raise ValueError(f"torque_scale_nm must be positive, got {self.torque_scale_nm!r}")
        self._p = np.array([g.roll_rate_p, g.pitch_rate_p, g.yaw_rate_p])
        self._i = np.array([g.roll_rate_i, g.pitch_rate_i, g.yaw_rate_i])
        self._d = np.array([g.roll_rate_d, g.pitch_rate_d, g.yaw_rate_d])
        self._int_lim = np.array([g.roll_rate_int_lim, g.pitch_rate_int_lim, g.yaw_rate_int_lim])
        self.reset()

    def reset(self) -> None:
        self.rate_integral = np.zeros(3)
        self.torque_normalised = np.zeros(3)
        self.saturated_positive = np.zeros(3, dtype=bool)
        self.saturated_negative = np.zeros(3, dtype=bool)
        self._previous_rate: np.ndarray | None = None
        self._angular_accel = np.zeros(3)

    def set_saturation(self, positive: np.ndarray, negative: np.ndarray) -> None:
        """Saturation reported by the mixer (PX4 control allocator), per axis."""
        self.saturated_positive = np.asarray(positive, dtype=bool).copy()
        self.saturated_negative = np.asarray(negative, dtype=bool).copy()

    def update(
        self,
        dt_s: float,
        omega_flu_radps: np.ndarray,
        rate_sp_flu_radps: np.ndarray,
        landed: bool = False,
    ) -> np.ndarray:
        """Body torque (N m, FLU) from the rate error; the output is within the scale."""
        dt = float(dt_s)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
        rate = checked_vector("omega_flu_radps", omega_flu_radps, 3)
        rate_sp = checked_vector("rate_sp_flu_radps", rate_sp_flu_radps, 3)
        if self._previous_rate is not None:
            raw = (rate - self._previous_rate) / dt
            alpha = _low_pass_alpha(dt, self.gains.rate_derivative_cutoff_hz)
            self._angular_accel = self._angular_accel + alpha * (raw - self._angular_accel)
        self._previous_rate = rate.copy()

        rate_error = rate_sp - rate
        torque = self._p * rate_error + self.rate_integral - self._d * self._angular_accel
        # The output itself is limited to [-1, 1]; that limit also counts as saturation.
        positive = self.saturated_positive | (torque >= 1.0)
        negative = self.saturated_negative | (torque <= -1.0)
        torque = np.clip(torque, -1.0, 1.0)
        if not landed:
            error = np.where(positive, np.minimum(rate_error, 0.0), rate_error)
            error = np.where(negative, np.maximum(error, 0.0), error)
            i_factor = np.maximum(0.0, 1.0 - (error / math.radians(400.0)) ** 2)
            candidate = self.rate_integral + i_factor * self._i * error * dt
            self.rate_integral = np.where(
                np.isfinite(candidate),
                np.clip(candidate, -self._int_lim, self._int_lim),
                self.rate_integral,
            )
        self.torque_normalised = torque
        torque_nm: np.ndarray = torque * self.torque_scale_nm
        return torque_nm
