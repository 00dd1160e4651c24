"""Tune every controller on the field's setpoint path with one budget, one seeded search
and the spray metrics as the cost; write configs/gains/sprayer-30kg/<controller>.toml,
the gain files the sprayer's profiles fly.

    python benchmarks/tune_campaign.py [--budget 24] [--controllers pid aipi_smc ...]
        [--seed 0] [--out configs/gains/sprayer-30kg] [--quick] [--workers N] [--profile P]

The protocol (vehicle_mock/study/fair_tuning.py, docs/study.md "The fair protocol"):
multiplicative factors in log space on each controller's hand defaults
(configs/gains/sprayer-30kg/<controller>-default.toml; PX4's for the cascade), the same
Latin-hypercube + compass search with the same number of evaluations for all, cost =
sum over the tuning missions (tune_spray, tune_spray_low_fill, tune_spray_windy; none
shares geometry, wind or seed with the evaluation) of XTE p95, height p95, recovery
and divergence/saturation terms. Evaluations run in a process pool; each is
deterministic for its mission's seed, so the result does not depend on the pool.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vehicle_mock.study import fair_tuning as ft  # noqa: E402
from vehicle_mock.study.report import json_safe  # noqa: E402
from vehicle_mock.study.study_api import make_progress  # noqa: E402


class PoolEvaluator:
    """Batches of candidates -> summed mission costs, one pool task per (candidate,
    mission); keeps every mission's run for the report."""

    def __init__(
        self,
        controller: str,
        space: ft.SearchSpace,
        missions: list[str],
        quick: bool,
        profile: str | None,
        executor: Executor | None,
        progress: Any,
        task: Any,
    ) -> None:
        self.controller, self.space, self.missions = controller, space, missions
        self.quick, self.profile = quick, profile
        self.executor: Executor | None = executor
        self.progress, self.task = progress, task
        self.runs: list[dict[str, ft.MissionRun]] = []

    def __call__(self, batch: list[np.ndarray]) -> list[float]:
        return self.evaluate([(self.space.factors(x), None) for x in batch])

    def evaluate(
        self, candidates: list[tuple[dict[str, float], dict[str, str] | None]]
    ) -> list[float]:
        """(factors, stages) candidates -> summed mission costs."""
        jobs: list[ft.EvaluationTask] = [
            (self.controller, factors, mission, self.quick, self.profile, stages)
            for factors, stages in candidates
            for mission in self.missions
        ]
        if self.executor is None:
            results = []
            for job in jobs:
                results.append(ft.evaluation_task(job))
                self.progress.advance(self.task, 1.0 / len(self.missions))
        else:
            futures = [self.executor.submit(ft.evaluation_task, job) for job in jobs]
            results = []
            for future in futures:
                results.append(future.result())
                self.progress.advance(self.task, 1.0 / len(self.missions))
        costs = []
        n = len(self.missions)
        for i in range(len(candidates)):
            runs = dict(zip(self.missions, results[i * n : (i + 1) * n], strict=True))
            self.runs.append(runs)
            costs.append(sum(run.cost for run in runs.values()))
        return costs


def choose_stages(
    controller: str, factors: dict[str, float], evaluator: PoolEvaluator, progress: Any
) -> tuple[dict[str, str], dict[str, float]]:
    """The control step's stages for the tuned gains: every combination of
    ``ft.STAGE_CHOICES`` flown on the tuning missions, the cheapest kept (the same
    choices for every offboard controller; none for the cascade)."""
    if controller == ft.CASCADE:
        return {}, {}
    task = progress.add_task(f"{controller} stages", total=len(ft.STAGE_CHOICES))
    evaluator.task = task
    costs = evaluator.evaluate([(factors, dict(stages)) for stages in ft.STAGE_CHOICES])
    evaluator.runs = evaluator.runs[: -len(costs)]  # the search's history stays its own
    best = int(np.argmin(costs))
    table = {
        f"{stages['attitude_lag']}-{stages['shaper']}": cost  # attitude_lag-shaper
        for stages, cost in zip(ft.STAGE_CHOICES, costs, strict=True)
    }
    return dict(ft.STAGE_CHOICES[best]), table


def _runs_table(runs: dict[str, ft.MissionRun]) -> dict[str, Any]:
    return {
        name: {"cost": run.cost, "diverged": run.diverged or "", **run.metrics}
        for name, run in runs.items()
    }


def _merged(path: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """A run of some controllers keeps the others' entries of an earlier run under the
    same protocol (budget, seed, missions, quick); a different protocol replaces it."""
    if not path.is_file():
        return summary
    previous = json.loads(path.read_text())
    same = all(previous.get(k) == summary[k] for k in ("budget", "seed", "quick", "missions"))
    if not same:
        return summary
    controllers = {**previous.get("controllers", {}), **summary["controllers"]}
    return {**summary, "controllers": controllers}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    available = ft.available_controllers()
    parser.add_argument("--budget", type=int, default=ft.DEFAULT_BUDGET)
    parser.add_argument("--controllers", nargs="+", default=list(available), choices=available)
    parser.add_argument("--seed", type=int, default=ft.DEFAULT_SEED)
    parser.add_argument("--out", type=Path, default=ft.TUNED_GAINS_DIR)
    parser.add_argument("--quick", action="store_true", help="shorter tuning missions")
    parser.add_argument("--workers", type=int, default=min(4, os.cpu_count() or 1))
    parser.add_argument("--profile", type=Path, default=None, help="default configs/sim-px4.toml")
    args = parser.parse_args(argv)
    argv_used = sys.argv[1:] if argv is None else argv
    command = "python benchmarks/tune_campaign.py " + shlex.join(argv_used)
    missions = list(ft.TUNING_MISSIONS)
    profile = str(args.profile) if args.profile else None
    spaces = ft.search_spaces()
    summary: dict[str, Any] = {
        "command": command.strip(),
        "budget": args.budget,
        "seed": args.seed,
        "quick": args.quick,
        "missions": missions,
        "cost_weights": ft.WEIGHTS.__dict__,
        "controllers": {},
    }
    executor = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        with make_progress() as progress:
            for controller in args.controllers:
                space = spaces[controller]
                task = progress.add_task(f"{controller} ({space.dims} knobs)", total=args.budget)
                evaluator = PoolEvaluator(
                    controller, space, missions, args.quick, profile, executor, progress, task
                )
                start = time.perf_counter()
                result = ft.search(space, evaluator, budget=args.budget, seed=args.seed)
                elapsed = time.perf_counter() - start
                best = int(np.argmin(result.costs))
                factors = space.factors(result.best_log_factors)
                stages, stage_costs = choose_stages(controller, factors, evaluator, progress)
                gains = space.apply(ft.default_gains(controller), factors)
                info = {
                    "controller": controller,
                    "cost": result.best_cost,
                    "default_cost": result.default_cost,
                    "budget": args.budget,
                    "evaluations": result.evaluations,
                    "seed": args.seed,
                    "quick": args.quick,
                    "missions": missions,
                    "command": command.strip(),
                    "factors": factors,
                    "stages": stages,
                    "stage_costs": stage_costs,
                    "default_runs": _runs_table(evaluator.runs[0]),
                    "tuned_runs": _runs_table(evaluator.runs[best]),
                }
                path = ft.write_tuned(args.out, controller, gains, info)
                summary["controllers"][controller] = {
                    **{
                        k: info[k]
                        for k in ("default_cost", "cost", "evaluations", "factors", "stages")
                    },
                    "command": command.strip(),
                    "default_runs": info["default_runs"],
                    "tuned_runs": info["tuned_runs"],
                    "history": [
                        {"factors": space.factors(x), "cost": c}
                        for x, c in zip(result.candidates, result.costs, strict=True)
                    ],
                    "wall_time_s": elapsed,
                    "file": str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
                }
    finally:
        if executor is not None:
            executor.shutdown()
    args.out.mkdir(parents=True, exist_ok=True)
    summary_path = args.out / "summary.json"
    summary = _merged(summary_path, summary)
    summary_path.write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    print(f"\n{'controller':18s} {'knobs':>5s} {'evals':>5s} {'default':>9s} {'tuned':>9s}  change")
    for name, entry in summary["controllers"].items():
        change = 100.0 * (entry["cost"] / entry["default_cost"] - 1.0)
        print(
            f"{name:18s} {len(entry['factors']):5d} {entry['evaluations']:5d} "
            f"{entry['default_cost']:9.4g} {entry['cost']:9.4g}  {change:+.1f} %"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
