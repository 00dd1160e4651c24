"""Virtual force -> attitude + collective thrust (exact inversion), and rate conversions.

The paper's printed ``phi_d`` (section 5.1) divides by ``sin(psi_d)`` and is singular at
zero yaw. With a z-up world, ZYX Euler angles and ``R = Rz(psi) Ry(theta) Rx(phi)`` the
thrust direction is ``R e3 = [c_psi s_theta c_phi + s_psi s_phi,
s_psi s_theta c_phi - c_psi s_phi, c_theta c_phi]``; for a force ``u1`` and yaw ``psi``:

* ``T = |u1|``
* ``phi = asin((u1x s_psi - u1y c_psi) / T)``
* ``theta = atan2(u1x c_psi + u1y s_psi, u1z)``

which is exact (``R e3 T == u1``) whenever ``u1z > 0``. Before inverting, the force is
clamped: the vertical component first (it keeps the vehicle in the air), then the
horizontal component to what the tilt limit and the remaining thrust allow (PX4's
priority in ``PositionControl::_velocityControl``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from pydantic import Field, model_validator

from offboard.configuration import StrictModel
from offboard.frames import quat_from_euler, wrap_pi

_MIN_THRUST_N = 1e-6


class TiltThrustLimits(StrictModel):
    """What the vehicle can be asked for: tilt from vertical and collective thrust."""

    tilt_max_rad: float = Field(default=math.radians(45.0), gt=0.0, lt=math.pi / 2)
    thrust_min_n: float = Field(default=0.0, ge=0.0)
    thrust_max_n: float = Field(default=1.0e4, gt=0.0)

    @model_validator(mode="after")
    def _ordered(self) -> TiltThrustLimits:
        if self.thrust_max_n <= self.thrust_min_n:
            raise ValueError("thrust_max_n must be greater than thrust_min_n")
        return self


class ThrustLimits(Protocol):
    """What :func:`force_to_attitude_thrust` reads of its limits."""

    @property
    def tilt_max_rad(self) -> float: ...

    @property
    def thrust_min_n(self) -> float: ...

    @property
    def thrust_max_n(self) -> float: ...


class CheckedLimits(NamedTuple):
    """Limits already known to be what :class:`TiltThrustLimits` accepts (a tuple: no
    validation per use, for a caller that checked them itself)."""

    tilt_max_rad: float
    thrust_min_n: float
    thrust_max_n: float


@dataclass(frozen=True)
class AttitudeThrustSetpoint:
    """An attitude-thrust setpoint that is always finite and within its limits."""

    q_body_to_enu: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    saturated: bool

    @property
    def force_world_enu_n(self) -> np.ndarray:
        """The world force this setpoint produces, ``R e3 T``."""
        cr, sr = math.cos(self.roll_rad), math.sin(self.roll_rad)
        cp, sp = math.cos(self.pitch_rad), math.sin(self.pitch_rad)
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        direction = np.array([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr])
        force: np.ndarray = direction * self.thrust_n
        return force


def _finite_component(value: float, bound: float) -> tuple[float, bool]:
    if math.isnan(value):
        return 0.0, True
    if math.isinf(value):
        return math.copysign(bound, value), True
    return value, False


def force_to_attitude_thrust(
    force_world_enu_n: np.ndarray, yaw_rad: float, limits: ThrustLimits
) -> AttitudeThrustSetpoint:
    """Attitude (roll, pitch at the given yaw) and thrust that produce ``force_world_enu_n``.

    Never raises and never returns a non-finite value: NaN components count as zero,
    infinite ones as the largest force in that direction, a non-finite yaw as zero —
    each of these, and every clamp that bites, sets ``saturated``.
    """
    saturated = False
    values = np.asarray(force_world_enu_n, dtype=float).reshape(-1)
    if values.shape != (3,):
        values = np.zeros(3)
        saturated = True
    fx, sat_x = _finite_component(float(values[0]), limits.thrust_max_n)
    fy, sat_y = _finite_component(float(values[1]), limits.thrust_max_n)
    fz, sat_z = _finite_component(float(values[2]), limits.thrust_max_n)
    saturated = saturated or sat_x or sat_y or sat_z
    if not math.isfinite(yaw_rad):
        yaw, saturated = 0.0, True
    else:
        yaw = wrap_pi(float(yaw_rad))

    # Vertical first: at least the minimum thrust, at most the maximum.
    fz_min = max(limits.thrust_min_n, _MIN_THRUST_N)
    if fz < fz_min:
        fz, saturated = fz_min, True
    elif fz > limits.thrust_max_n:
        fz, saturated = limits.thrust_max_n, True
    # Horizontal: what the tilt limit and the thrust left over allow.
    horizontal = math.hypot(fx, fy)
    horizontal_max = min(
        fz * math.tan(limits.tilt_max_rad),
        math.sqrt(max(limits.thrust_max_n**2 - fz**2, 0.0)),
    )
    if horizontal > horizontal_max:
        scale = horizontal_max / horizontal
        fx, fy, saturated = fx * scale, fy * scale, True

    thrust = math.sqrt(fx * fx + fy * fy + fz * fz)
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll = math.asin(max(-1.0, min(1.0, (fx * sy - fy * cy) / thrust)))
    pitch = math.atan2(fx * cy + fy * sy, fz)
    return AttitudeThrustSetpoint(
        q_body_to_enu=quat_from_euler(roll, pitch, yaw),
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        thrust_n=thrust,
        saturated=saturated,
    )


def euler_rates_to_body_rates(
    roll_rad: float, pitch_rad: float, euler_rates_radps: np.ndarray
) -> np.ndarray:
    """ZYX Euler-angle rates ``[phi_dot, theta_dot, psi_dot]`` -> body FLU rates."""
    phi_dot, theta_dot, psi_dot = euler_rates_radps
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    return np.array(
        [
            phi_dot - psi_dot * sp,
            theta_dot * cr + psi_dot * sr * cp,
            -theta_dot * sr + psi_dot * cr * cp,
        ]
    )


def body_rates_to_euler_rates(
    roll_rad: float, pitch_rad: float, omega_body_flu_radps: np.ndarray
) -> np.ndarray:
    """Body FLU rates -> ZYX Euler-angle rates (singular at pitch = +-90 deg)."""
    p, q, r = omega_body_flu_radps
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp = math.cos(pitch_rad)
    tp = math.tan(pitch_rad)
    return np.array([p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp])
