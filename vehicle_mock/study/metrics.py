"""Metrics of a run: the paper's IAE per subsystem (section 6.3) and the rest of the report.

IAE (section 6.3): ``IAE(Sigma_i) = integral_0^t |E_i| dtau`` with ``E_i`` the norm of
subsystem ``i``'s error components. We read a subsystem as one double-integrator
channel of eq. 18 (``x`` and ``vx`` for ``Sigma_x``, ``phi`` and ``p_phi`` for roll...),
so ``E_x = sqrt(e_x^2 + e_vx^2)``. The integral is the trapezoid rule over the control
samples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from offboard.frames import GRAVITY_MPS2
from vehicle_mock.study.trace import SUBSYSTEMS, Trace


def integral_abs(t_s: np.ndarray, values: np.ndarray) -> float:
    """Trapezoid-rule integral of ``|values|`` over ``t_s``."""
    magnitude = np.abs(np.asarray(values, dtype=float))
    if len(t_s) < 2:
        return 0.0
    return float(np.sum(0.5 * (magnitude[1:] + magnitude[:-1]) * np.diff(t_s)))


def iae(t_s: np.ndarray, *error_components: np.ndarray) -> float:
    """IAE of the Euclidean norm of the given error components (each shape (N,))."""
    stacked = np.stack([np.asarray(c, dtype=float) for c in error_components])
    return integral_abs(t_s, np.sqrt(np.sum(stacked**2, axis=0)))


def iae_per_subsystem(trace: Trace) -> dict[str, float]:
    error = trace.error
    return {
        name: iae(trace.t_s, error[:, 2 * i], error[:, 2 * i + 1])
        for i, name in enumerate(SUBSYSTEMS)
    }


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def rms_per_axis(values: np.ndarray) -> list[float]:
    """RMS of each column (one per axis of a (N, k) series)."""
    return [float(v) for v in np.sqrt(np.mean(np.square(values), axis=0))]


def position_error_m(trace: Trace) -> np.ndarray:
    error: np.ndarray = np.linalg.norm(trace.position_enu_m - trace.position_ref_enu_m, axis=1)
    return error


def peak_errors_after_events(
    trace: Trace, event_times_s: list[float], window_s: float
) -> list[dict[str, float]]:
    """Largest position-error norm in ``[t_event, t_event + window)`` for each event, and
    the excess over the error just before the event (how much the event itself costs)."""
    error = position_error_m(trace)
    results = []
    for t_event in event_times_s:
        inside = (trace.t_s >= t_event) & (trace.t_s < t_event + window_s)
        before = (trace.t_s >= t_event - 0.5) & (trace.t_s < t_event)
        if not inside.any():
            continue
        peak = float(error[inside].max())
        baseline = float(error[before].mean()) if before.any() else float("nan")
        results.append(
            {
                "t_s": float(t_event),
                "window_s": float(window_s),
                "peak_position_error_m": peak,
                "error_before_m": baseline,
                "peak_excess_m": peak - baseline if math.isfinite(baseline) else peak,
                "t_peak_s": float(trace.t_s[inside][np.argmax(error[inside])]),
            }
        )
    return results


def control_effort(trace: Trace) -> dict[str, float | list[float]]:
    """Effort beyond holding the weight: thrust minus ``M g`` and body torques."""
    t = trace.t_s
    duration = max(float(t[-1] - t[0]), 1e-9) if len(t) > 1 else 1e-9
    thrust_excess = trace.thrust_cmd_n - trace.total_mass_true_kg * GRAVITY_MPS2
    torque_norm = np.linalg.norm(trace.torque_cmd_body_nm, axis=1)
    force = trace.force_cmd_world_n.copy()
    force[:, 2] -= trace.total_mass_true_kg * GRAVITY_MPS2
    return {
        "thrust_excess_iae_ns": integral_abs(t, thrust_excess),
        "thrust_excess_rms_n": rms(thrust_excess),
        "force_excess_iae_ns": integral_abs(t, np.linalg.norm(force, axis=1)),
        "torque_iae_nms": integral_abs(t, torque_norm),
        "torque_rms_nm": rms_per_axis(trace.torque_cmd_body_nm),
        "thrust_max_n": float(np.max(trace.thrust_cmd_n)),
        "saturated_fraction": float(np.mean(trace.saturated)),
        "mean_rotor_speed_radps": float(np.mean(trace.rotor_speed_cmd_radps)),
        "duration_s": duration,
    }


def estimation_errors(trace: Trace) -> dict[str, dict[str, float | list[float]]]:
    """For every estimate that has a truth of the same name: RMS error, RMS of the truth,
    and the fraction of the truth's variance the estimate explains (1 = perfect, 0 = no
    better than zero, negative = worse than reporting zero)."""
    results: dict[str, dict[str, float | list[float]]] = {}
    for name, estimate in trace.estimates.items():
        truth = trace.truth.get(name)
        if truth is None or truth.shape != estimate.shape:
            continue
        axes = tuple(range(1, estimate.ndim))
        valid = np.all(np.isfinite(estimate), axis=axes) & np.all(np.isfinite(truth), axis=axes)
        if not valid.any():
            continue
        error = estimate[valid] - truth[valid]
        rms_error = rms(error)
        rms_truth = rms(truth[valid])
        explained = 1.0 - rms_error**2 / rms_truth**2 if rms_truth > 1e-12 else float("nan")
        results[name] = {
            "rms_error": rms_error,
            "rms_truth": rms_truth,
            "explained_fraction": explained,
            "rms_error_per_axis": rms_per_axis(error),
        }
    # the mass estimate the controller flew with, against the plant's truth
    mass_error = trace.total_mass_est_kg - trace.total_mass_true_kg
    results["total_mass_kg"] = {
        "rms_error": rms(mass_error),
        "max_abs_error": float(np.max(np.abs(mass_error))),
        "rms_truth": rms(trace.total_mass_true_kg),
    }
    return results


def summarise(
    trace: Trace, mass_event_times_s: list[float], event_window_s: float
) -> dict[str, Any]:
    position_error = position_error_m(trace)
    axis_error = trace.position_enu_m - trace.position_ref_enu_m
    return {
        "iae": iae_per_subsystem(trace),
        "rms_position_error_m": rms(position_error),
        "rms_position_error_per_axis_m": rms_per_axis(axis_error),
        "max_position_error_m": float(np.max(position_error)),
        "final_position_error_m": float(position_error[-1]),
        "peak_error_after_mass_change": peak_errors_after_events(
            trace, mass_event_times_s, event_window_s
        ),
        "control_effort": control_effort(trace),
        "estimation": estimation_errors(trace),
        "spray_quality": spray_quality_of(trace, mass_event_times_s, event_window_s),
    }


def spray_quality_of(
    trace: Trace, event_times_s: list[float], event_window_s: float
) -> dict[str, object] | None:
    """offboard.missions.spray_quality over the run (None if the pump never ran);
    effort from the attitude command each controller's inner loop tracked."""
    from offboard.missions.spray_quality import spray_quality, tilt_from_euler

    if not np.any(trace.pump_on):
        return None
    quality = spray_quality(
        trace.t_s, trace.position_enu_m, trace.position_ref_enu_m, trace.xi[:, 1:6:2],
        trace.xi_ref[:, 1:6:2], trace.pump_on, events_s=event_times_s,
        tilt_rad=tilt_from_euler(trace.xi_ref[:, 6], trace.xi_ref[:, 8]),
        thrust=trace.thrust_cmd_n, saturated=trace.saturated, event_window_s=event_window_s,
    )  # fmt: skip
    return quality.as_dict()
