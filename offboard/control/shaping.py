"""Fill-scheduled slosh shaping, available to every controller (pure, no I/O).

The first lateral sloshing mode of the spray tank moves with the liquid level: for a
liquid depth ``h`` (from the estimated volume and the tank's floor area),

    omega^2 = g k tanh(k h),   k = pi / L (rectangular, per axis), 1.841 / R (cylinder)

(``offboard.estimation.slosh_mode``: linear potential-flow sloshing, the same first
mode as the plant's, derived from offboard's own tank geometry and volume estimate).
Two ways to keep the controller from exciting that mode, both re-tuned every tick to
the current estimated fill:

* :class:`NotchFilter` — a biquad notch ``(s^2 + 2 zeta_z w s + w^2) /
  (s^2 + 2 zeta_p w s + w^2)`` on the horizontal commanded force (bilinear transform
  pre-warped at ``w``: unit gain at DC, ``zeta_z / zeta_p`` at ``w``).
* :class:`ZvShaper` — a zero-vibration input shaper on the reference: the impulses
  ``1 / (1 + K)`` at 0 and ``K / (1 + K)`` half a damped period later,
  ``K = exp(-zeta pi / sqrt(1 - zeta^2))``, applied to the reference's acceleration
  and, with the same impulses, to its velocity and position (so the feedback tracks
  the shaped motion instead of fighting it).

Both work per tank axis in the heading frame (body x along the tank's length); the
vertical axis passes unchanged. Below ``min_fill_fraction`` of the capacity the
stage passes everything through (the slosh mass vanishes, the mode's frequency -> 0).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import replace
from typing import Literal

import numpy as np

from offboard.control.common import GRAVITY_MPS2
from offboard.estimation.slosh_mode import TankGeometry, slosh_frequency_radps
from offboard.missions import ReferenceSample

ShaperMode = Literal["off", "notch", "zv"]


class NotchFilter:
    """One biquad notch (transposed direct form II) whose centre may move every step."""

    def __init__(self, width: float, depth: float) -> None:
        self.width = width
        self.depth = depth
        self.reset()

    def reset(self) -> None:
        self._s1 = 0.0
        self._s2 = 0.0
        self._started = False

    @staticmethod
    def coefficients(
        frequency_radps: float, dt_s: float, width: float, depth: float
    ) -> tuple[float, float, float, float, float] | None:
        """``(b0, b1, b2, a1, a2)`` normalised by ``a0``; None when the centre is not
        below the Nyquist frequency (with margin) or not positive: pass-through."""
        half = 0.5 * frequency_radps * dt_s
        if frequency_radps <= 0.0 or half >= 0.45 * math.pi:
            return None
        w = frequency_radps
        k = w / math.tan(half)  # pre-warped: the notch sits exactly at w
        kk, ww = k * k, w * w
        a0 = kk + 2.0 * width * w * k + ww
        b0 = (kk + 2.0 * depth * w * k + ww) / a0
        b1 = 2.0 * (ww - kk) / a0
        b2 = (kk - 2.0 * depth * w * k + ww) / a0
        a2 = (kk - 2.0 * width * w * k + ww) / a0
        return b0, b1, b2, b1, a2  # a1 == b1 for a notch

    def step(self, x: float, frequency_radps: float, dt_s: float) -> float:
        coefficients = self.coefficients(frequency_radps, dt_s, self.width, self.depth)
        if coefficients is None:  # pass through, and restart from the input later
            self._started = False
            return x
        b0, b1, b2, a1, a2 = coefficients
        if not self._started:  # start at the steady state of a constant input
            self._s2 = (b2 - a2) * x
            self._s1 = self._s2
            self._started = True
        y = b0 * x + self._s1
        self._s1 = b1 * x - a1 * y + self._s2
        self._s2 = b2 * x - a2 * y
        return y


def zv_impulses(frequency_radps: float, damping_ratio: float) -> tuple[float, float, float]:
    """ZV shaper ``(A1, A2, delay_s)``: A2 is applied ``delay_s`` (half the damped period)
    after A1."""
    damped = math.sqrt(1.0 - damping_ratio * damping_ratio)
    k = math.exp(-damping_ratio * math.pi / damped)
    return 1.0 / (1.0 + k), k / (1.0 + k), math.pi / (frequency_radps * damped)


def _heading(yaw_rad: float) -> np.ndarray:
    """Rotation heading frame -> world (about up)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ZvShaper:
    """ZV shaping of a reference's position, velocity and acceleration, per tank axis."""

    def __init__(self, damping_ratio: float) -> None:
        self.damping_ratio = damping_ratio
        self.reset()

    def reset(self) -> None:
        self._t = 0.0
        self._times: list[float] = []
        self._samples: list[np.ndarray] = []  # (3, 3): position, velocity, acceleration

    def _delayed(self, t: float) -> np.ndarray:
        """The reference at time ``t`` (linear interpolation; before the first sample,
        the first sample: the reference was at rest there before the shaper started)."""
        times = self._times
        i = bisect.bisect_right(times, t)
        if i == 0:
            return self._samples[0]
        if i == len(times):
            return self._samples[-1]
        t0, t1 = times[i - 1], times[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        blended: np.ndarray = (1.0 - w) * self._samples[i - 1] + w * self._samples[i]
        return blended

    def step(
        self, dt_s: float, ref: ReferenceSample, frequencies_radps: tuple[float, float] | None
    ) -> ReferenceSample:
        self._t += dt_s
        now = np.array([ref.position_enu_m, ref.velocity_enu_mps, ref.acceleration_enu_mps2])
        self._times.append(self._t)
        self._samples.append(now)
        if frequencies_radps is None or min(frequencies_radps) <= 0.0:
            self._prune(self._t)
            return ref
        rotation = _heading(ref.yaw_rad)
        shaped = now @ rotation  # rows in the heading frame (x @ R == R^T x per row)
        oldest = self._t
        for axis, frequency in enumerate(frequencies_radps):
            a1, a2, delay = zv_impulses(frequency, self.damping_ratio)
            past = self._delayed(self._t - delay) @ rotation
            shaped[:, axis] = a1 * shaped[:, axis] + a2 * past[:, axis]
            oldest = min(oldest, self._t - delay)
        self._prune(oldest)
        world = shaped @ rotation.T
        return replace(
            ref, position_enu_m=world[0], velocity_enu_mps=world[1], acceleration_enu_mps2=world[2]
        )

    def _prune(self, oldest_needed_s: float) -> None:
        """Drop samples older than the one just before ``oldest_needed_s``."""
        keep_from = max(bisect.bisect_right(self._times, oldest_needed_s) - 1, 0)
        if keep_from > 256:  # amortised: trim in batches
            del self._times[:keep_from]
            del self._samples[:keep_from]


class SloshShaper:
    """The control step's optional slosh stage: ``mode`` "notch" filters the commanded
    force, "zv" shapes the reference, "off" passes everything through."""

    def __init__(
        self,
        mode: ShaperMode,
        geometry: TankGeometry | None,
        capacity_l: float,
        *,
        notch_width: float = 0.15,
        notch_depth: float = 0.01,
        slosh_damping_ratio: float = 0.03,
        min_fill_fraction: float = 0.03,
        gravity_mps2: float = GRAVITY_MPS2,
    ) -> None:
        if mode not in ("off", "notch", "zv"):
            raise ValueError(f"shaper mode must be 'off', 'notch' or 'zv', got {mode!r}")
        if mode != "off" and geometry is None:
            raise ValueError(f"shaper mode {mode!r} needs the tank geometry")
        self.mode = mode
        self.geometry = geometry
        self.capacity_l = float(capacity_l)
        if not 0.0 <= notch_depth < notch_width:
            raise ValueError("notch_depth must be >= 0 and below notch_width")
        if not 0.0 <= slosh_damping_ratio < 1.0:
            raise ValueError("slosh_damping_ratio must be in [0, 1)")
        self.min_fill_fraction = float(min_fill_fraction)
        self.gravity_mps2 = gravity_mps2
        self._notches = [NotchFilter(notch_width, notch_depth) for _ in range(2)]
        self._zv = ZvShaper(slosh_damping_ratio)
        self.frequencies_radps: tuple[float, float] | None = None

    def reset(self) -> None:
        for notch in self._notches:
            notch.reset()
        self._zv.reset()
        self.frequencies_radps = None

    def _frequencies(self, liquid_volume_l: float) -> tuple[float, float] | None:
        if self.geometry is None or not math.isfinite(liquid_volume_l):
            return None
        if liquid_volume_l < self.min_fill_fraction * self.capacity_l:
            return None
        return slosh_frequency_radps(self.geometry, liquid_volume_l, self.gravity_mps2)

    def shape_reference(
        self, dt_s: float, ref: ReferenceSample, liquid_volume_l: float
    ) -> ReferenceSample:
        if self.mode != "zv":
            return ref
        self.frequencies_radps = self._frequencies(liquid_volume_l)
        return self._zv.step(dt_s, ref, self.frequencies_radps)

    def shape_force(
        self, dt_s: float, force_world_n: np.ndarray, yaw_rad: float, liquid_volume_l: float
    ) -> np.ndarray:
        if self.mode != "notch":
            return force_world_n
        self.frequencies_radps = frequencies = self._frequencies(liquid_volume_l)
        rotation = _heading(yaw_rad)
        heading = rotation.T @ np.asarray(force_world_n, dtype=float)
        for axis in range(2):
            frequency = 0.0 if frequencies is None else frequencies[axis]
            heading[axis] = self._notches[axis].step(float(heading[axis]), frequency, dt_s)
        shaped: np.ndarray = rotation @ heading
        return shaped
