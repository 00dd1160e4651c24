"""JSON reports: one per run, one comparison per scenario.

Run report (``schema = "sprayer-study-run/1"``): scenario, controller, timing and the
metrics of :func:`study.metrics.summarise`. Comparison (``"sprayer-study-comparison/1"``):
IAE per controller and subsystem, the reductions of every controller against the
tuned PID and the PX4 cascade (positive = lower IAE than the baseline), and the ratio
to the reference controller (1 = as good as the truth-fed floor).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vehicle_mock.study.trace import SUBSYSTEMS

if TYPE_CHECKING:
    from vehicle_mock.study.runner import StudyResult
    from vehicle_mock.study.scenario import Scenario

RUN_SCHEMA = "sprayer-study-run/1"
COMPARISON_SCHEMA = "sprayer-study-comparison/1"


def json_safe(value: Any) -> Any:
    """Plain JSON types; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def run_report(result: StudyResult, scenario: Scenario) -> dict[str, Any]:
    report: dict[str, Any] = json_safe(
        {
            "schema": RUN_SCHEMA,
            "scenario": result.scenario,
            "description": scenario.description,
            "controller": result.controller,
            "control_hz": scenario.control_hz,
            "physics_hz": scenario.physics_hz,
            "seed": scenario.seed,
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "diverged": result.diverged,
            "metrics": result.metrics,
            "scenario_metadata": scenario.metadata,
        }
    )
    return report


def reduction_pct(value: float, baseline: float) -> float:
    """How much lower ``value`` is than ``baseline``, in percent of the baseline."""
    if not (math.isfinite(value) and math.isfinite(baseline)) or baseline <= 0:
        return float("nan")
    return 100.0 * (baseline - value) / baseline


def comparison(scenario_name: str, results: Mapping[str, StudyResult]) -> dict[str, Any]:
    """Comparison across controllers (``results``: controller name -> StudyResult)."""
    iae = {name: dict(r.metrics["iae"]) for name, r in results.items()}
    out: dict[str, Any] = {
        "schema": COMPARISON_SCHEMA,
        "scenario": scenario_name,
        "iae": iae,
        "rms_position_error_m": {n: r.metrics["rms_position_error_m"] for n, r in results.items()},
        "diverged": {n: r.diverged for n, r in results.items()},
        "realtime_factor": {n: r.realtime_factor for n, r in results.items()},
    }
    for baseline in ("pid", "px4_cascade"):
        if baseline not in iae:
            continue
        table = {
            name: {s: reduction_pct(iae[name][s], iae[baseline][s]) for s in SUBSYSTEMS}
            for name in iae
            if name != baseline
        }
        out[f"iae_reduction_pct_vs_{baseline}_all"] = table
        if "aipi_smc" in table:
            out[f"iae_reduction_pct_vs_{baseline}"] = table["aipi_smc"]
    if "reference" in iae:
        out["iae_ratio_to_reference"] = {
            name: {
                s: (iae[name][s] / iae["reference"][s] if iae["reference"][s] > 0 else float("nan"))
                for s in SUBSYSTEMS
            }
            for name in iae
        }
    safe: dict[str, Any] = json_safe(out)
    return safe


def write_json(data: Mapping[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")
    return path
