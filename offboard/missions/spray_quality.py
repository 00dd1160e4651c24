"""How well a flight laid the spray down: metrics over a recorded track (pure numpy).

A spray line is a stretch of the record during which the pump is on; the line
itself is the straight segment from the reference position at the stretch's first
sample to the one at its last (a spray pass switches the pump on only on its
straight field lines, so this is the line the reference flew). Over each stretch:

* **cross-track error** (XTE): the horizontal signed distance of the vehicle from
  that line, positive to the left of the direction of travel; RMS and 95th
  percentile of ``|XTE|`` over the samples, and the fraction of the *sprayed
  length* (the vehicle's horizontal path length while spraying) flown with
  ``|XTE|`` above ``xte_limit_m`` (0.25 m: a quarter of a typical nozzle spacing,
  where the overlap of neighbouring swaths visibly thins);
* **height error**: ``|z - z_ref|`` while spraying, 95th percentile (the swath
  width and the drift grow with height);
* **along-track speed error**: ``|v . t - v_ref . t| / |v_ref . t|`` with ``t`` the
  line's unit direction, 95th percentile (the dose per area is flow / speed).

Over the whole record:

* **recovery** after each event (pump switch, mass step, gust...): the peak
  position error ``|p - p_ref|`` within ``event_window_s`` and the time after the
  event from which it stays within ``recovery_tolerance_m`` (5 cm) up to the
  window's end (None if it never settles inside the window);
* **effort**: RMS of the tilt rate (the time derivative of the tilt angle), the
  standard deviation of the thrust, the time spent saturated.

Samples are assumed uniformly spaced enough that every sample stands for the same
time: RMS and percentiles are over samples, the saturated time is a sum of sample
intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

XTE_LIMIT_M = 0.25
RECOVERY_TOLERANCE_M = 0.05
EVENT_WINDOW_S = 5.0
# a pump-on stretch shorter than this is no line (a switching glitch): skipped
MIN_LINE_LENGTH_M = 0.5
# below this reference speed the relative speed error is not defined
MIN_REFERENCE_SPEED_MPS = 0.1


@dataclass(frozen=True)
class SprayLine:
    """One pump-on stretch: sample indices ``[start, stop)`` and the straight line."""

    start: int
    stop: int
    origin_enu_m: np.ndarray  # (2,) horizontal
    direction: np.ndarray  # (2,) unit, direction of travel
    length_m: float


@dataclass(frozen=True)
class Recovery:
    event_s: float
    peak_error_m: float
    time_to_within_tolerance_s: float | None


@dataclass(frozen=True)
class SprayQuality:
    lines: int
    sprayed_length_m: float
    xte_rms_m: float | None
    xte_p95_m: float | None
    xte_fraction_over_limit: float | None
    xte_limit_m: float
    height_error_p95_m: float | None
    speed_error_p95_rel: float | None
    recovery: tuple[Recovery, ...]
    tilt_rate_rms_radps: float | None
    thrust_std: float | None
    saturated_time_s: float | None

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["recovery"] = [asdict(r) for r in self.recovery]
        return out


def _as_array(name: str, value: object, shape_tail: tuple[int, ...], n: int | None) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (N, {', '.join(map(str, shape_tail))})")
    if n is not None and array.shape[0] != n:
        raise ValueError(f"{name} has {array.shape[0]} samples, expected {n}")
    return array


def spray_lines(
    position_ref_enu_m: np.ndarray, pump_on: np.ndarray, min_length_m: float = MIN_LINE_LENGTH_M
) -> list[SprayLine]:
    """The pump-on stretches of a record and the straight line each one flew."""
    on = np.asarray(pump_on, dtype=bool)
    ref = np.asarray(position_ref_enu_m, dtype=float)
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    lines = []
    for start, stop in zip(starts, stops, strict=True):
        origin = ref[start, :2]
        span = ref[stop - 1, :2] - origin
        length = float(np.hypot(span[0], span[1]))
        if length < min_length_m:
            continue
        lines.append(SprayLine(int(start), int(stop), origin.copy(), span / length, length))
    return lines


def cross_track_error(
    position_enu_m: np.ndarray, position_ref_enu_m: np.ndarray, pump_on: np.ndarray
) -> np.ndarray:
    """Signed horizontal distance from the current spray line (left positive); NaN
    where the pump is off or the stretch is too short to be a line."""
    position = np.asarray(position_enu_m, dtype=float)
    xte = np.full(position.shape[0], np.nan)
    for line in spray_lines(position_ref_enu_m, pump_on):
        xte[line.start : line.stop] = _line_xte(position, line)
    return xte


def _line_xte(position_enu_m: np.ndarray, line: SprayLine) -> np.ndarray:
    offset = position_enu_m[line.start : line.stop, :2] - line.origin_enu_m
    # 2-D cross product direction x offset: positive to the left of travel
    xte: np.ndarray = line.direction[0] * offset[:, 1] - line.direction[1] * offset[:, 0]
    return xte


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def recovery_after(
    t_s: np.ndarray,
    error_m: np.ndarray,
    event_s: float,
    window_s: float = EVENT_WINDOW_S,
    tolerance_m: float = RECOVERY_TOLERANCE_M,
) -> Recovery | None:
    """Peak error after ``event_s`` and when it settles within ``tolerance_m`` for the
    rest of the window; None if the record has no sample in the window."""
    inside = (t_s >= event_s) & (t_s <= event_s + window_s)
    if not np.any(inside):
        return None
    times = t_s[inside]
    errors = error_m[inside]
    outside = np.flatnonzero(errors > tolerance_m)
    if outside.size == 0:
        settled: float | None = 0.0
    elif outside[-1] + 1 < errors.size:
        settled = float(times[outside[-1] + 1] - event_s)
    else:
        settled = None
    return Recovery(float(event_s), float(np.max(errors)), settled)


def spray_quality(
    t_s: np.ndarray,
    position_enu_m: np.ndarray,
    position_ref_enu_m: np.ndarray,
    velocity_enu_mps: np.ndarray,
    velocity_ref_enu_mps: np.ndarray,
    pump_on: np.ndarray,
    *,
    events_s: Sequence[float] = (),
    tilt_rad: np.ndarray | None = None,
    thrust: np.ndarray | None = None,
    saturated: np.ndarray | None = None,
    xte_limit_m: float = XTE_LIMIT_M,
    event_window_s: float = EVENT_WINDOW_S,
    recovery_tolerance_m: float = RECOVERY_TOLERANCE_M,
) -> SprayQuality:
    """Every metric of the module docstring over one record (N samples)."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    n = t.size
    if n < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("t_s needs at least 2 strictly increasing samples")
    position = _as_array("position_enu_m", position_enu_m, (3,), n)
    position_ref = _as_array("position_ref_enu_m", position_ref_enu_m, (3,), n)
    velocity = _as_array("velocity_enu_mps", velocity_enu_mps, (3,), n)
    velocity_ref = _as_array("velocity_ref_enu_mps", velocity_ref_enu_mps, (3,), n)
    on = np.asarray(pump_on, dtype=bool).reshape(-1)
    if on.size != n:
        raise ValueError(f"pump_on has {on.size} samples, expected {n}")

    lines = spray_lines(position_ref, on)
    xte_parts: list[np.ndarray] = []
    weight_parts: list[np.ndarray] = []
    height_parts: list[np.ndarray] = []
    speed_parts: list[np.ndarray] = []
    for line in lines:
        rows = slice(line.start, line.stop)
        direction = line.direction
        xte_parts.append(np.abs(_line_xte(position, line)))
        # each sample stands for the path flown up to the next one (the last: none)
        step = np.diff(position[rows, :2], axis=0)
        weight_parts.append(np.concatenate([np.hypot(step[:, 0], step[:, 1]), [0.0]]))
        height_parts.append(np.abs(position[rows, 2] - position_ref[rows, 2]))
        along_ref = velocity_ref[rows, :2] @ direction
        along = velocity[rows, :2] @ direction
        moving = np.abs(along_ref) >= MIN_REFERENCE_SPEED_MPS
        speed_parts.append(np.abs(along[moving] - along_ref[moving]) / np.abs(along_ref[moving]))
    empty = np.zeros(0)
    abs_xte = np.concatenate(xte_parts) if xte_parts else empty
    weights = np.concatenate(weight_parts) if weight_parts else empty
    sprayed = float(np.sum(weights))
    over = float(np.sum(weights[abs_xte > xte_limit_m]) / sprayed) if sprayed > 0 else None

    error = np.linalg.norm(position - position_ref, axis=1)
    recoveries = []
    for event in events_s:
        found = recovery_after(t, error, float(event), event_window_s, recovery_tolerance_m)
        if found is not None:
            recoveries.append(found)

    tilt_rate_rms = None
    if tilt_rad is not None:
        tilt = np.asarray(tilt_rad, dtype=float).reshape(-1)
        tilt_rate_rms = float(np.sqrt(np.mean(np.gradient(tilt, t) ** 2)))
    thrust_std = None if thrust is None else float(np.std(np.asarray(thrust, dtype=float)))
    saturated_time = None
    if saturated is not None:
        flags = np.asarray(saturated, dtype=bool).reshape(-1)
        intervals = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
        saturated_time = float(np.sum(intervals[flags]))
    return SprayQuality(
        lines=len(lines),
        sprayed_length_m=sprayed,
        xte_rms_m=float(np.sqrt(np.mean(abs_xte**2))) if abs_xte.size else None,
        xte_p95_m=_percentile(abs_xte, 95.0),
        xte_fraction_over_limit=over,
        xte_limit_m=xte_limit_m,
        height_error_p95_m=_percentile(np.concatenate(height_parts) if height_parts else empty, 95),
        speed_error_p95_rel=_percentile(np.concatenate(speed_parts) if speed_parts else empty, 95),
        recovery=tuple(recoveries),
        tilt_rate_rms_radps=tilt_rate_rms,
        thrust_std=thrust_std,
        saturated_time_s=saturated_time,
    )


def tilt_from_quaternions(q_body_to_enu: np.ndarray) -> np.ndarray:
    """Tilt angle (rad) of each attitude: between body z and world up."""
    q = np.asarray(q_body_to_enu, dtype=float)
    x, y = q[:, 1], q[:, 2]
    cos_tilt = np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)
    return np.asarray(np.arccos(cos_tilt))


def tilt_from_euler(roll_rad: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
    """Tilt angle (rad) from ZYX roll and pitch: ``cos(tilt) = cos(roll) cos(pitch)``."""
    cos_tilt = np.clip(np.cos(roll_rad) * np.cos(pitch_rad), -1.0, 1.0)
    return np.asarray(np.arccos(cos_tilt))
