"""Baseline: the PID law plus a first-order disturbance observer (PID + DOB).

What AIPI-SMC's NN identifier, switching term and adaptive PI add beyond a plain
disturbance observer is measured against this controller. Per channel, with the
model ``rate_dot = g u + f + d`` (``g = 1/M`` or ``1/I``, ``f`` the known drift of
``common.known_acceleration``, ``d`` the lumped unknown acceleration):

* Observer: ``d_hat_dot = L (d - d_hat)`` with ``d`` seen through the measured rate,
  ``d_k = (rate_k - rate_{k-1}) / dt - g u_{k-1} - f_{k-1}``, and the relaxation
  integrated exactly: ``d_hat += (1 - exp(-L dt)) (d_k - d_hat)``. A constant
  disturbance is estimated with the time constant ``1 / L``. ``u_{k-1}`` is the input
  the vehicle actually received (``ControlInput.applied_input_prev``, the same signal
  AIPI-SMC's observer integrates) when the caller gives it, else the previous command.
* Clamp ``|d_hat_i| <= disturbance_limit_i``; the estimate of a channel is frozen over
  an interval in which the vehicle did not get its command (saturation: the applied
  force's magnitude, or a torque, differs from the command by more than
  ``saturation_tolerance``).
* Output: ``u = u_PID - g^-1 d_hat``, ``u_PID``, ``g^-1`` and ``f`` those of the
  :class:`PidController` it holds (one PID step per step; nothing of it repeated here).

``L = 0`` on every channel gives exactly the PID.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from offboard.control.common import (
    Channels,
    ControlInput,
    NonFiniteInputError,
    NonFiniteOutputError,
    SixNonNegative,
    SixPositive,
)
from offboard.control.pid import PidController, PidGains
from offboard.vec import all_finite, norm


class PidDobGains(PidGains):
    """The PID's gains plus the observer's, per channel ``[x, y, z, roll, pitch, yaw]``."""

    # observer bandwidth L (1/s): time constant 1/L of the estimate; 0 switches it off.
    # Yaw is off: fed back there it raised the yaw IAE sevenfold in the torque-level
    # study (docs/control.md)
    observer_gain: SixNonNegative = (3.0, 3.0, 3.0, 10.0, 10.0, 0.0)
    # clamp of the estimated disturbance acceleration (m/s^2, rad/s^2)
    disturbance_limit: SixPositive = (4.0, 4.0, 4.0, 20.0, 20.0, 20.0)
    # relative shortfall of the applied input beyond which the estimate freezes
    saturation_tolerance: float = Field(default=0.05, gt=0.0)


class PidDobController:
    """A :class:`PidController` (``self.pid``) with a first-order disturbance observer
    on top: the PID's output, its ``g^-1`` and its known drift are used as they are,
    the observer's estimate is subtracted."""

    def __init__(self, gains: PidDobGains | None = None, channels: Channels = Channels.ALL):
        self.gains = gains or PidDobGains()
        self.channels = channels
        self.pid = PidController(self.gains, channels)
        p = channels.count
        self._lam = np.asarray(self.gains.observer_gain[:p], dtype=float)
        self._limit = np.asarray(self.gains.disturbance_limit[:p], dtype=float)
        self._blend_cache: tuple[float, np.ndarray] | None = None
        self.reset()

    def reset(self) -> None:
        self.pid.reset()
        self.disturbance_estimate = np.zeros(self.channels.count)
        self._rate_prev: np.ndarray | None = None
        self._model_accel_prev = np.zeros(self.channels.count)  # f_{k-1}
        self._ginv_prev = np.ones(self.channels.count)
        self._u_prev: np.ndarray | None = None
        self._frozen = np.zeros(self.channels.count, dtype=bool)
        self._diagnostics: dict[str, np.ndarray] = {}

    @property
    def integral(self) -> np.ndarray:
        return self.pid.integral

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return dict(self._diagnostics)

    def step(self, inp: ControlInput) -> np.ndarray:
        """One step; ``inp.applied_input_prev`` (3 force entries or one per channel)
        replaces the previous command in the observer where it is given."""
        # the observer's own input first: a bad one leaves the PID's integrator alone
        applied = self._applied(inp.applied_input_prev)
        # the PID validates the rest and raises before any state here moves; it also
        # gives the g^-1 and the known drift f of this step
        u_pid = self.pid.step(inp)
        ginv = self.pid.gain_inverse
        dt = float(inp.dt_s)
        rate = np.asarray(inp.xi, dtype=float).reshape(-1)[1::2].copy()
        estimate = self.disturbance_estimate
        frozen = np.zeros(self.channels.count, dtype=bool)
        if self._rate_prev is not None and self._u_prev is not None:
            u_in = self._u_prev.copy()
            if applied is not None:
                count = applied.shape[0]
                u_in[:count] = applied
                frozen = self._saturated(applied, self._u_prev)
            seen = (rate - self._rate_prev) / dt - u_in / self._ginv_prev - self._model_accel_prev
            blend = self._blend(dt)
            estimate = np.where(frozen, estimate, estimate + blend * (seen - estimate))
            estimate = np.minimum(np.maximum(estimate, -self._limit), self._limit)
        u: np.ndarray = u_pid - ginv * estimate
        if not all_finite(u):
            raise NonFiniteOutputError(f"PID + DOB produced a non-finite output {u!r}")
        # commit the observer's state for the next interval (the drift the PID cancelled)
        model = self.pid.drift_acceleration.copy()
        self.disturbance_estimate = estimate
        self._frozen = frozen
        self._rate_prev = rate
        self._model_accel_prev = model
        self._ginv_prev = ginv
        self._u_prev = u.copy()
        self._diagnostics = {
            **self.pid.diagnostics,
            "disturbance_estimate": estimate.copy(),
            "disturbance_force_estimate": ginv * estimate,
            "observer_frozen": frozen.astype(float),
            "u": u.copy(),
        }
        return u

    def _blend(self, dt: float) -> np.ndarray:
        """The observer's blend ``1 - exp(-lambda dt)`` (the loop's dt is steady: the
        last one's kept)."""
        cached = self._blend_cache
        if cached is not None and cached[0] == dt:
            return cached[1]
        blend: np.ndarray = 1.0 - np.exp(-self._lam * dt)
        self._blend_cache = (dt, blend)
        return blend

    def _applied(self, applied_input_prev: np.ndarray | None) -> np.ndarray | None:
        if applied_input_prev is None:
            return None
        applied = np.asarray(applied_input_prev, dtype=float).reshape(-1)
        if applied.shape[0] not in (3, self.channels.count):
            raise ValueError(f"applied_input_prev must have 3 or {self.channels.count} entries")
        if not all_finite(applied):
            raise NonFiniteInputError(f"applied_input_prev is not finite: {applied!r}")
        return applied

    def _saturated(self, applied: np.ndarray, commanded: np.ndarray) -> np.ndarray:
        """Channels whose command the vehicle did not receive over the last interval:
        the force by its magnitude (the attitude loop's lag turns it, a clamp shortens
        it), each torque by itself."""
        tolerance = self.gains.saturation_tolerance
        frozen = np.zeros(self.channels.count, dtype=bool)
        force_cmd = norm(commanded[:3])
        short = abs(norm(applied[:3]) - force_cmd)
        frozen[:3] = short > tolerance * max(force_cmd, 1e-9)
        if applied.shape[0] > 3:
            torque_scale = max(norm(commanded[3:]), 1e-9)
            frozen[3:] = np.abs(applied[3:] - commanded[3:]) > tolerance * torque_scale
        return frozen
