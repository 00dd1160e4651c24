"""Metrics, reports, plots and small pieces of the study (no closed loop here)."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from vehicle_mock.study import tomlio
from vehicle_mock.study.controllers import AttitudeCommandShaper, wrap_near
from vehicle_mock.study.metrics import iae, integral_abs, peak_errors_after_events, summarise
from vehicle_mock.study.plots import plot_iae_comparison, plot_run
from vehicle_mock.study.report import comparison, json_safe, reduction_pct
from vehicle_mock.study.trace import SUBSYSTEMS, TraceRecorder


def test_integral_abs_of_a_sine_over_a_period_is_four():
    t = np.linspace(0.0, 2 * math.pi, 20001)
    assert integral_abs(t, np.sin(t)) == pytest.approx(4.0, rel=1e-6)


def test_iae_uses_the_norm_of_position_and_rate_error():
    t = np.linspace(0.0, 10.0, 10001)
    # |(sin, cos)| = 1 everywhere: the IAE is the duration, not 2 * (4/pi) * ...
    assert iae(t, np.sin(t), np.cos(t)) == pytest.approx(10.0, rel=1e-9)
    # (3 t, -4 t) has norm 5 t: integral 2.5 T^2
    assert iae(t, 3 * t, -4 * t) == pytest.approx(250.0, rel=1e-6)


def _synthetic_trace(n=2001, duration=4.0):
    recorder = TraceRecorder(n)
    for k, t in enumerate(np.linspace(0.0, duration, n)):
        xi = np.zeros(12)
        xi[0] = 0.1 * math.sin(t)  # x error only, plus a yaw that wraps
        xi[10] = math.pi - 0.01
        xi_ref = np.zeros(12)
        xi_ref[10] = -math.pi + 0.01  # 0.02 rad away across the wrap, not 2 pi
        recorder.record(
            t_s=t, xi=xi, xi_ref=xi_ref, accel_ref_enu_mps2=np.zeros(3),
            force_cmd_world_n=np.array([0.0, 0.0, 98.0665]), thrust_cmd_n=98.0665 + k % 2,
            torque_cmd_body_nm=np.array([0.1, 0.0, 0.0]), rotor_speed_cmd_radps=np.full(4, 400.0),
            saturated=0.0, total_mass_true_kg=10.0, total_mass_est_kg=10.1,
            liquid_mass_true_kg=2.0, liquid_mass_est_kg=2.1, mass_rate_true_kgps=0.0,
            mass_rate_est_kgps=0.0, pump_on=float(t > 2.0), pump_flow_lpm=0.0,
        )  # fmt: skip
        recorder.record("truth", disturbance_force_world_n=np.array([1.0, 0.0, 0.0]))
        recorder.record("estimates", disturbance_force_world_n=np.array([0.9, 0.0, 0.0]))
        recorder.record("diagnostics", R_hat=np.array([0.01 * k]))
        recorder.next_row()
    return recorder.finish()


def test_summary_of_a_synthetic_trace():
    trace = _synthetic_trace()
    metrics = summarise(trace, [2.0], 1.0)
    t = trace.t_s
    assert metrics["iae"]["x"] == pytest.approx(integral_abs(t, 0.1 * np.sin(t)), rel=1e-9)
    assert metrics["iae"]["yaw"] == pytest.approx(0.02 * 4.0, rel=1e-6)
    assert metrics["iae"]["y"] == 0.0 and metrics["iae"]["roll"] == 0.0
    estimation = metrics["estimation"]["disturbance_force_world_n"]
    assert estimation["rms_error_per_axis"][0] == pytest.approx(0.1)
    # 1 - sum(error^2) / sum(truth^2) = 1 - 0.1^2 / 1^2
    assert estimation["explained_fraction"] == pytest.approx(0.99, rel=1e-9)
    assert metrics["estimation"]["total_mass_kg"]["max_abs_error"] == pytest.approx(0.1)
    (peak,) = metrics["peak_error_after_mass_change"]
    window = (t >= 2.0) & (t < 3.0)
    assert peak["peak_position_error_m"] == pytest.approx(np.max(np.abs(0.1 * np.sin(t[window]))))
    assert metrics["control_effort"]["thrust_excess_iae_ns"] == pytest.approx(0.5 * 4.0, rel=1e-3)


def test_peak_error_ignores_events_outside_the_run():
    trace = _synthetic_trace()
    assert peak_errors_after_events(trace, [100.0], 1.0) == []


class _FakeResult:
    def __init__(self, values, diverged=None):
        self.metrics = {"iae": dict(zip(SUBSYSTEMS, values, strict=True)),
                        "rms_position_error_m": 0.1}  # fmt: skip
        self.diverged = diverged
        self.realtime_factor = 20.0


def test_comparison_schema_and_reductions():
    results = {
        "aipi_smc": _FakeResult([1, 2, 3, 4, 5, 6]),
        "pid": _FakeResult([2, 4, 3, 4, 5, 3]),
        "px4_cascade": _FakeResult([4, 4, 4, 4, 4, 4]),
        "reference": _FakeResult([0.5, 1, 1, 1, 1, 1]),
    }
    table = comparison("paper", results)
    assert table["schema"] == "sprayer-study-comparison/1"
    assert table["iae_reduction_pct_vs_pid"]["x"] == pytest.approx(50.0)
    assert table["iae_reduction_pct_vs_pid"]["yaw"] == pytest.approx(-100.0)
    assert table["iae_reduction_pct_vs_px4_cascade"]["x"] == pytest.approx(75.0)
    assert table["iae_ratio_to_reference"]["aipi_smc"]["y"] == pytest.approx(2.0)
    assert set(table["iae"]) == set(results)
    json.dumps(table, allow_nan=False)
    assert math.isnan(reduction_pct(1.0, 0.0))
    assert json_safe({"a": float("nan"), "b": np.float64(2.0)}) == {"a": None, "b": 2.0}


@pytest.mark.slow
def test_plots_are_written(tmp_path):
    trace = _synthetic_trace(n=401)
    paths = plot_run(trace, "synthetic", tmp_path)
    names = {p.name for p in paths}
    assert {"tracking.png", "attitude.png", "path_3d.png", "controls.png", "mass.png",
            "estimates.png", "adaptive.png"} <= names  # fmt: skip
    values = {"a": dict.fromkeys(SUBSYSTEMS, 1.0), "b": dict.fromkeys(SUBSYSTEMS, 2.0)}
    bar = plot_iae_comparison(values, "x", tmp_path / "bar.png")
    for path in [*paths, bar]:
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 5000  # a real figure, not an empty canvas


def test_attitude_shaper_is_the_critically_damped_step_response():
    w = 20.0
    shaper = AttitudeCommandShaper(1, w)
    shaper.reset(np.array([0.0]))
    dt = 0.005
    for k in range(1, 41):
        shaper.update(dt, np.array([0.3]))
        t = k * dt
        expected = 0.3 * (1 - (1 + w * t) * math.exp(-w * t))
        assert shaper.angle[0] == pytest.approx(expected, abs=1e-12)
        assert shaper.rate[0] == pytest.approx(0.3 * w * w * t * math.exp(-w * t), abs=1e-12)


def test_wrap_near():
    assert wrap_near(-math.pi + 0.1, math.pi - 0.1) == pytest.approx(math.pi + 0.1)
    assert wrap_near(0.2, 0.0) == pytest.approx(0.2)


def test_toml_writer_round_trips_a_gain_model():
    from offboard.configuration import validate_config
    from offboard.control.aipi_smc import AipiSmcGains

    gains = AipiSmcGains().model_copy(update={"pi_theta_initial": (0.5,) * 6})
    text = tomlio.dumps({"gains": gains.model_dump(mode="json", exclude_none=True)}, "header")
    loaded = validate_config(AipiSmcGains, tomllib.loads(text)["gains"], "test")
    assert loaded == gains


def test_toml_writer_quotes_keys_toml_cannot_hold_bare():
    import tomllib

    data = {"a b": 1, "t": {"x=y z": 2.0, "ok": "s", "sub": {"q.r": [1, 2]}}}
    assert tomllib.loads(tomlio.dumps(data)) == data


def test_the_run_report_carries_the_spray_quality():
    """A run along x at 2 m/s, 0.1 m to the left of its line, pump on: XTE 0.1 m."""
    n = 1001
    recorder = TraceRecorder(n)
    for t in np.linspace(0.0, 5.0, n):
        xi_ref = np.zeros(12)
        xi_ref[0], xi_ref[1], xi_ref[4] = 2.0 * t, 2.0, 3.0
        xi = xi_ref.copy()
        xi[2] = 0.1
        recorder.record(
            t_s=t, xi=xi, xi_ref=xi_ref, accel_ref_enu_mps2=np.zeros(3),
            force_cmd_world_n=np.zeros(3), thrust_cmd_n=300.0, torque_cmd_body_nm=np.zeros(3),
            rotor_speed_cmd_radps=np.full(4, 400.0), saturated=0.0, total_mass_true_kg=30.0,
            total_mass_est_kg=30.0, liquid_mass_true_kg=10.0, liquid_mass_est_kg=10.0,
            mass_rate_true_kgps=0.0, mass_rate_est_kgps=0.0, pump_on=1.0, pump_flow_lpm=8.0,
        )  # fmt: skip
        recorder.next_row()
    quality = summarise(recorder.finish(), [], 2.0)["spray_quality"]
    assert quality["lines"] == 1
    assert quality["xte_rms_m"] == pytest.approx(0.1)
    assert quality["speed_error_p95_rel"] == pytest.approx(0.0, abs=1e-12)
    assert quality["thrust_std"] == pytest.approx(0.0)
