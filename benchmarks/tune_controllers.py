"""Tune every controller on the nominal scenarios; write the study's gain files
configs/gains/<vehicle>/<controller>-study.toml.

    python benchmarks/tune_controllers.py [--controllers pid px4_cascade aipi_smc reference]
        [--vehicles paper-table1 sprayer-30kg] [--max-evaluations 80] [--seed 0]
        [--out-dir configs/gains] [--json OUT.json]

The procedure (vehicle_mock/study/tuning.py, docs/study.md): log-scale multipliers on groups of
each controller's default gains, deterministic seeded coordinate search, cost = sum
of the paper's IAE over the six subsystems on ``nominal_paper`` (Table-1 vehicle) or
``nominal_spray`` (sprayer) — scenarios that share no trajectory, disturbance
schedule or seed with the evaluation scenarios ``paper`` and ``spray``. The same
budget and rules apply to every controller.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.configuration import ConfigError  # noqa: E402
from vehicle_mock.study import tomlio  # noqa: E402
from vehicle_mock.study.gain_files import GAINS_DIR, study_gains_path  # noqa: E402
from vehicle_mock.study.registry import CONTROLLERS  # noqa: E402
from vehicle_mock.study.report import json_safe  # noqa: E402
from vehicle_mock.study.scenario_catalogue import nominal_scenarios  # noqa: E402
from vehicle_mock.study.tuning import tune  # noqa: E402

VEHICLES = ("paper-table1", "sprayer-30kg")


def write_tuned(result, vehicle: str, out_dir: Path, args) -> Path:
    path = study_gains_path(result.controller, vehicle, out_dir)
    header = (
        f"Tuned {result.controller} gains for {vehicle}, by benchmarks/tune_controllers.py\n"
        f"on {datetime.date.today().isoformat()}: coordinate search on scenario "
        f"{result.scenario!r} (not an evaluation scenario),\n"
        f"seed {args.seed}, {result.evaluations} evaluations, cost (sum of IAE) "
        f"{result.default_cost:.4g} (defaults) -> {result.cost:.4g}.\n"
        "Regenerate with that script; do not edit by hand. Procedure: docs/study.md."
    )
    data = {
        "gains": result.gains.model_dump(mode="json", exclude_none=True),
        "tuning": {
            "scenario": result.scenario,
            "seed": args.seed,
            "evaluations": result.evaluations,
            "cost": result.cost,
            "default_cost": result.default_cost,
            "multipliers": result.multipliers,
        },
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomlio.dumps(data, header=header))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    parser.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    parser.add_argument("--max-evaluations", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", type=Path, default=GAINS_DIR)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    summary: dict = {}
    try:
        for vehicle in args.vehicles:
            scenarios = nominal_scenarios(vehicle)
            for controller in args.controllers:
                start = time.perf_counter()

                def show(entry, controller=controller):
                    shown = " ".join(f"{k}={v:.3g}" for k, v in entry["multipliers"].items())
                    print(f"  {controller:12s} cost {entry['cost']:10.4g}  {shown}", flush=True)

                names = ", ".join(s.name for s in scenarios)
                print(f"{vehicle} / {controller}: tuning on {names}", flush=True)
                result = tune(
                    controller, scenarios, max_evaluations=args.max_evaluations,
                    seed=args.seed, on_evaluation=show,
                )  # fmt: skip
                path = write_tuned(result, vehicle, args.out_dir, args)
                elapsed = time.perf_counter() - start
                print(
                    f"{vehicle} / {controller}: cost {result.default_cost:.4g} -> "
                    f"{result.cost:.4g} in {result.evaluations} runs ({elapsed:.0f} s) -> {path}",
                    flush=True,
                )
                summary.setdefault(vehicle, {})[controller] = {
                    "default_cost": result.default_cost,
                    "tuned_cost": result.cost,
                    "multipliers": result.multipliers,
                    "evaluations": result.evaluations,
                    "wall_time_s": elapsed,
                    "file": str(path),
                }
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.json is not None:
        args.json.write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
