"""The closed attitude loop identified from what was commanded and what was flown, pure.

Model, per tilt axis (roll or pitch), commanded angle ``u`` to flown angle ``y``,
a second-order system with a pure delay (SOPDT)::

    y(s) / u(s) = K * wn^2 / (s^2 + 2 zeta wn s + wn^2) * exp(-delay * s)

fitted by output error: the model is driven by the commanded angle alone, never by
the measured one, so sensor noise and the slosh's wobble on the flown angle do not
bias it. Each segment (one axis of one excitation program) is fitted as deviations
from its first samples, with its own constant offset (the trim the loop holds). The
gain and offsets are linear and solved exactly at every point; (wn, zeta, delay) are
searched on a grid and polished by a Nelder-Mead simplex.

From the fit, the figures the calibration compares (``LoopFit``):

* ``delay_s``: the pure delay;
* ``time_constant_s``: the time the delay-free unit step response needs to reach
  63.2 % (a first-order lag's time constant; for the second-order model the same
  definition);
* ``overshoot``: the unit step response's peak above 1 (0 when it has none);
* ``bandwidth_hz``: where ``|G(jw)| / G(0)`` falls to -3 dB (the delay does not
  change the magnitude).

Pure: numpy (and a numba kernel for the model's recurrence), arrays in, numbers out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numba
import numpy as np

DT_S = 0.002  # the grid segments are resampled on (a held setpoint lands within it)
PRE_ROLL_S = 0.3  # segment samples before the first step (the trim it starts from)


@dataclass(frozen=True)
class Segment:
    """One axis of one excitation: commanded and flown angle on a uniform grid (rad)."""

    u: np.ndarray
    y: np.ndarray
    dt_s: float = DT_S
    label: str = ""


@dataclass(frozen=True)
class LoopFit:
    omega_n_radps: float
    zeta: float
    gain: float
    delay_s: float
    rms_rad: float  # output error RMS of the fit
    samples: int
    time_constant_s: float
    overshoot: float
    bandwidth_hz: float

    def as_dict(self) -> dict[str, float]:
        return {k: round(float(v), 4) for k, v in asdict(self).items()}


def _zoh(omega_n: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the unit-gain second-order model
    (states: output and its rate), by the augmented matrix exponential."""
    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, 0] = -omega_n * omega_n
    m[1, 1] = -2.0 * zeta * omega_n
    m[1, 2] = omega_n * omega_n
    m *= dt
    squarings = 0
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    while norm > 0.25:
        m *= 0.5
        norm *= 0.5
        squarings += 1
    e = np.eye(3)
    term = np.eye(3)
    for k in range(1, 14):
        term = term @ m / k
        e = e + term
    for _ in range(squarings):
        e = e @ e
    return np.ascontiguousarray(e[:2, :2]), np.ascontiguousarray(e[:2, 2])


def _simulate(u: np.ndarray, dt: float, omega_n: float, zeta: float, delay: float) -> np.ndarray:
    a, b = _zoh(omega_n, zeta, dt)
    return _recurrence(u, a, b, delay / dt)


@numba.njit(cache=True)
def _recurrence(u: np.ndarray, a: np.ndarray, b: np.ndarray, shift: float) -> np.ndarray:
    """The discretised model driven by ``u`` delayed by ``shift`` samples, from rest."""
    whole = math.floor(shift)
    frac = shift - whole
    n = u.size
    y = np.empty(n)
    x0 = 0.0
    x1 = 0.0
    for k in range(n):
        y[k] = x0
        i = k - whole
        v = u[i] if i >= 0 else u[0]
        if frac > 0.0:
            j = i - 1
            v = (1.0 - frac) * v + frac * (u[j] if j >= 0 else u[0])
        n0 = a[0, 0] * x0 + a[0, 1] * x1 + b[0] * v
        x1 = a[1, 0] * x0 + a[1, 1] * x1 + b[1] * v
        x0 = n0
    return y


def sopdt_response(
    u: np.ndarray, dt_s: float, omega_n: float, zeta: float, gain: float, delay_s: float = 0.0
) -> np.ndarray:
    """The model's output for ``u`` held over each sample (zero-order hold), from rest
    (the output at sample k is the state after k holds). A delay between grid points
    is linear interpolation of the shifted input."""
    u = np.ascontiguousarray(u, dtype=float)
    if u.size == 0:
        return u.copy()
    out: np.ndarray = _simulate(u, float(dt_s), float(omega_n), float(zeta), float(delay_s))
    return np.asarray(gain * out, dtype=float)


def step_figures(omega_n: float, zeta: float) -> tuple[float, float, float]:
    """(63 % time, overshoot, -3 dB bandwidth Hz) of the unit-gain, delay-free model."""
    horizon = 12.0 / (max(zeta, 0.05) * omega_n) + 20.0 / omega_n
    dt = min(horizon / 20000.0, 0.05 / omega_n)
    n = int(horizon / dt) + 2
    y = sopdt_response(np.ones(n), dt, omega_n, zeta, 1.0)
    above = np.nonzero(y >= 1.0 - math.exp(-1.0))[0]
    if above.size:  # interpolated between the samples either side
        k = int(above[0])
        frac = (1.0 - math.exp(-1.0) - y[k - 1]) / (y[k] - y[k - 1])
        t63 = (k - 1 + frac) * dt
    else:
        t63 = math.nan
    overshoot = max(0.0, float(np.max(y)) - 1.0)
    a = 1.0 - 2.0 * zeta**2
    bandwidth = omega_n * math.sqrt(a + math.sqrt(a * a + 1.0)) / (2.0 * math.pi)
    return float(t63), overshoot, bandwidth


def _deviations(seg: Segment) -> Segment:
    n0 = max(1, min(seg.u.size, round(PRE_ROLL_S / seg.dt_s)))
    return Segment(seg.u - float(np.mean(seg.u[:n0])), seg.y - float(np.mean(seg.y[:n0])),
                   seg.dt_s, seg.label)  # fmt: skip


def _cost_function(
    segments: Sequence[Segment],
) -> Callable[[float, float, float], tuple[float, float]]:
    """cost(omega_n, zeta, delay) -> (sum of squared output errors, gain): the gain and
    each segment's offset, linear in the output, solved for exactly at each point."""
    dt = segments[0].dt_s
    us = [np.ascontiguousarray(s.u) for s in segments]
    ys = [s.y for s in segments]

    def cost(omega_n: float, zeta: float, delay: float) -> tuple[float, float]:
        a, b = _zoh(omega_n, zeta, dt)
        sims = [_recurrence(u, a, b, delay / dt) for u in us]
        # per segment: y = K m + c; with c eliminated, K from the centred sums
        num = den = 0.0
        for m, y in zip(sims, ys, strict=True):
            mc, yc = m - m.mean(), y - y.mean()
            num += float(mc @ yc)
            den += float(mc @ mc)
        gain = num / den if den > 0.0 else 0.0
        total = 0.0
        for m, y in zip(sims, ys, strict=True):
            r = y - gain * m
            r = r - r.mean()
            total += float(r @ r)
        return total, gain

    return cost


def identify_loop(
    segments: Sequence[Segment],
    max_delay_s: float = 0.4,
    omega_bounds_radps: tuple[float, float] = (1.0, 250.0),
) -> LoopFit:
    """The SOPDT model that best explains every segment at once (output error): a grid
    over (wn, zeta, delay), then a Nelder-Mead polish from its best point."""
    if not segments:
        raise ValueError("identify_loop needs at least one segment")
    dt = segments[0].dt_s
    if any(abs(s.dt_s - dt) > 1e-12 for s in segments):
        raise ValueError("segments must share one sample period")
    if any(s.u.shape != s.y.shape or s.u.size < 10 for s in segments):
        raise ValueError("each segment needs u and y of one length, at least 10 samples")
    if any(not (np.all(np.isfinite(s.u)) and np.all(np.isfinite(s.y))) for s in segments):
        raise ValueError("segments must be finite")
    cost = _cost_function([_deviations(s) for s in segments])
    lo = np.array([math.log(omega_bounds_radps[0]), 0.05, 0.0])
    hi = np.array([math.log(omega_bounds_radps[1]), 3.0, max_delay_s])
    best = (math.inf, np.zeros(3))
    for log_wn in np.linspace(lo[0], hi[0], 24):
        for zeta in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0, 1.3, 1.8, 2.5):
            for delay in np.arange(0.0, max_delay_s + 1e-9, 0.02):
                c, _ = cost(math.exp(log_wn), zeta, float(delay))
                if c < best[0]:
                    best = (c, np.array([log_wn, zeta, delay]))

    def f(x: np.ndarray) -> float:
        if np.any(x < lo) or np.any(x > hi):
            return math.inf
        return cost(math.exp(x[0]), float(x[1]), float(x[2]))[0]

    x = _nelder_mead(f, best[1], np.array([0.1, 0.08, 0.01]))
    total, gain = cost(math.exp(x[0]), float(x[1]), float(x[2]))
    n = sum(s.u.size for s in segments)
    wn, zeta = math.exp(float(x[0])), float(x[1])
    t63, overshoot, bandwidth = step_figures(wn, zeta)
    return LoopFit(wn, zeta, gain, float(x[2]), math.sqrt(total / n), n, t63, overshoot, bandwidth)


def _nelder_mead(
    f: Callable[[np.ndarray], float], x0: np.ndarray, step: np.ndarray, iterations: int = 300
) -> np.ndarray:
    """A plain Nelder-Mead simplex (reflection, expansion, contraction, shrink)."""
    simplex = [x0.astype(float)]
    for i in range(x0.size):
        x = x0.astype(float).copy()
        x[i] += step[i]
        simplex.append(x)
    values = [f(x) for x in simplex]
    for _ in range(iterations):
        order = np.argsort(values)
        simplex = [simplex[i] for i in order]
        values = [values[i] for i in order]
        if abs(values[-1] - values[0]) <= 1e-12 * (abs(values[0]) + 1e-18):
            break
        centroid = np.mean(simplex[:-1], axis=0)
        worst = simplex[-1]
        reflected = centroid + (centroid - worst)
        fr = f(reflected)
        if fr < values[0]:
            expanded = centroid + 2.0 * (centroid - worst)
            fe = f(expanded)
            simplex[-1], values[-1] = (expanded, fe) if fe < fr else (reflected, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = reflected, fr
        else:
            contracted = centroid + 0.5 * (worst - centroid)
            fc = f(contracted)
            if fc < values[-1]:
                simplex[-1], values[-1] = contracted, fc
            else:
                simplex = [simplex[0] + 0.5 * (x - simplex[0]) for x in simplex]
                values = [f(x) for x in simplex]
    return simplex[int(np.argmin(values))]


def roll_pitch(q_body_to_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad, ENU/FLU Euler) of quaternions (w, x, y, z), shape (n, 4)."""
    q = np.asarray(q_body_to_enu, dtype=float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def held(t_src: np.ndarray, values: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """A setpoint stream as the autopilot holds it: the latest value at each grid time."""
    idx = np.searchsorted(t_src, t_grid, side="right") - 1
    return np.asarray(values)[np.clip(idx, 0, len(values) - 1)]


def program_starts(
    t_s: np.ndarray, command_rad: np.ndarray, amplitude_rad: float, program_s: float
) -> list[float]:
    """Where each excitation program begins: the first jump of about the amplitude in
    the commanded angle (between two setpoints), and after each program's length the
    next such jump."""
    jumps = np.nonzero(np.abs(np.diff(command_rad)) > 0.6 * amplitude_rad)[0]
    starts: list[float] = []
    for j in jumps:
        t = float(t_s[j + 1])
        if not starts or t >= starts[-1] + program_s - 0.05:
            starts.append(t)
    return starts


def segments_of(
    t_cmd: np.ndarray,
    q_cmd: np.ndarray,
    t_truth: np.ndarray,
    q_truth: np.ndarray,
    windows: Sequence[tuple[str, float, float]],
    dt_s: float = DT_S,
) -> list[Segment]:
    """One segment per (axis, start, end) window (plant time): the commanded angle held,
    the flown one interpolated, on a grid from ``PRE_ROLL_S`` before the start."""
    cmd_roll, cmd_pitch = roll_pitch(q_cmd)
    fly_roll, fly_pitch = roll_pitch(q_truth)
    out = []
    for axis, start, end in windows:
        grid = np.arange(start - PRE_ROLL_S, end, dt_s)
        u_src, y_src = (cmd_roll, fly_roll) if axis == "roll" else (cmd_pitch, fly_pitch)
        u = held(t_cmd, u_src, grid)
        y = np.interp(grid, t_truth, y_src)
        out.append(Segment(u, y, dt_s, f"{axis}@{start:.1f}"))
    return out


def relative_gaps(mock: dict[str, float], firmware: dict[str, float]) -> dict[str, float]:
    """|mock - firmware| / |firmware| per figure; overshoot (a fraction near 0 on a well
    damped loop) as the absolute difference instead."""
    out: dict[str, float] = {}
    for key in ("time_constant_s", "delay_s", "overshoot", "bandwidth_hz"):
        a, b = float(mock[key]), float(firmware[key])
        if key == "overshoot":
            out[key] = abs(a - b)
        else:
            out[key] = abs(a - b) / abs(b) if b else math.inf
    return out
