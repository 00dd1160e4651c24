"""The floor: a PID with the true disturbances cancelled exactly, at the current step.

Nominal part: the library's PID law per channel (``kp e + ki int e + kd edot``, in
acceleration units, feedback limit and conditional integration as
:class:`~offboard.control.pid.PidController`), optionally with the vehicle's output
limits (tilt / thrust as ``force_to_attitude_thrust`` clamps them, torque per axis) and
no integration on a clamped channel. On top of it, exact cancellation with the *true*
mass, inertia and disturbance force (world) and torque (body)::

    u_trans = (M I - C) a_cmd + M g e3 - d0          a_cmd = a_ref + feedback
    u_rot   = I (a_ref + feedback - f_rot) - tau_true

``d0 + C a`` is the true unknown force when the vehicle accelerates at ``a``: a
disturbance that depends on the vehicle's own acceleration (the reaction of a sloshing
liquid is ``m1 P a`` plus terms of the state, with ``P`` the tank's lateral plane) is
cancelled at the acceleration this very command asks for, not at the one measured a
period earlier — cancelling ``m1 a_prev`` feeds the vehicle's acceleration back
through the attitude loop and excites the slosh mode. No estimator can know more than
this, so the IAE of this controller is what the estimator-based designs are measured
against. It needs the plant's truth, so it exists only in simulation.

The truth is expected to carry *every* unmodelled force, including the mass-rate
terms (jet reaction, the paper's ``-mdot V``): the known drift used here is gravity
and the gyroscopic Euler-rate products only, so nothing is counted twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from offboard.configuration import StrictModel
from offboard.control.common import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    NonFiniteInputError,
    NonFiniteOutputError,
    SixNonNegative,
    SixPositive,
    checked_inputs,
    checked_scalar,
    checked_vector,
    known_acceleration,
)
from offboard.control.mapping import TiltThrustLimits, force_to_attitude_thrust


@dataclass(frozen=True)
class TrueDisturbance:
    """What a perfect estimator would know.

    ``force_world_n`` (N, world ENU) and ``torque_body_nm`` (N m, body FLU): every
    unknown load at the current state; ``force_per_accel_world_kg`` (3 x 3, optional):
    the part of the unknown force proportional to the vehicle's acceleration (the
    total unknown force at acceleration ``a`` is ``force_world_n + C a``); true mass,
    inertia and mass rate.
    """

    force_world_n: np.ndarray
    torque_body_nm: np.ndarray
    mass_kg: float
    inertia_diag_kgm2: np.ndarray | None = None
    mass_rate_kgps: float | None = None
    force_per_accel_world_kg: np.ndarray | None = None


class ReferenceGains(StrictModel):
    """Per-channel gains ``[x, y, z, roll, pitch, yaw]`` in acceleration units (the
    PID's defaults: the same nominal law, so only the disturbance handling differs)."""

    kp: SixNonNegative = (4.0, 4.0, 4.0, 25.0, 25.0, 25.0)  # 1/s^2
    ki: SixNonNegative = (2.0, 2.0, 2.0, 5.0, 5.0, 5.0)  # 1/s^3
    kd: SixNonNegative = (4.0, 4.0, 4.0, 10.0, 10.0, 10.0)  # 1/s
    integral_limit: SixPositive = (5.0, 5.0, 5.0, 1.0, 1.0, 1.0)  # on int e
    feedback_limit: SixPositive = (8.0, 8.0, 8.0, 50.0, 50.0, 50.0)  # |feedback accel|
    gravity_mps2: float = Field(default=GRAVITY_MPS2, gt=0.0)


class ReferenceController:
    """Exact disturbance cancellation + PID. Hand it the truth with
    :meth:`set_true_disturbance` before each :meth:`step`.

    ``limits`` / ``torque_limit_nm``: the vehicle's output limits; the returned input
    respects them and the integrator of a clamped channel is held (anti-windup).
    """

    def __init__(
        self,
        gains: ReferenceGains | None = None,
        channels: Channels = Channels.ALL,
        *,
        limits: TiltThrustLimits | None = None,
        torque_limit_nm: np.ndarray | None = None,
    ):
        self.gains = gains or ReferenceGains()
        self.channels = channels
        p = channels.count
        self._kp = np.asarray(self.gains.kp[:p], dtype=float)
        self._ki = np.asarray(self.gains.ki[:p], dtype=float)
        self._kd = np.asarray(self.gains.kd[:p], dtype=float)
        self._int_limit = np.asarray(self.gains.integral_limit[:p], dtype=float)
        self._fb_limit = np.asarray(self.gains.feedback_limit[:p], dtype=float)
        self.limits = limits
        self._torque_limit = None
        if torque_limit_nm is not None and channels is Channels.ALL:
            bounds = np.asarray(torque_limit_nm, dtype=float).reshape(3)
            if not np.all(bounds > 0.0):
                raise ValueError(f"torque_limit_nm must be positive, got {bounds!r}")
            self._torque_limit = bounds
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(self.channels.count)
        self._truth: TrueDisturbance | None = None
        self._diagnostics: dict[str, np.ndarray] = {}

    def set_true_disturbance(self, truth: TrueDisturbance) -> None:
        self._truth = truth

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return dict(self._diagnostics)

    def _clamped(self, u: np.ndarray, yaw_rad: float) -> np.ndarray:
        """``u`` within the output limits (force exactly as the mapping clamps it)."""
        out = u.copy()
        if self.limits is not None:
            setpoint = force_to_attitude_thrust(u[:3], yaw_rad, self.limits)
            if setpoint.saturated:
                out[:3] = setpoint.force_world_enu_n
        if self._torque_limit is not None:
            out[3:6] = np.clip(u[3:6], -self._torque_limit, self._torque_limit)
        return out

    def step(self, inp: ControlInput) -> np.ndarray:
        """One step with the truth last handed to :meth:`set_true_disturbance` (the
        applied input is not needed: the truth is)."""
        # The estimate is not used (the truth is), but bad input is still bad input.
        checked_scalar("mass_kg", inp.mass_kg)
        checked_scalar("mass_rate_kgps", inp.mass_rate_kgps)
        truth = self._truth
        if truth is None:
            raise ValueError(
                "ReferenceController needs the plant's truth (set_true_disturbance first)"
            )
        inertia_arg = (
            truth.inertia_diag_kgm2
            if truth.inertia_diag_kgm2 is not None
            else inp.inertia_diag_kgm2
        )
        dt, state, reference, accel, mass, _, inertia = checked_inputs(
            self.channels,
            inp.dt_s,
            inp.xi,
            inp.xi_ref,
            inp.accel_ref,
            truth.mass_kg,
            0.0 if truth.mass_rate_kgps is None else truth.mass_rate_kgps,
            inertia_arg,
            None if self.channels is Channels.TRANSLATIONAL else (1.0, 1.0, 1.0),
        )
        if not np.all(np.isfinite(reference)):
            raise NonFiniteInputError(f"xi_ref is not finite: {reference!r}")
        force = checked_vector("true force_world_n", truth.force_world_n, 3)
        torque = checked_vector("true torque_body_nm", truth.torque_body_nm, 3)
        coupling = np.zeros((3, 3))
        if truth.force_per_accel_world_kg is not None:
            coupling = np.asarray(truth.force_per_accel_world_kg, dtype=float).reshape(3, 3)
            if not np.all(np.isfinite(coupling)):
                raise NonFiniteInputError(f"force_per_accel_world_kg is not finite: {coupling!r}")

        error = reference[0::2] - state[0::2]
        if self.channels is Channels.ALL:
            error[5] = math.remainder(error[5], 2.0 * math.pi)
        error_rate = reference[1::2] - state[1::2]
        feedback = self._kp * error + self._ki * self.integral + self._kd * error_rate
        limited = np.clip(feedback, -self._fb_limit, self._fb_limit)

        # Known drift: gravity and the gyroscopic products only; every mass-rate force
        # is in the truth (mass rate and inertia rate zero here, not counted twice).
        drift = known_acceleration(
            self.channels, state, mass, 0.0, inertia, np.zeros(3), self.gains.gravity_mps2
        )
        commanded = accel + limited
        trans_accel = commanded[:3]
        u_trans = (mass * np.eye(3) - coupling) @ trans_accel - mass * drift[:3] - force
        if self.channels is Channels.ALL:
            u_rot = inertia * (commanded[3:] - drift[3:]) - torque
            u = np.concatenate([u_trans, u_rot])
        else:
            u = u_trans
        yaw = float(reference[10]) if self.channels is Channels.ALL else 0.0
        applied = self._clamped(u, yaw)
        if not np.all(np.isfinite(applied)):
            raise NonFiniteOutputError(f"reference controller output is not finite: {applied!r}")
        output_clamped = np.abs(applied - u) > 1e-9 * (1.0 + np.abs(u))

        # Conditional integration: hold the integrator where the feedback or the output
        # is pinned and the error would push it further.
        pinned = ((limited != feedback) | output_clamped) & (np.sign(error) == np.sign(feedback))
        self.integral = np.where(
            pinned,
            self.integral,
            np.clip(self.integral + error * dt, -self._int_limit, self._int_limit),
        )
        disturbance = force + coupling @ trans_accel
        self._diagnostics = {
            "disturbance_cancelled": (
                disturbance if self.channels is Channels.TRANSLATIONAL
                else np.concatenate([disturbance, torque])
            ),
            "integral": self.integral.copy(),
            "feedback": limited,
            "saturated": output_clamped,
            "u": applied.copy(),
        }  # fmt: skip
        return applied
