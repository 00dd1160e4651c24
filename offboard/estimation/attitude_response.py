"""The autopilot's attitude response, identified online: a first-order lag plus a delay.

Model (per tilt axis, the horizontal components of the body z axis in the world)::

    y(t) = tilt measured,  u(t) = tilt commanded
    tau * dy/dt = u(t - delay) - y(t)

held over one control period ``dt`` (zero-order hold, delay a whole number of
periods ``n``) this is exactly::

    y[k] = a * y[k-1] + (1 - a) * u[k-1-n],    a = exp(-dt / tau)

The estimator runs that model for every point of a grid of time constants and
delays side by side (output error: each model is driven by the commands only,
never by the noisy measurement, so measurement noise does not bias it), and
scores each by its exponentially forgotten squared prediction error. The
estimate is the best grid point, refined by a parabola through its neighbours
in ``log(tau)``. Only exciting samples (the command moved away from the
measured attitude by more than ``excitation_rad`` within the delay window)
score or forget: in a steady hover every model agrees and nothing is learned,
and what was learned is kept. Until ``min_exciting_samples`` have been seen the
prior (the profile's values) is reported. Pure: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AttitudeResponseConfig:
    dt_s: float  # the control period the samples come at
    tau_prior_s: float = 0.15
    delay_prior_s: float = 0.0
    tau_min_s: float = 0.02
    tau_max_s: float = 1.0
    delay_max_s: float = 0.2
    n_tau: int = 40
    forgetting: float = 0.998  # per exciting sample (time constant ~ 5 s at 100 Hz)
    excitation_rad: float = 0.01
    min_exciting_samples: int = 100

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ValueError("dt_s must be positive")
        if not 0.0 < self.tau_min_s < self.tau_max_s:
            raise ValueError("need 0 < tau_min_s < tau_max_s")
        if not self.tau_min_s <= self.tau_prior_s <= self.tau_max_s:
            raise ValueError("tau_prior_s must lie within tau_min_s..tau_max_s")
        if not 0.0 <= self.delay_prior_s <= self.delay_max_s:
            raise ValueError("delay_prior_s must lie within 0..delay_max_s")
        if self.n_tau < 3:
            raise ValueError("n_tau must be at least 3")
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError("forgetting must be in (0, 1]")


@dataclass(frozen=True)
class AttitudeResponse:
    tau_s: float
    delay_s: float
    identified: bool  # False: the prior (not enough exciting samples yet)
    exciting_samples: int
    fit_rms_rad: float  # RMS prediction error of the best model (nan before any)

    @property
    def lead_s(self) -> float:
        """How far ahead a command must look so the lagged response meets it
        (first-order approximation of the delay: ``exp(-d s) ~ 1 - d s``)."""
        return self.tau_s + self.delay_s


def tilt_vector(q_body_to_enu: np.ndarray) -> np.ndarray:
    """The horizontal (ENU x, y) components of the body z axis: the tilt, 2-vector."""
    w, x, y, z = (float(v) for v in q_body_to_enu)
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x)])


class AttitudeResponseEstimator:
    """Online first-order-plus-delay fit of measured to commanded tilt."""

    def __init__(self, config: AttitudeResponseConfig) -> None:
        self.config = config
        c = config
        self._taus = np.geomspace(c.tau_min_s, c.tau_max_s, c.n_tau)
        self._n_delay = math.floor(c.delay_max_s / c.dt_s + 1e-9) + 1
        self._delays = np.arange(self._n_delay) * c.dt_s
        self._a = np.exp(-c.dt_s / self._taus)[:, None, None]  # (tau, 1, 1)
        self.reset()

    def reset(self) -> None:
        shape = (len(self._taus), self._n_delay, 2)
        self._model: np.ndarray | None = None
        self._shape = shape
        self._history: np.ndarray | None = None  # (n_delay, 2): u[k-1], u[k-2], ...
        self._cost = np.zeros(shape[:2])
        self._weight = 0.0
        self.exciting_samples = 0

    def restart(self) -> None:
        """A gap in the samples (a new flight): the models start again from the next
        measurement, what was learned stays."""
        self._model = None
        self._history = None

    def update(self, u_prev: np.ndarray, y: np.ndarray) -> None:
        """One period: ``u_prev`` the tilt commanded last period, ``y`` the tilt now."""
        u_prev = np.asarray(u_prev, float)
        y = np.asarray(y, float)
        if not (np.all(np.isfinite(u_prev)) and np.all(np.isfinite(y))):
            return
        if self._history is None or self._model is None:
            self._history = np.repeat(u_prev[None, :], self._n_delay, axis=0)
            self._model = np.broadcast_to(y, self._shape).copy()
            return
        self._history = np.roll(self._history, 1, axis=0)
        self._history[0] = u_prev
        # model[tau, n] driven by u[k-1-n]
        self._model = self._a * self._model + (1.0 - self._a) * self._history[None, :, :]
        exciting = float(np.max(np.abs(self._history - y[None, :]))) > self.config.excitation_rad
        if not exciting:
            # keep the models near the truth between manoeuvres, learn nothing
            self._model += 0.05 * (y - self._model)
            return
        error = np.sum((self._model - y) ** 2, axis=2)
        lam = self.config.forgetting
        self._cost = lam * self._cost + error
        self._weight = lam * self._weight + 1.0
        self.exciting_samples += 1

    def estimate(self) -> AttitudeResponse:
        c = self.config
        if self.exciting_samples < c.min_exciting_samples or self._weight <= 0.0:
            fit = math.nan
            if self._weight > 0.0:
                fit = math.sqrt(float(np.min(self._cost)) / self._weight / 2.0)
            return AttitudeResponse(
                c.tau_prior_s, c.delay_prior_s, False, self.exciting_samples, fit
            )
        i, n = np.unravel_index(int(np.argmin(self._cost)), self._cost.shape)
        log_tau = math.log(float(self._taus[i]))
        if 0 < i < len(self._taus) - 1:
            lo, mid, hi = (float(v) for v in self._cost[i - 1 : i + 2, n])
            curvature = lo - 2.0 * mid + hi
            if curvature > 0.0:
                step = math.log(float(self._taus[i + 1] / self._taus[i]))
                log_tau += 0.5 * (lo - hi) / curvature * step
        tau = min(max(math.exp(log_tau), c.tau_min_s), c.tau_max_s)
        fit = math.sqrt(float(self._cost[i, n]) / self._weight / 2.0)
        return AttitudeResponse(tau, float(self._delays[n]), True, self.exciting_samples, fit)
