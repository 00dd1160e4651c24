"""Statistics of the campaign (pure numpy): worst cases and paired bootstrap CIs.

Runs are paired by ``(cell, seed)``: every controller flies the same cell with the
same seed (the same gusts, sensor noise and slosh), so a controller's difference
from another is taken run by run and the bootstrap resamples the pairs.

* ``worst``: the worst cell, each cell estimated by the mean over its seeds;
* :func:`paired_mean_diff_ci`: CI of the mean paired difference ``a - b``;
* :func:`worst_case_cis`: CIs of each controller's worst cell and of the relative
  reduction ``1 - worst_a / worst_b``, resampling the seeds within every cell with
  the same draws for both controllers (paired).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

DEFAULT_RESAMPLES = 2000
DEFAULT_SEED = 20261223


@dataclass(frozen=True)
class Interval:
    estimate: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float | None]:
        """JSON-ready: a bound that is not defined (no finite samples) is None."""
        return {
            name: (float(v) if math.isfinite(v) else None)
            for name, v in (("estimate", self.estimate), ("low", self.low), ("high", self.high))
        }

    def overlaps(self, other: Interval) -> bool:
        return not (self.high < other.low or other.high < self.low)


def _interval(estimate: float, samples: np.ndarray, level: float) -> Interval:
    tail = 50.0 * (1.0 - level)
    samples = samples[np.isfinite(samples)]
    if samples.size == 0:
        return Interval(float(estimate), math.nan, math.nan)
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return Interval(float(estimate), float(low), float(high))


def paired_mean_diff_ci(
    a: np.ndarray,
    b: np.ndarray,
    *,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = 0.95,
    seed: int = DEFAULT_SEED,
) -> Interval:
    """Percentile-bootstrap CI of ``mean(a - b)`` over pairs (NaN pairs dropped)."""
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in size: {a.size} vs {b.size}")
    diff = a - b
    diff = diff[np.isfinite(diff)]
    if diff.size == 0:
        nan = float("nan")
        return Interval(nan, nan, nan)
    rng = np.random.default_rng(seed)
    index = rng.integers(0, diff.size, size=(resamples, diff.size))
    return _interval(float(np.mean(diff)), np.mean(diff[index], axis=1), level)


def worst_cell(values: np.ndarray) -> float:
    """Worst (largest) cell of a (cells, seeds) array, each cell its seed mean."""
    values = np.asarray(values, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a cell without finite runs
        means = np.nanmean(values, axis=1) if values.size else np.zeros(0)
    return float(np.nanmax(means)) if np.any(np.isfinite(means)) else math.nan


def _resampled_worst(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    # values (cells, seeds); index (B, cells, seeds) seed draws per cell
    drawn = np.take_along_axis(values[None, :, :], index, axis=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = np.nanmean(drawn, axis=2)
    worst = np.max(np.where(np.isfinite(means), means, -np.inf), axis=1)
    return np.asarray(np.where(np.isfinite(worst), worst, np.nan))


def worst_case_cis(
    a: np.ndarray,
    b: np.ndarray,
    *,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = 0.95,
    seed: int = DEFAULT_SEED,
) -> dict[str, Interval]:
    """CIs of ``worst_cell(a)``, ``worst_cell(b)`` and ``1 - worst(a) / worst(b)``;
    ``a`` and ``b`` are (cells, seeds) arrays paired element by element."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"need two (cells, seeds) arrays of one shape, got {a.shape}, {b.shape}")
    rng = np.random.default_rng(seed)
    cells, seeds = a.shape
    index = rng.integers(0, seeds, size=(resamples, cells, seeds))
    wa = _resampled_worst(a, index)
    wb = _resampled_worst(b, index)
    with np.errstate(all="ignore"):
        reduction = 1.0 - wa / wb
    worst_a, worst_b = worst_cell(a), worst_cell(b)
    return {
        "a": _interval(worst_a, wa, level),
        "b": _interval(worst_b, wb, level),
        "reduction": _interval(
            1.0 - worst_a / worst_b if worst_b else float("nan"), reduction, level
        ),
    }
