"""Compiled (numba) steps of the PX4-style inner loops in :mod:`.cascade`.

The same arithmetic, in the same order, as the plain-numpy originals kept in
:mod:`.cascade_reference`, on scalars: a loop at 500 Hz spends microseconds here
instead of tens of microseconds in small-array numpy calls. Each kernel works in
place on its loop's state array and returns 0, or a code naming the first input
that is not finite (the Python wrapper then raises the library's error for it).

Layouts (indices below) are private to :mod:`.cascade`.

    python -m vehicle_mock.autopilot.cascade_kernels   # compile into numba's cache
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

# --- attitude: gains -------------------------------------------------------------
A_P = 0  # 3: roll, pitch, yaw P (yaw already divided by the yaw weight)
A_YAW_WEIGHT = 3
A_RATE_LIMIT = 4  # 3
N_ATTITUDE = 7

# --- rate PID: gains and state ---------------------------------------------------
R_P = 0
R_I = 3
R_D = 6
R_INT_LIM = 9
R_SCALE = 12
R_CUTOFF_HZ = 15
N_RATE_GAINS = 16

RS_INTEGRAL = 0
RS_ACCEL = 3
RS_PREVIOUS = 6
RS_HAS_PREVIOUS = 9
RS_SAT_POS = 10
RS_SAT_NEG = 13
RS_TORQUE_NORM = 16
N_RATE_STATE = 19

# --- position cascade: gains and state -------------------------------------------
P_POS_P = 0
P_VEL_P = 3
P_VEL_I = 6
P_VEL_D = 9
P_GRAVITY = 12
P_XY_VEL_MAX = 13
P_Z_VEL_MAX_DOWN = 14
P_Z_VEL_MAX_UP = 15
P_TILT_MAX = 16
P_THRUST_MIN = 17  # specific thrust, m/s^2
P_THRUST_MAX = 18
P_XY_MARGIN = 19
P_VEL_D_CUTOFF_HZ = 20
P_XY_VEL_P = 21  # the horizontal velocity P (for the anti-windup gain)
N_POSITION_GAINS = 22

PS_INTEGRAL = 0
PS_VEL_SP = 3
PS_THRUST = 6
PS_SATURATED = 9
PS_PREVIOUS = 10
PS_HAS_PREVIOUS = 13
PS_VEL_DERIV = 14
N_POSITION_STATE = 17

# status codes: which input was not finite (or had no norm)
OK = 0
BAD_Q = 1
BAD_Q_SP = 2
ZERO_Q = 3
ZERO_Q_SP = 4
BAD_RATE = 5
BAD_RATE_SP = 6
BAD_POSITION = 7
BAD_VELOCITY = 8
BAD_POSITION_SP = 9
BAD_VELOCITY_FF = 10
BAD_ACCEL_FF = 11
BAD_ACCELERATION = 12

_RATE_I_FADE = math.radians(400.0)


@njit(cache=True)
def _finite(v: np.ndarray) -> bool:
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            break
    else:
        return True
    return False


@njit(cache=True)
def _qmul(
    w1: float, x1: float, y1: float, z1: float, w2: float, x2: float, y2: float, z2: float
) -> tuple[float, float, float, float]:
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


@njit(cache=True)
def _opposite_arc(
    sx: float, sy: float, sz: float
) -> tuple[float, float, float, float]:  # pragma: no cover - exercised through the kernel
    """180 degrees about an axis perpendicular to src (PX4 matrix lib's choice)."""
    ax, ay, az = abs(sx), abs(sy), abs(sz)
    if ax < ay:
        if ax < az:
            a0, a1, a2 = 0.0, sz, -sy
        else:
            a0, a1, a2 = sy, -sx, 0.0
    elif ay < az:
        a0, a1, a2 = -sz, 0.0, sx
    else:
        a0, a1, a2 = sy, -sx, 0.0
    norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    return (0.0, a0 / norm, a1 / norm, a2 / norm)


@njit(cache=True)
def attitude_step(
    q_in: np.ndarray, qd_in: np.ndarray, yaw_rate_ff: float, gains: np.ndarray, out: np.ndarray
) -> int:
    """PX4 AttitudeControl::update: body rate setpoint into ``out`` (3)."""
    if not _finite(q_in):
        return BAD_Q
    if not _finite(qd_in):
        return BAD_Q_SP
    w, x, y, z = q_in[0], q_in[1], q_in[2], q_in[3]
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-9:
        return ZERO_Q
    qw, qx, qy, qz = w / norm, x / norm, y / norm, z / norm
    w, x, y, z = qd_in[0], qd_in[1], qd_in[2], qd_in[3]
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-9:
        return ZERO_Q_SP
    dw, dx, dy, dz = w / norm, x / norm, y / norm, z / norm
    # body z axes in world axes (third columns of the rotation matrices)
    s0 = 2 * (qx * qz + qw * qy)
    s1 = 2 * (qy * qz - qw * qx)
    s2 = 1 - 2 * (qx * qx + qy * qy)
    d0 = 2 * (dx * dz + dw * dy)
    d1 = 2 * (dy * dz - dw * dx)
    d2 = 1 - 2 * (dx * dx + dy * dy)
    cx = s1 * d2 - s2 * d1
    cy = s2 * d0 - s0 * d2
    cz = s0 * d1 - s1 * d0
    dot = s0 * d0 + s1 * d1 + s2 * d2
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
        rw, rx, ry, rz = _opposite_arc(s0, s1, s2)
    else:
        ns = s0**2 + s1**2 + s2**2
        nd = d0**2 + d1**2 + d2**2
        rw = dot + math.sqrt(ns * nd)
        norm = math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
        rw, rx, ry, rz = rw / norm, cx / norm, cy / norm, cz / norm
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        # thrust exactly opposite: full attitude control already gives the answer
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        rw, rx, ry, rz = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)
    # mix full and reduced attitude: only a fraction (yaw weight) of the yaw error
    mw, mx, my, mz = _qmul(rw, -rx, -ry, -rz, dw, dx, dy, dz)
    if mw < 0.0:
        mw, mx, my, mz = -mw, -mx, -my, -mz
    mw = min(max(mw, -1.0), 1.0)
    mz = min(max(mz, -1.0), 1.0)
    yaw_w = gains[A_YAW_WEIGHT]
    dw, dx, dy, dz = _qmul(
        rw, rx, ry, rz, math.cos(yaw_w * math.acos(mw)), 0.0, 0.0, math.sin(yaw_w * math.asin(mz))
    )
    ew, ex, ey, ez = _qmul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
    sign = -2.0 if ew < 0.0 else 2.0
    r0 = sign * ex * gains[A_P]
    r1 = sign * ey * gains[A_P + 1]
    r2 = sign * ez * gains[A_P + 2]
    if math.isfinite(yaw_rate_ff):
        # world-up axis in body axes (third row of R), times the yaw rate
        r0 = r0 + 2 * (qx * qz - qw * qy) * yaw_rate_ff
        r1 = r1 + 2 * (qy * qz + qw * qx) * yaw_rate_ff
        r2 = r2 + (1 - 2 * (qx * qx + qy * qy)) * yaw_rate_ff
    lim = gains[A_RATE_LIMIT]
    out[0] = min(max(r0, -lim), lim)
    lim = gains[A_RATE_LIMIT + 1]
    out[1] = min(max(r1, -lim), lim)
    lim = gains[A_RATE_LIMIT + 2]
    out[2] = min(max(r2, -lim), lim)
    return OK


@njit(cache=True)
def rate_step(
    state: np.ndarray,
    gains: np.ndarray,
    rate: np.ndarray,
    rate_sp: np.ndarray,
    dt: float,
    landed: bool,
    out: np.ndarray,
) -> int:
    """PX4 RateControl::update: body torque (N m) into ``out`` (3); state in place."""
    if not _finite(rate):
        return BAD_RATE
    if not _finite(rate_sp):
        return BAD_RATE_SP
    has_previous = state[RS_HAS_PREVIOUS] > 0.5
    alpha = 1.0 - math.exp(-2.0 * math.pi * gains[R_CUTOFF_HZ] * dt)
    for i in range(3):
        if has_previous:
            raw = (rate[i] - state[RS_PREVIOUS + i]) / dt
            accel = state[RS_ACCEL + i]
            state[RS_ACCEL + i] = accel + alpha * (raw - accel)
        state[RS_PREVIOUS + i] = rate[i]
        error = rate_sp[i] - rate[i]
        integral = state[RS_INTEGRAL + i]
        torque = gains[R_P + i] * error + integral - gains[R_D + i] * state[RS_ACCEL + i]
        # the output itself is limited to [-1, 1]; that limit also counts as saturation
        positive = state[RS_SAT_POS + i] > 0.5 or torque >= 1.0
        negative = state[RS_SAT_NEG + i] > 0.5 or torque <= -1.0
        torque = min(max(torque, -1.0), 1.0)
        if not landed:
            e = min(error, 0.0) if positive else error
            e = max(e, 0.0) if negative else e
            fade = e / _RATE_I_FADE
            i_factor = max(0.0, 1.0 - fade * fade)
            candidate = integral + i_factor * gains[R_I + i] * e * dt
            if math.isfinite(candidate):
                lim = gains[R_INT_LIM + i]
                state[RS_INTEGRAL + i] = min(max(candidate, -lim), lim)
        state[RS_TORQUE_NORM + i] = torque
        out[i] = torque * gains[R_SCALE + i]
    state[RS_HAS_PREVIOUS] = 1.0
    return OK


@njit(cache=True)
def _norm2(a: float, b: float) -> float:
    return math.sqrt(a * a + b * b)


@njit(cache=True)
def position_step(
    state: np.ndarray,
    gains: np.ndarray,
    dt: float,
    position: np.ndarray,
    velocity: np.ndarray,
    position_sp: np.ndarray,
    velocity_ff: np.ndarray,
    accel_ff: np.ndarray,
    acceleration: np.ndarray,
    use_acceleration: bool,
    out: np.ndarray,
) -> int:
    """PX4 PositionControl (position P, velocity PID, acceleration to thrust with the
    tilt and thrust limits): acceleration setpoint, gravity excluded, into ``out``."""
    if not _finite(position):
        return BAD_POSITION
    if not _finite(velocity):
        return BAD_VELOCITY
    if not _finite(position_sp):
        return BAD_POSITION_SP
    if not _finite(velocity_ff):
        return BAD_VELOCITY_FF
    if not _finite(accel_ff):
        return BAD_ACCEL_FF
    if use_acceleration and not _finite(acceleration):
        return BAD_ACCELERATION
    g = gains[P_GRAVITY]
    if use_acceleration:
        for i in range(3):
            state[PS_VEL_DERIV + i] = acceleration[i]
    elif state[PS_HAS_PREVIOUS] > 0.5:
        alpha = 1.0 - math.exp(-2.0 * math.pi * gains[P_VEL_D_CUTOFF_HZ] * dt)
        for i in range(3):
            raw = (velocity[i] - state[PS_PREVIOUS + i]) / dt
            deriv = state[PS_VEL_DERIV + i]
            state[PS_VEL_DERIV + i] = deriv + alpha * (raw - deriv)
    for i in range(3):
        state[PS_PREVIOUS + i] = velocity[i]
    state[PS_HAS_PREVIOUS] = 1.0

    # _positionControl
    p0 = (position_sp[0] - position[0]) * gains[P_POS_P]
    p1 = (position_sp[1] - position[1]) * gains[P_POS_P + 1]
    p2 = (position_sp[2] - position[2]) * gains[P_POS_P + 2]
    vz = velocity_ff[2] + p2
    # ControlMath::constrainXY(p, v_ff, max): |p + v_ff| limited, p first
    f0, f1 = velocity_ff[0], velocity_ff[1]
    max_norm = gains[P_XY_VEL_MAX]
    t0, t1 = p0 + f0, p1 + f1
    if _norm2(t0, t1) <= max_norm:
        vx, vy = t0, t1
    else:
        norm0 = _norm2(p0, p1)
        if norm0 >= max_norm or _norm2(f0 - p0, f1 - p1) < 1e-3:
            vx, vy = p0 / norm0 * max_norm, p1 / norm0 * max_norm
        else:
            n1 = _norm2(f0, f1)
            u0, u1 = f0 / n1, f1 / n1
            if norm0 < 1e-3:
                vx, vy = u0 * max_norm, u1 * max_norm
            else:
                m = u0 * p0 + u1 * p1
                c = (p0 * p0 + p1 * p1) - max_norm * max_norm
                s = -m + math.sqrt(m * m - c)
                vx, vy = p0 + u0 * s, p1 + u1 * s
    vz = min(max(vz, -gains[P_Z_VEL_MAX_DOWN]), gains[P_Z_VEL_MAX_UP])
    state[PS_VEL_SP] = vx
    state[PS_VEL_SP + 1] = vy
    state[PS_VEL_SP + 2] = vz

    # _velocityControl
    e0, e1, e2 = vx - velocity[0], vy - velocity[1], vz - velocity[2]
    i0, i1, i2 = state[PS_INTEGRAL], state[PS_INTEGRAL + 1], state[PS_INTEGRAL + 2]
    a0 = accel_ff[0] + e0 * gains[P_VEL_P] + i0 - state[PS_VEL_DERIV] * gains[P_VEL_D]
    a1 = accel_ff[1] + e1 * gains[P_VEL_P + 1] + i1 - state[PS_VEL_DERIV + 1] * gains[P_VEL_D + 1]
    a2 = accel_ff[2] + e2 * gains[P_VEL_P + 2] + i2 - state[PS_VEL_DERIV + 2] * gains[P_VEL_D + 2]
    # _accelerationControl: attitude from the horizontal demand against gravity
    norm = math.sqrt(a0 * a0 + a1 * a1 + g * g)
    b0, b1, b2 = a0 / norm, a1 / norm, g / norm
    # ControlMath::limitTilt against world up
    cos_tilt = min(max(b2, -1.0), 1.0)
    angle = min(math.acos(cos_tilt), gains[P_TILT_MAX])
    r0, r1, r2 = b0, b1, b2 - cos_tilt
    norm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if norm * norm < 1e-7:
        r0, r1, r2, norm = 1.0, 0.0, 0.0, 1.0
    sin_angle = math.sin(angle)
    b0 = sin_angle * r0 / norm
    b1 = sin_angle * r1 / norm
    b2 = math.cos(angle) + sin_angle * r2 / norm
    thrust_min = gains[P_THRUST_MIN]
    thrust_max = gains[P_THRUST_MAX]
    collective = max((a2 + g) / b2, thrust_min)
    h0, h1, h2 = b0 * collective, b1 * collective, b2 * collective
    # vertical anti-windup (ENU: up is positive)
    if (h2 <= thrust_min and e2 <= 0.0) or (h2 >= thrust_max and e2 >= 0.0):
        e2 = 0.0
    # vertical priority with a horizontal margin
    thrust_xy_norm = math.hypot(h0, h1)
    thrust_max_sq = thrust_max**2
    allocated_xy = min(thrust_xy_norm, gains[P_XY_MARGIN])
    h2 = min(h2, math.sqrt(thrust_max_sq - allocated_xy**2))
    thrust_max_xy_sq = thrust_max_sq - h2**2
    thrust_max_xy = math.sqrt(thrust_max_xy_sq) if thrust_max_xy_sq > 0.0 else 0.0
    saturated = False
    if thrust_xy_norm > thrust_max_xy:
        h0 = h0 / thrust_xy_norm * thrust_max_xy
        h1 = h1 / thrust_xy_norm * thrust_max_xy
        saturated = True
    # tracking anti-windup for the horizontal integrator (Rundqwist 1990, as PX4)
    xy_vel_p = gains[P_XY_VEL_P]
    arw_gain = 2.0 / xy_vel_p if xy_vel_p > 0.0 else 0.0
    if a0 * a0 + a1 * a1 > h0 * h0 + h1 * h1:
        l0, l1 = h0, h1
    else:
        l0, l1 = a0, a1
    e0 = e0 - arw_gain * (a0 - l0)
    e1 = e1 - arw_gain * (a1 - l1)
    i0 = i0 + e0 * gains[P_VEL_I] * dt
    i1 = i1 + e1 * gains[P_VEL_I + 1] * dt
    i2 = i2 + e2 * gains[P_VEL_I + 2] * dt
    i2 = min(abs(i2), g) * math.copysign(1.0, i2)
    state[PS_INTEGRAL] = i0
    state[PS_INTEGRAL + 1] = i1
    state[PS_INTEGRAL + 2] = i2
    state[PS_THRUST] = h0
    state[PS_THRUST + 1] = h1
    state[PS_THRUST + 2] = h2
    d0, d1, d2 = h0 - a0, h1 - a1, h2 - a2 - g
    state[PS_SATURATED] = 1.0 if saturated or math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > 1e-9 else 0.0
    out[0] = h0
    out[1] = h1
    out[2] = h2 - g
    return OK


def compile_kernels() -> float:
    """Run every kernel once (compiles, or loads numba's cache); seconds."""
    started = time.perf_counter()
    q = np.array([1.0, 0.0, 0.0, 0.0])
    out = np.zeros(3)
    attitude_step(q, q, 0.0, np.ones(N_ATTITUDE), out)
    rate_step(np.zeros(N_RATE_STATE), np.ones(N_RATE_GAINS), out, out, 0.002, False, out)
    v = np.zeros(3)
    position_step(
        np.zeros(N_POSITION_STATE), np.ones(N_POSITION_GAINS), 0.002, v, v, v, v, v, v, False, out
    )
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"vehicle-mock: autopilot kernels compiled in {compile_kernels():.1f} s")
