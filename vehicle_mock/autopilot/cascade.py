"""PX4-style cascade: position P -> velocity PID -> acceleration; attitude P -> rate PID.

Faithful to PX4's ``PositionControl`` (src/modules/mc_pos_control/PositionControl),
``AttitudeControl`` (src/modules/mc_att_control/AttitudeControl) and ``RateControl``
(src/lib/rate_control), rewritten for the project's frames (world ENU, body FLU; PX4
works in NED/FRD, which flips the sign of every vertical quantity but leaves the
control laws themselves unchanged). Defaults are PX4's parameter defaults.

The vehicle mock uses :class:`PositionCascade`, :class:`AttitudeControl` and
:class:`RateControl` as its autopilot's inner loops; :class:`Px4CascadeController`
wraps them with the library's common ``update`` signature as a baseline.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field

from offboard.configuration import StrictModel
from offboard.control.common import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    checked_inputs,
    checked_vector,
)
from offboard.control.mapping import (
    TiltThrustLimits,
    euler_rates_to_body_rates,
    force_to_attitude_thrust,
)
from offboard.frames import (
    quat_from_euler,
)
from vehicle_mock.autopilot import cascade_kernels as _k

_DEG = math.pi / 180.0


class CascadeGains(StrictModel):
    """PX4 multicopter cascade parameters (PX4 name in each comment, PX4 default value)."""

    # Position / velocity (mc_pos_control)
    xy_p: float = Field(default=0.95, ge=0.0)  # MPC_XY_P
    z_p: float = Field(default=1.0, ge=0.0)  # MPC_Z_P
    xy_vel_p: float = Field(default=1.8, ge=0.0)  # MPC_XY_VEL_P_ACC
    xy_vel_i: float = Field(default=0.4, ge=0.0)  # MPC_XY_VEL_I_ACC
    xy_vel_d: float = Field(default=0.2, ge=0.0)  # MPC_XY_VEL_D_ACC
    z_vel_p: float = Field(default=4.0, ge=0.0)  # MPC_Z_VEL_P_ACC
    z_vel_i: float = Field(default=2.0, ge=0.0)  # MPC_Z_VEL_I_ACC
    z_vel_d: float = Field(default=0.0, ge=0.0)  # MPC_Z_VEL_D_ACC
    xy_vel_max_mps: float = Field(default=12.0, gt=0.0)  # MPC_XY_VEL_MAX
    z_vel_max_up_mps: float = Field(default=3.0, gt=0.0)  # MPC_Z_VEL_MAX_UP
    z_vel_max_down_mps: float = Field(default=1.5, gt=0.0)  # MPC_Z_VEL_MAX_DN
    tilt_max_rad: float = Field(default=45.0 * _DEG, gt=0.0, lt=math.pi / 2)  # MPC_TILTMAX_AIR
    hover_thrust: float = Field(default=0.5, gt=0.0, lt=1.0)  # MPC_THR_HOVER
    thrust_min: float = Field(default=0.12, ge=0.0, lt=1.0)  # MPC_THR_MIN
    thrust_max: float = Field(default=1.0, gt=0.0, le=1.0)  # MPC_THR_MAX
    thrust_xy_margin: float = Field(default=0.3, ge=0.0, le=1.0)  # MPC_THR_XY_MARG
    velocity_derivative_cutoff_hz: float = Field(default=5.0, gt=0.0)  # MPC_VELD_LP
    # Attitude (mc_att_control)
    roll_p: float = Field(default=6.5, ge=0.0)  # MC_ROLL_P
    pitch_p: float = Field(default=6.5, ge=0.0)  # MC_PITCH_P
    yaw_p: float = Field(default=2.8, ge=0.0)  # MC_YAW_P
    yaw_weight: float = Field(default=0.4, ge=0.0, le=1.0)  # MC_YAW_WEIGHT
    roll_rate_max_radps: float = Field(default=220.0 * _DEG, gt=0.0)  # MC_ROLLRATE_MAX
    pitch_rate_max_radps: float = Field(default=220.0 * _DEG, gt=0.0)  # MC_PITCHRATE_MAX
    yaw_rate_max_radps: float = Field(default=200.0 * _DEG, gt=0.0)  # MC_YAWRATE_MAX
    # Rates (mc_rate_control), on normalised torque in [-1, 1]
    roll_rate_p: float = Field(default=0.15, ge=0.0)  # MC_ROLLRATE_P
    roll_rate_i: float = Field(default=0.2, ge=0.0)  # MC_ROLLRATE_I
    roll_rate_d: float = Field(default=0.003, ge=0.0)  # MC_ROLLRATE_D
    roll_rate_int_lim: float = Field(default=0.3, ge=0.0)  # MC_RR_INT_LIM
    pitch_rate_p: float = Field(default=0.15, ge=0.0)  # MC_PITCHRATE_P
    pitch_rate_i: float = Field(default=0.2, ge=0.0)  # MC_PITCHRATE_I
    pitch_rate_d: float = Field(default=0.003, ge=0.0)  # MC_PITCHRATE_D
    pitch_rate_int_lim: float = Field(default=0.3, ge=0.0)  # MC_PR_INT_LIM
    yaw_rate_p: float = Field(default=0.2, ge=0.0)  # MC_YAWRATE_P
    yaw_rate_i: float = Field(default=0.1, ge=0.0)  # MC_YAWRATE_I
    yaw_rate_d: float = Field(default=0.0, ge=0.0)  # MC_YAWRATE_D
    yaw_rate_int_lim: float = Field(default=0.3, ge=0.0)  # MC_YR_INT_LIM
    rate_derivative_cutoff_hz: float = Field(default=30.0, gt=0.0)  # IMU_DGYRO_CUTOFF
    gravity_mps2: float = Field(default=GRAVITY_MPS2, gt=0.0)
    # Only for Px4CascadeController on Channels.ALL: the vehicle's maximum body torque
    # per axis (what a normalised torque of 1 means), N m.
    torque_scale_nm: tuple[float, float, float] | None = None


class PositionCascade:
    """Position P -> velocity PID -> acceleration setpoint (PX4 ``PositionControl``).

    Works in specific-force units (m/s^2) instead of PX4's normalised thrust: a
    normalised thrust ``t`` is ``t * g / hover_thrust`` here. The returned
    acceleration excludes gravity and already respects the tilt and thrust limits, so
    ``force = mass * (acc + [0, 0, g])`` can be sent as is. The step is compiled
    (:func:`.cascade_kernels.position_step`); the plain-numpy original is
    :class:`.cascade_reference.ReferencePositionCascade`.
    """

    def __init__(self, gains: CascadeGains | None = None) -> None:
        self.gains = gains or CascadeGains()
        g = self.gains
        scale = g.gravity_mps2 / g.hover_thrust
        k = np.zeros(_k.N_POSITION_GAINS)
        k[_k.P_POS_P : _k.P_POS_P + 3] = (g.xy_p, g.xy_p, g.z_p)
        k[_k.P_VEL_P : _k.P_VEL_P + 3] = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
        k[_k.P_VEL_I : _k.P_VEL_I + 3] = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
        k[_k.P_VEL_D : _k.P_VEL_D + 3] = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
        k[_k.P_GRAVITY] = g.gravity_mps2
        k[_k.P_XY_VEL_MAX] = g.xy_vel_max_mps
        k[_k.P_Z_VEL_MAX_DOWN] = g.z_vel_max_down_mps
        k[_k.P_Z_VEL_MAX_UP] = g.z_vel_max_up_mps
        k[_k.P_TILT_MAX] = g.tilt_max_rad
        k[_k.P_THRUST_MIN] = max(g.thrust_min, 1e-3) * scale
        k[_k.P_THRUST_MAX] = g.thrust_max * scale
        k[_k.P_XY_MARGIN] = g.thrust_xy_margin * scale
        k[_k.P_VEL_D_CUTOFF_HZ] = g.velocity_derivative_cutoff_hz
        k[_k.P_XY_VEL_P] = g.xy_vel_p
        self._k = k
        self._s = np.zeros(_k.N_POSITION_STATE)
        self._out = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        s = self._s
        s[:] = 0.0
        s[_k.PS_THRUST + 2] = self.gains.gravity_mps2

    @property
    def velocity_integral(self) -> np.ndarray:
        return self._s[_k.PS_INTEGRAL : _k.PS_INTEGRAL + 3].copy()

    @velocity_integral.setter
    def velocity_integral(self, value: np.ndarray) -> None:
        self._s[_k.PS_INTEGRAL : _k.PS_INTEGRAL + 3] = checked_vector("velocity_integral", value, 3)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The state (updated in place) and gains :func:`.cascade_kernels.position_step`
        takes."""
        return self._s, self._k

    @property
    def velocity_sp_enu_mps(self) -> np.ndarray:
        return self._s[_k.PS_VEL_SP : _k.PS_VEL_SP + 3].copy()

    @property
    def thrust_specific_enu_mps2(self) -> np.ndarray:
        return self._s[_k.PS_THRUST : _k.PS_THRUST + 3].copy()

    @property
    def saturated(self) -> bool:
        return bool(self._s[_k.PS_SATURATED] > 0.5)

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
        dt = float(dt_s)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
        inputs = (
            _vec3("position_enu_m", position_enu_m),
            _vec3("velocity_enu_mps", velocity_enu_mps),
            _vec3("position_sp_enu_m", position_sp_enu_m),
            _ZERO3 if velocity_ff_enu_mps is None
            else _vec3("velocity_ff_enu_mps", velocity_ff_enu_mps),
            _ZERO3 if accel_ff_enu_mps2 is None else _vec3("accel_ff_enu_mps2", accel_ff_enu_mps2),
            _ZERO3 if acceleration_enu_mps2 is None
            else _vec3("acceleration_enu_mps2", acceleration_enu_mps2),
        )  # fmt: skip
        out = self._out
        status = _k.position_step(
            self._s, self._k, dt, *inputs, acceleration_enu_mps2 is not None, out
        )
        if status:
            name = _POSITION_INPUTS[status - _k.BAD_POSITION]
            checked_vector(name, inputs[status - _k.BAD_POSITION], 3)  # raises
        return out.copy()


class AttitudeControl:
    """PX4 quaternion attitude controller: reduced (tilt-first) attitude, yaw weight.

    Compiled (:func:`.cascade_kernels.attitude_step`, scalar quaternion algebra as
    PX4's matrix library); the plain original is
    :class:`.cascade_reference.ReferenceAttitudeControl`.
    """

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
        k = np.zeros(_k.N_ATTITUDE)
        k[_k.A_P : _k.A_P + 3] = self._p
        k[_k.A_YAW_WEIGHT] = self._yaw_weight
        k[_k.A_RATE_LIMIT : _k.A_RATE_LIMIT + 3] = self._rate_limit
        self._k = k

    def reset(self) -> None:
        """Stateless; present for symmetry with the other loops."""

    @property
    def kernel_gains(self) -> np.ndarray:
        """The gains as :func:`.cascade_kernels.attitude_step` takes them (read only)."""
        return self._k

    def update(
        self,
        q_body_to_enu: np.ndarray,
        q_sp_body_to_enu: np.ndarray,
        yaw_rate_ff_radps: float = 0.0,
    ) -> np.ndarray:
        """Body FLU rate setpoint (rad/s) driving ``q_body_to_enu`` to the setpoint."""
        q = _vec4("q_body_to_enu", q_body_to_enu)
        qd = _vec4("q_sp_body_to_enu", q_sp_body_to_enu)
        out = np.empty(3)
        status = _k.attitude_step(q, qd, float(yaw_rate_ff_radps), self._k, out)
        if status:
            name, value = ("q_body_to_enu", q) if status in (1, 3) else ("q_sp_body_to_enu", qd)
            checked_vector(name, value, 4)  # raises if not finite
            raise ValueError(f"{name} has zero norm")
        return out


class RateControl:
    """PX4 rate PID on normalised torque, scaled to N m per axis by ``torque_scale_nm``.

    Anti-windup as PX4: the integrator does not grow further in a direction in which the
    output is saturated, its gain fades for large errors (``i_factor``), and it is
    clamped to ``*_rate_int_lim``. The D term acts on the measured angular acceleration
    (rate differentiated and low-passed at ``rate_derivative_cutoff_hz``). Compiled
    (:func:`.cascade_kernels.rate_step`); the plain original is
    :class:`.cascade_reference.ReferenceRateControl`.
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
        k = np.zeros(_k.N_RATE_GAINS)
        k[_k.R_P : _k.R_P + 3] = (g.roll_rate_p, g.pitch_rate_p, g.yaw_rate_p)
        k[_k.R_I : _k.R_I + 3] = (g.roll_rate_i, g.pitch_rate_i, g.yaw_rate_i)
        k[_k.R_D : _k.R_D + 3] = (g.roll_rate_d, g.pitch_rate_d, g.yaw_rate_d)
        k[_k.R_INT_LIM : _k.R_INT_LIM + 3] = (
            g.roll_rate_int_lim, g.pitch_rate_int_lim, g.yaw_rate_int_lim,
        )  # fmt: skip
        k[_k.R_SCALE : _k.R_SCALE + 3] = self.torque_scale_nm
        k[_k.R_CUTOFF_HZ] = g.rate_derivative_cutoff_hz
        self._k = k
        self._s = np.zeros(_k.N_RATE_STATE)
        self.reset()

    def reset(self) -> None:
        self._s[:] = 0.0

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The state (updated in place) and gains :func:`.cascade_kernels.rate_step` takes."""
        return self._s, self._k

    @property
    def rate_integral(self) -> np.ndarray:
        return self._s[_k.RS_INTEGRAL : _k.RS_INTEGRAL + 3].copy()

    @rate_integral.setter
    def rate_integral(self, value: np.ndarray) -> None:
        self._s[_k.RS_INTEGRAL : _k.RS_INTEGRAL + 3] = checked_vector("rate_integral", value, 3)

    @property
    def torque_normalised(self) -> np.ndarray:
        return self._s[_k.RS_TORQUE_NORM : _k.RS_TORQUE_NORM + 3].copy()

    @property
    def saturated_positive(self) -> np.ndarray:
        return self._s[_k.RS_SAT_POS : _k.RS_SAT_POS + 3] > 0.5

    @property
    def saturated_negative(self) -> np.ndarray:
        return self._s[_k.RS_SAT_NEG : _k.RS_SAT_NEG + 3] > 0.5

    def set_saturation(self, positive: np.ndarray, negative: np.ndarray) -> None:
        """Saturation reported by the mixer (PX4 control allocator), per axis."""
        self._s[_k.RS_SAT_POS : _k.RS_SAT_POS + 3] = np.asarray(positive, dtype=bool)
        self._s[_k.RS_SAT_NEG : _k.RS_SAT_NEG + 3] = np.asarray(negative, dtype=bool)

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
        rate = _vec3("omega_flu_radps", omega_flu_radps)
        rate_sp = _vec3("rate_sp_flu_radps", rate_sp_flu_radps)
        out = np.empty(3)
        status = _k.rate_step(self._s, self._k, rate, rate_sp, dt, bool(landed), out)
        if status:
            name, value = (
                ("omega_flu_radps", rate) if status == _k.BAD_RATE
                else ("rate_sp_flu_radps", rate_sp)
            )  # fmt: skip
            checked_vector(name, value, 3)  # raises
        return out


_ZERO3 = np.zeros(3)  # the kernels only read their inputs (writable: one specialisation)
_POSITION_INPUTS = (
    "position_enu_m",
    "velocity_enu_mps",
    "position_sp_enu_m",
    "velocity_ff_enu_mps",
    "accel_ff_enu_mps2",
    "acceleration_enu_mps2",
)


def _kernel_ready(value: Any, size: int) -> bool:
    # numba compiles one specialisation per layout and write flag: a strided slice or a
    # read-only array met first in flight would stall the vehicle while it compiles
    return (
        type(value) is np.ndarray
        and value.shape == (size,)
        and value.dtype == np.float64
        and value.flags.c_contiguous
        and value.flags.writeable
    )


def _vec3(name: str, value: np.ndarray) -> np.ndarray:
    """``value`` as the kernels take it (a contiguous, writable float64 3-vector): as is
    when it already is one, else a copy through the library's check (a clear error for a
    wrong shape). The kernels check finiteness."""
    if _kernel_ready(value, 3):
        return value
    return np.array(checked_vector(name, value, 3), dtype=np.float64)


def _vec4(name: str, value: np.ndarray) -> np.ndarray:
    if _kernel_ready(value, 4):
        return value
    return np.array(checked_vector(name, value, 4), dtype=np.float64)


class Px4CascadeController:
    """The PX4-style cascade as a full controller of the library's ``Controller`` protocol.

    Position -> velocity -> acceleration -> world force ``M (acc + g e3)`` (estimated
    mass). On ``Channels.ALL`` also force -> attitude setpoint (exact inversion, yaw
    from the reference) -> attitude P -> rate PID -> body torque.
    """

    def __init__(
        self,
        gains: CascadeGains | None = None,
        channels: Channels = Channels.TRANSLATIONAL,
        torque_scale_nm: np.ndarray | None = None,
        limits: TiltThrustLimits | None = None,
    ) -> None:
        self.gains = gains or CascadeGains()
        self.channels = channels
        self.position = PositionCascade(self.gains)
        self.attitude = AttitudeControl(self.gains)
        self.rate = RateControl(self.gains, torque_scale_nm) if channels is Channels.ALL else None
        self.limits = limits or TiltThrustLimits(tilt_max_rad=self.gains.tilt_max_rad)
        self._diagnostics: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        self.position.reset()
        if self.rate is not None:
            self.rate.reset()
        self._diagnostics = {}

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return dict(self._diagnostics)

    def step(self, inp: ControlInput) -> np.ndarray:
        """One step (PX4's cascade has no use for the applied input: its loops close
        on the measured state)."""
        dt, state, reference, accel, mass, _, _ = checked_inputs(
            self.channels,
            inp.dt_s,
            inp.xi,
            inp.xi_ref,
            inp.accel_ref,
            inp.mass_kg,
            inp.mass_rate_kgps,
            np.ones(3),
            (1.0, 1.0, 1.0),
        )
        position_sp = checked_vector("xi_ref position", reference[0:6:2], 3)
        velocity_ff = checked_vector("xi_ref velocity", reference[1:6:2], 3)
        acc = self.position.update(
            dt, state[0:6:2], state[1:6:2], position_sp, velocity_ff, accel[:3]
        )
        force: np.ndarray = mass * (acc + np.array([0.0, 0.0, self.gains.gravity_mps2]))
        self._diagnostics = {
            "velocity_sp_enu_mps": self.position.velocity_sp_enu_mps.copy(),
            "velocity_integral": self.position.velocity_integral.copy(),
            "u": force.copy(),
        }
        if self.channels is Channels.TRANSLATIONAL:
            return force
        assert self.rate is not None
        yaw_sp = float(reference[10])
        if not math.isfinite(yaw_sp):
            raise ValueError("xi_ref yaw must be finite")
        yaw_rate_ff = float(reference[11]) if math.isfinite(reference[11]) else 0.0
        setpoint = force_to_attitude_thrust(force, yaw_sp, self.limits)
        roll, pitch, yaw = float(state[6]), float(state[8]), float(state[10])
        q = quat_from_euler(roll, pitch, yaw)
        omega = euler_rates_to_body_rates(roll, pitch, state[7:12:2])
        rate_sp = self.attitude.update(q, setpoint.q_body_to_enu, yaw_rate_ff)
        torque = self.rate.update(dt, omega, rate_sp)
        output = np.concatenate([force, torque])
        self._diagnostics.update(
            {
                "attitude_sp_rpy_rad": np.array(
                    [setpoint.roll_rad, setpoint.pitch_rad, setpoint.yaw_rad]
                ),
                "rate_sp_flu_radps": rate_sp,
                "rate_integral": self.rate.rate_integral.copy(),
                "u": output.copy(),
            }
        )
        return output
