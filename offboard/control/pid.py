"""Baseline: per-channel PID on the same virtual inputs as AIPI-SMC.

``u_i = g_i^-1 (a_ref,i - f_i(xi) + kp e_i + ki int e_i + kd edot_i)`` with
``e = y_r - y`` (position / angle error) and ``edot`` the rate error (velocity
measured directly, no derivative kick). ``g^-1 = [M, M, M, Ix, Iy, Iz]`` uses the
*estimated* mass, so gains are in acceleration units and hold as the tank drains;
``f`` is the same known drift as in AIPI-SMC (gravity, ``mdot/M`` term, gyroscopic
terms), so the two controllers differ only in how they handle what is unknown.

Anti-windup: the integrator is clamped and is not advanced while the feedback
acceleration of that channel is at its limit in the direction of the error
(conditional integration).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from offboard.configuration import StrictModel
from offboard.control.common import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    NonFiniteInputError,
    Positive,
    SixNonNegative,
    SixPositive,
    checked_inputs,
    input_gain_inverse,
    known_acceleration,
)
from offboard.vec import all_finite


class PidGains(StrictModel):
    """Per-channel gains ``[x, y, z, roll, pitch, yaw]`` in acceleration units."""

    kp: SixNonNegative = (4.0, 4.0, 4.0, 25.0, 25.0, 25.0)  # 1/s^2
    ki: SixNonNegative = (2.0, 2.0, 2.0, 5.0, 5.0, 5.0)  # 1/s^3
    kd: SixNonNegative = (4.0, 4.0, 4.0, 10.0, 10.0, 10.0)  # 1/s
    integral_limit: SixPositive = (5.0, 5.0, 5.0, 1.0, 1.0, 1.0)  # on int e (m s / rad s)
    feedback_limit: SixPositive = (8.0, 8.0, 8.0, 50.0, 50.0, 50.0)  # |feedback accel|
    feedforward_known_dynamics: bool = True
    gravity_mps2: float = Field(default=GRAVITY_MPS2, gt=0.0)
    inertia_diag_kgm2: tuple[Positive, Positive, Positive] | None = None


class PidController:
    """Well-tuned PID baseline; one :meth:`step` per control period."""

    def __init__(self, gains: PidGains | None = None, channels: Channels = Channels.ALL):
        self.gains = gains or PidGains()
        self.channels = channels
        p = channels.count
        self._kp = np.asarray(self.gains.kp[:p], dtype=float)
        self._ki = np.asarray(self.gains.ki[:p], dtype=float)
        self._kd = np.asarray(self.gains.kd[:p], dtype=float)
        self._int_limit = np.asarray(self.gains.integral_limit[:p], dtype=float)
        self._fb_limit = np.asarray(self.gains.feedback_limit[:p], dtype=float)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(self.channels.count)
        # what the last step cancelled and scaled by, for a law built on this one
        # (PID + DOB): the known drift f and g^-1
        self.drift_acceleration = np.zeros(self.channels.count)
        self.gain_inverse = np.ones(self.channels.count)
        self._diagnostics: dict[str, np.ndarray] = {}

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return dict(self._diagnostics)

    def step(self, inp: ControlInput) -> np.ndarray:
        """One step; returns ``u`` (3 or 6 entries). ``inp.applied_input_prev`` and
        ``inp.fill_fraction`` are not used: a PID has no observer that integrates the
        input, and no NN."""
        if self.channels is Channels.TRANSLATIONAL:
            fast = self._step_translational(inp)
            if fast is not None:
                return fast
        dt, state, reference, accel, mass, mass_rate, inertia = checked_inputs(
            self.channels,
            inp.dt_s,
            inp.xi,
            inp.xi_ref,
            inp.accel_ref,
            inp.mass_kg,
            inp.mass_rate_kgps,
            inp.inertia_diag_kgm2,
            self.gains.inertia_diag_kgm2,
        )
        if not all_finite(reference):
            raise NonFiniteInputError(f"xi_ref is not finite: {reference!r}")
        inertia_rate = (
            np.zeros(3)
            if inp.inertia_rate_diag_kgm2ps is None
            else np.asarray(inp.inertia_rate_diag_kgm2ps, dtype=float)
        )
        error = reference[0::2] - state[0::2]
        if self.channels is Channels.ALL:
            # Angles: take the short way round on yaw.
            error[5] = math.remainder(error[5], 2.0 * math.pi)
        error_rate = reference[1::2] - state[1::2]
        feedback = self._kp * error + self._ki * self.integral + self._kd * error_rate
        limited = np.minimum(np.maximum(feedback, -self._fb_limit), self._fb_limit)
        # Conditional integration: hold the integrator where the output is pinned and
        # the error would push it further.
        pinned = (limited != feedback) & (np.sign(error) == np.sign(feedback))
        self.integral = np.where(
            pinned,
            self.integral,
            np.minimum(np.maximum(self.integral + error * dt, -self._int_limit), self._int_limit),
        )
        ginv = input_gain_inverse(self.channels, mass, inertia)
        # the acceleration the law cancels: the known dynamics, or gravity alone
        if self.gains.feedforward_known_dynamics:
            drift = known_acceleration(
                self.channels, state, mass, mass_rate, inertia, inertia_rate,
                self.gains.gravity_mps2,
            )  # fmt: skip
        else:
            drift = np.zeros(self.channels.count)
            drift[2] = -self.gains.gravity_mps2
        self.drift_acceleration = drift
        self.gain_inverse = ginv
        u: np.ndarray = ginv * (accel + limited - drift)
        self._diagnostics = {"integral": self.integral.copy(), "feedback": limited, "u": u.copy()}
        return u

    def _step_translational(self, inp: ControlInput) -> np.ndarray | None:
        """:meth:`step` on the three translational channels in floats, the same
        arithmetic in the same order (numpy's per-call overhead on 3-vectors is most of
        what the step costs); None when an input is not what the fast path takes (the
        full path then raises the error that names it)."""
        try:
            dt, mass, mass_rate = float(inp.dt_s), float(inp.mass_kg), float(inp.mass_rate_kgps)
            xi = np.asarray(inp.xi, dtype=float).tolist()
            ref = np.asarray(inp.xi_ref, dtype=float).tolist()
            accel = np.asarray(inp.accel_ref, dtype=float).tolist()
        except (TypeError, ValueError):
            return None
        if not (
            _isfinite(dt) and dt > 0.0 and _isfinite(mass) and mass > 0.0 and _isfinite(mass_rate)
        ):
            return None
        if not (
            len(xi) == 6
            and len(ref) == 6
            and len(accel) == 3
            and all(map(_isfinite, xi))
            and all(map(_isfinite, ref))
            and all(map(_isfinite, accel))
        ):
            return None
        kp, ki, kd = self._kp.tolist(), self._ki.tolist(), self._kd.tolist()
        fb_limit, int_limit = self._fb_limit.tolist(), self._int_limit.tolist()
        integral = self.integral.tolist()
        gravity = self.gains.gravity_mps2
        known = self.gains.feedforward_known_dynamics
        drift_scale = -(mass_rate / mass)
        new_integral, limited, drift, u = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
        for i in range(3):
            error = ref[2 * i] - xi[2 * i]
            error_rate = ref[2 * i + 1] - xi[2 * i + 1]
            feedback = kp[i] * error + ki[i] * integral[i] + kd[i] * error_rate
            bound = fb_limit[i]
            out = min(max(feedback, -bound), bound)
            pinned = out != feedback and _sign(error) == _sign(feedback)
            if pinned:
                new_integral[i] = integral[i]
            else:
                bound = int_limit[i]
                new_integral[i] = min(max(integral[i] + error * dt, -bound), bound)
            limited[i] = out
            drift[i] = drift_scale * xi[2 * i + 1] if known else 0.0
        drift[2] -= gravity
        for i in range(3):
            u[i] = mass * (accel[i] + limited[i] - drift[i])
        self.integral = np.array(new_integral)
        self.drift_acceleration = np.array(drift)
        self.gain_inverse = np.full(3, mass)
        u_array = np.array(u)
        self._diagnostics = {
            "integral": self.integral.copy(),
            "feedback": np.array(limited),
            "u": u_array.copy(),
        }
        return u_array


_isfinite = math.isfinite


def _sign(value: float) -> float:
    """``np.sign`` of a finite float."""
    return 1.0 if value > 0.0 else -1.0 if value < 0.0 else 0.0
