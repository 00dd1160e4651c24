"""Compiled (numba) rate ticks of the study's setpoint loop: between two events the
mock's PX4 attitude P, rate PID, mixer and plant run here, not in Python.

:func:`rate_ticks` flies ``n`` rate-loop ticks on one held attitude setpoint: per tick
the same kernels, in the same order and on the same numbers, as the Python loop of
:func:`vehicle_mock.study.setpoint_loop.simulate_setpoint` calls one by one
(:func:`.cascade_kernels.attitude_step`, :func:`.cascade_kernels.rate_step`, the
thrust clamp, :func:`vehicle_mock.plant.core.allocate_rotor_speeds`, the loads and
:func:`vehicle_mock.plant.core.integrate`), so a run is the same to the bit; it saves
the Python calls around them (a rate tick costs about 30 us there). The loop hands a
stretch to it only where nothing else happens: no offboard tick, no setpoint
delivered, no liquid dumped, and the PX4 personality flying an attitude setpoint
with its compiled loops.

    python -m vehicle_mock.study.rate_kernels   # compile into numba's cache
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from vehicle_mock.autopilot.cascade_kernels import attitude_step, position_step, rate_step
from vehicle_mock.plant import core

# what rate_ticks returns (with the index of the tick that failed in status[1])
OK = 0
BAD_ATTITUDE = 1  # the attitude loop's input is not finite
BAD_RATE = 2  # the rate loop's input is not finite
BAD_ALLOCATION = 3  # the torque or thrust asked of the mixer is not finite
BAD_PLANT = 4  # the plant's state became non-finite
BAD_POSITION_LOOP = 5  # the position loop's input is not finite
N_KINEMATICS = core.S_OMEGA + 3  # position, velocity, attitude, body rates


@njit(cache=True)
def _attitude_to_plant(
    x: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    geom: np.ndarray,
    diag: np.ndarray,
    out: np.ndarray,
    gust_state: np.ndarray,
    gust_normals: np.ndarray,
    offset: int,
    physics_steps: int,
    dt_physics_s: float,
    dt_rate_s: float,
    q_sp: np.ndarray,
    yaw_rate_ff: float,
    thrust_n: float,
    attitude_gains: np.ndarray,
    rate_state: np.ndarray,
    rate_gains: np.ndarray,
    mixer_inverse: np.ndarray,
    mixer_thrust_column: np.ndarray,
    w2_min: float,
    w2_max: float,
    load: np.ndarray,
    q_now: np.ndarray,
    omega_now: np.ndarray,
    rate_sp: np.ndarray,
    torque: np.ndarray,
    rotor: np.ndarray,
) -> tuple[int, int]:
    """One rate tick from a held attitude setpoint on: attitude P, rate PID, mixer,
    loads (``load``: world force, body force, body torque) and plant. Returns OK or
    what failed, and the gust-noise offset after the tick (scratch arrays passed in)."""
    for i in range(4):
        q_now[i] = x[core.S_QUAT + i]
    for i in range(3):
        omega_now[i] = x[core.S_OMEGA + i]
    if attitude_step(q_now, q_sp, yaw_rate_ff, attitude_gains, rate_sp) != 0:
        return BAD_ATTITUDE, offset
    if rate_step(rate_state, rate_gains, omega_now, rate_sp, dt_rate_s, False, torque) != 0:
        return BAD_RATE, offset
    tx, ty, tz = torque[0], torque[1], torque[2]
    finite = math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)
    if not (finite and math.isfinite(thrust_n)):
        return BAD_ALLOCATION, offset
    core.allocate_rotor_speeds(
        mixer_inverse, mixer_thrust_column, thrust_n, tx, ty, tz, w2_min, w2_max, rotor
    )
    for i in range(4):
        u[core.U_ROTOR_CMD + i] = rotor[i]
    for i in range(9):
        u[core.U_FORCE_WORLD + i] = load[i]
    core.integrate(
        x, p, u, physics_steps, dt_physics_s, gust_state, gust_normals, offset,
        geom, diag, out,
    )  # fmt: skip
    if gust_normals.shape[0] > 0:
        offset += physics_steps
    total = 0.0
    for i in range(x.shape[0]):
        total += x[i]
    if not math.isfinite(total):
        return BAD_PLANT, offset
    return OK, offset


@njit(cache=True)
def rate_ticks(
    n: int,
    x: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    geom: np.ndarray,
    diag: np.ndarray,
    out: np.ndarray,
    gust_state: np.ndarray,
    gust_normals: np.ndarray,
    normals_offset: int,
    physics_steps: int,
    dt_physics_s: float,
    dt_rate_s: float,
    q_sp: np.ndarray,
    yaw_rate_ff: float,
    thrust_n: float,
    attitude_gains: np.ndarray,
    rate_state: np.ndarray,
    rate_gains: np.ndarray,
    mixer_inverse: np.ndarray,
    mixer_thrust_column: np.ndarray,
    w2_min: float,
    w2_max: float,
    loads: np.ndarray,
    kinematics: np.ndarray,
    status: np.ndarray,
) -> None:
    """``n`` rate ticks; ``kinematics[j]`` gets the state at the start of tick ``j``,
    ``loads[j]`` holds the tick's world force, body force and body torque (9).
    ``status[0]`` is OK, or what failed at tick ``status[1]`` (the state then as the
    Python loop would have left it just before it raised)."""
    q_now = np.empty(4)
    omega_now = np.empty(3)
    rate_sp = np.empty(3)
    torque = np.empty(3)
    rotor = np.empty(4)
    status[0] = OK
    status[1] = 0
    offset = normals_offset
    for j in range(n):
        for i in range(N_KINEMATICS):
            kinematics[j, i] = x[i]
        code, offset = _attitude_to_plant(
            x, p, u, geom, diag, out, gust_state, gust_normals, offset, physics_steps,
            dt_physics_s, dt_rate_s, q_sp, yaw_rate_ff, thrust_n, attitude_gains,
            rate_state, rate_gains, mixer_inverse, mixer_thrust_column, w2_min, w2_max,
            loads[j], q_now, omega_now, rate_sp, torque, rotor,
        )  # fmt: skip
        if code != OK:
            status[0], status[1] = code, j
            return


@njit(cache=True)
def _attitude_thrust(
    fx: float,
    fy: float,
    fz: float,
    yaw_rad: float,
    tilt_max_rad: float,
    thrust_min_n: float,
    thrust_max_n: float,
    q_out: np.ndarray,
) -> float:
    """:func:`offboard.control.mapping.force_to_attitude_thrust` on floats, the same
    operations in the same order: the attitude into ``q_out``, returns the thrust."""
    if math.isnan(fx):
        fx = 0.0
    elif math.isinf(fx):
        fx = math.copysign(thrust_max_n, fx)
    if math.isnan(fy):
        fy = 0.0
    elif math.isinf(fy):
        fy = math.copysign(thrust_max_n, fy)
    if math.isnan(fz):
        fz = 0.0
    elif math.isinf(fz):
        fz = math.copysign(thrust_max_n, fz)
    # offboard.frames.wrap_pi
    yaw = (yaw_rad + math.pi) % (2 * math.pi) - math.pi if math.isfinite(yaw_rad) else 0.0
    fz_min = max(thrust_min_n, 1e-6)
    if fz < fz_min:
        fz = fz_min
    elif fz > thrust_max_n:
        fz = thrust_max_n
    horizontal = math.hypot(fx, fy)
    horizontal_max = min(fz * math.tan(tilt_max_rad), math.sqrt(max(thrust_max_n**2 - fz**2, 0.0)))
    if horizontal > horizontal_max:
        scale = horizontal_max / horizontal
        fx, fy = fx * scale, fy * scale
    thrust = math.sqrt(fx * fx + fy * fy + fz * fz)
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll = math.asin(max(-1.0, min(1.0, (fx * sy - fy * cy) / thrust)))
    pitch = math.atan2(fx * cy + fy * sy, fz)
    # offboard.frames.quat_from_euler
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q_out[0] = cr * cp * cy + sr * sp * sy
    q_out[1] = sr * cp * cy - cr * sp * sy
    q_out[2] = cr * sp * cy + sr * cp * sy
    q_out[3] = cr * cp * sy - sr * sp * cy
    return thrust


@njit(cache=True)
def position_rate_ticks(
    n: int,
    x: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    geom: np.ndarray,
    diag: np.ndarray,
    out: np.ndarray,
    gust_state: np.ndarray,
    gust_normals: np.ndarray,
    normals_offset: int,
    physics_steps: int,
    dt_physics_s: float,
    dt_rate_s: float,
    position_sp: np.ndarray,
    velocity_ff: np.ndarray,
    accel_ff: np.ndarray,
    yaw_sp: float,
    yaw_rate_ff: float,
    believed_mass_kg: float,
    gravity_mps2: float,
    limits: np.ndarray,
    autopilot_thrust_max_n: float,
    position_state: np.ndarray,
    position_gains: np.ndarray,
    attitude_gains: np.ndarray,
    rate_state: np.ndarray,
    rate_gains: np.ndarray,
    mixer_inverse: np.ndarray,
    mixer_thrust_column: np.ndarray,
    w2_min: float,
    w2_max: float,
    loads: np.ndarray,
    kinematics: np.ndarray,
    setpoints: np.ndarray,
    status: np.ndarray,
) -> None:
    """:func:`rate_ticks` with PX4's own position loop in front (a position setpoint
    held: ``Navigator.hold_attitude_thrust`` each tick, as the personality flies it);
    ``limits`` the autopilot's tilt, minimum and maximum thrust; ``setpoints[j]`` gets
    the tick's attitude setpoint and clamped thrust (5)."""
    position = np.empty(3)
    velocity = np.empty(3)
    zero = np.zeros(3)
    accel_sp = np.empty(3)
    q_now = np.empty(4)
    q_sp = np.empty(4)
    omega_now = np.empty(3)
    rate_sp = np.empty(3)
    torque = np.empty(3)
    rotor = np.empty(4)
    status[0] = OK
    status[1] = 0
    offset = normals_offset
    for j in range(n):
        for i in range(N_KINEMATICS):
            kinematics[j, i] = x[i]
        for i in range(3):
            position[i] = x[core.S_POS + i]
            velocity[i] = x[core.S_VEL + i]
        code = position_step(
            position_state, position_gains, dt_rate_s, position, velocity, position_sp,
            velocity_ff, accel_ff, zero, False, accel_sp,
        )  # fmt: skip
        if code != 0:
            status[0], status[1] = BAD_POSITION_LOOP, j
            return
        fx = believed_mass_kg * (accel_sp[0] + 0.0)
        fy = believed_mass_kg * (accel_sp[1] + 0.0)
        fz = believed_mass_kg * (accel_sp[2] + gravity_mps2)
        thrust_n = _attitude_thrust(fx, fy, fz, yaw_sp, limits[0], limits[1], limits[2], q_sp)
        thrust_n = min(max(thrust_n, 0.0), autopilot_thrust_max_n)
        for i in range(4):
            setpoints[j, i] = q_sp[i]
        setpoints[j, 4] = thrust_n
        code, offset = _attitude_to_plant(
            x, p, u, geom, diag, out, gust_state, gust_normals, offset, physics_steps,
            dt_physics_s, dt_rate_s, q_sp, yaw_rate_ff, thrust_n, attitude_gains,
            rate_state, rate_gains, mixer_inverse, mixer_thrust_column, w2_min, w2_max,
            loads[j], q_now, omega_now, rate_sp, torque, rotor,
        )  # fmt: skip
        if code != OK:
            status[0], status[1] = code, j
            return


def compile_kernels() -> float:
    """Run the kernel once on a scratch plant (compiles, or loads numba's cache); seconds."""
    from vehicle_mock.autopilot import cascade_kernels as k
    from vehicle_mock.plant.kernels import SPRAYER
    from vehicle_mock.plant.plant import QuadrotorPlant
    from vehicle_mock.plant.vehicle_config import load_vehicle as load

    started = time.perf_counter()
    plant = QuadrotorPlant(load(SPRAYER))
    mixer = plant.mixer
    for normals in (np.zeros((0, 3)), np.zeros((8, 3))):
        rate_ticks(
            1, plant._x.copy(), plant._p, plant._u.copy(), plant._geom.copy(),
            plant._diag.copy(), plant._out.copy(), np.zeros(3), normals, 0, 1,
            plant.dt_s, plant.dt_s, np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 0.0,
            np.ones(k.N_ATTITUDE), np.zeros(k.N_RATE_STATE), np.ones(k.N_RATE_GAINS),
            mixer.inverse, mixer._thrust_column, mixer._w2_min, mixer._w2_max,
            np.zeros((1, 9)), np.empty((1, N_KINEMATICS)), np.zeros(2, dtype=np.int64),
        )  # fmt: skip
        position_rate_ticks(
            1, plant._x.copy(), plant._p, plant._u.copy(), plant._geom.copy(),
            plant._diag.copy(), plant._out.copy(), np.zeros(3), normals, 0, 1,
            plant.dt_s, plant.dt_s, np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 1.0,
            9.81, np.array([0.5, 1.0, 10.0]), 10.0, np.zeros(k.N_POSITION_STATE),
            np.ones(k.N_POSITION_GAINS), np.ones(k.N_ATTITUDE), np.zeros(k.N_RATE_STATE),
            np.ones(k.N_RATE_GAINS), mixer.inverse, mixer._thrust_column, mixer._w2_min,
            mixer._w2_max, np.zeros((1, 9)), np.empty((1, N_KINEMATICS)), np.empty((1, 5)),
            np.zeros(2, dtype=np.int64),
        )  # fmt: skip
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"vehicle-mock: study rate-tick kernel compiled in {compile_kernels():.1f} s")
