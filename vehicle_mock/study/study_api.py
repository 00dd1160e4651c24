"""Run several controllers on one scenario and write reports and plots."""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from vehicle_mock.study import plots
from vehicle_mock.study.registry import make_factory
from vehicle_mock.study.report import comparison, run_report, write_json
from vehicle_mock.study.runner import StudyResult, run_study
from vehicle_mock.study.scenario import Scenario


@dataclass
class ScenarioComparison:
    scenario: Scenario
    results: dict[str, StudyResult]
    comparison: dict[str, Any]


def make_progress(console: Console | None = None) -> Progress:
    return Progress(
        TextColumn("{task.description:<28}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f} %"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    )


def compare(
    scenario: Scenario,
    controllers: list[str],
    *,
    out_dir: Path | None = None,
    duration_s: float | None = None,
    progress: bool | Progress = True,
    make_plots: bool = True,
    console: Console | None = None,
) -> ScenarioComparison:
    """Run ``controllers`` on ``scenario``; with ``out_dir``, write per-run JSON
    (``<out>/<scenario>/<controller>/report.json``) and plots, plus the comparison
    JSON and figures in ``<out>/<scenario>/``."""
    if duration_s is not None:
        scenario = scenario.with_duration(duration_s)
    context: AbstractContextManager[object]
    if isinstance(progress, Progress):
        bar = progress
        context = nullcontext()
    elif progress:
        bar = make_progress(console)
        context = bar
    else:
        bar, context = None, nullcontext()
    results: dict[str, StudyResult] = {}
    with context:
        for name in controllers:
            results[name] = run_study(scenario, make_factory(name), progress=bar)
    table = comparison(scenario.name, results)
    if out_dir is not None:
        base = Path(out_dir) / scenario.name
        for name, result in results.items():
            run_dir = base / name
            write_json(run_report(result, scenario), run_dir / "report.json")
            if make_plots:
                plots.plot_run(result.trace, f"{scenario.name} / {name}", run_dir)
        write_json(table, base / "comparison.json")
        if make_plots:
            plots.plot_iae_comparison(table["iae"], scenario.name, base / "iae_comparison.png")
            plots.plot_tracking_comparison(
                {n: r.trace for n, r in results.items()}, scenario.name, base / "tracking_all.png"
            )
    return ScenarioComparison(scenario, results, table)


def compare_setpoint(
    scenario: Scenario,
    controllers: list[str],
    *,
    out_dir: Path | None = None,
    duration_s: float | None = None,
) -> dict[str, Any]:
    """Fly ``controllers`` on the setpoint path (:mod:`.setpoint_loop`); with ``out_dir``
    write ``<out>/<scenario>/setpoint/comparison.json``. Returns, per controller, its
    metrics (position IAE, RMS, spray quality), wall and simulated time."""
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    table: dict[str, Any] = {
        "schema": "sprayer-study-setpoint/1",
        "scenario": scenario.name,
        "runs": {},
    }
    for name in controllers:
        result = simulate_setpoint(scenario, name, duration_s=duration_s)
        table["runs"][name] = {
            **result.metrics,
            "wall_time_s": result.wall_time_s,
            "sim_time_s": result.sim_time_s,
        }
    if out_dir is not None:
        write_json(table, Path(out_dir) / scenario.name / "setpoint" / "comparison.json")
    return table
