"""The paper's experiment and the spray study: AIPI-SMC against the tuned baselines.

    python benchmarks/paper_study.py --json OUT.json [--out DIR] [--no-plots]
        [--paper-duration 30] [--spray-duration S]

Runs the ``paper`` and ``spray`` scenarios with aipi_smc, pid, px4_cascade and
reference (the study's tuned gains, configs/gains/<vehicle>/<controller>-study.toml,
see benchmarks/tune_controllers.py), prints the IAE table and the targets, and writes
``{"paper": {"iae": {...}, "iae_reduction_pct_vs_pid": {...}, ...}, "spray": {...}}``.
The figures are what they are: nothing here adjusts a controller.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rich.console import Console  # noqa: E402

from offboard.configuration import ConfigError  # noqa: E402
from vehicle_mock.study.cli import _table  # noqa: E402
from vehicle_mock.study.gain_files import GAINS_DIR, study_gains_path  # noqa: E402
from vehicle_mock.study.registry import CONTROLLERS  # noqa: E402
from vehicle_mock.study.report import json_safe  # noqa: E402
from vehicle_mock.study.scenario_catalogue import paper_scenario, spray_scenario  # noqa: E402
from vehicle_mock.study.study_api import compare, make_progress  # noqa: E402

PAPER_TARGETS = {"x": 41.4, "y": 53.8}  # % IAE reduction vs tuned PID (paper section 6.3)
ROTATIONAL_TOLERANCE = 1.10  # roll/pitch/yaw IAE at most 10 % above PID's
SPRAY_REDUCTION = 40.0  # % lower IAE in x and y than PID and than the PX4 cascade
SPRAY_REFERENCE_RATIO = 2.0  # within 2x of the truth-fed reference controller


def _ok(flag: bool) -> str:
    return "PASS" if flag else "MISS"


def paper_targets(table: dict) -> dict:
    iae = table["iae"]
    reduction = table.get("iae_reduction_pct_vs_pid", {})
    out = {}
    for axis, target in PAPER_TARGETS.items():
        value = reduction.get(axis)
        out[f"{axis}_reduction_vs_pid_ge_{target}"] = {
            "value_pct": value, "target_pct": target,
            "met": value is not None and value >= target,
        }  # fmt: skip
    for axis in ("roll", "pitch", "yaw"):
        ratio = iae["aipi_smc"][axis] / iae["pid"][axis] if iae["pid"][axis] > 0 else None
        out[f"{axis}_iae_within_10pct_of_pid"] = {
            "ratio": ratio, "limit": ROTATIONAL_TOLERANCE,
            "met": ratio is not None and ratio <= ROTATIONAL_TOLERANCE,
        }  # fmt: skip
    return out


def spray_targets(table: dict) -> dict:
    out = {}
    for baseline in ("pid", "px4_cascade"):
        reduction = table.get(f"iae_reduction_pct_vs_{baseline}", {})
        for axis in ("x", "y"):
            value = reduction.get(axis)
            out[f"{axis}_reduction_vs_{baseline}_ge_{SPRAY_REDUCTION}"] = {
                "value_pct": value, "target_pct": SPRAY_REDUCTION,
                "met": value is not None and value >= SPRAY_REDUCTION,
            }  # fmt: skip
    ratios = table.get("iae_ratio_to_reference", {}).get("aipi_smc", {})
    for axis in ("x", "y"):
        value = ratios.get(axis)
        out[f"{axis}_within_{SPRAY_REFERENCE_RATIO}x_of_reference"] = {
            "ratio": value, "limit": SPRAY_REFERENCE_RATIO,
            "met": value is not None and value <= SPRAY_REFERENCE_RATIO,
        }  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--out", type=Path, default=None, help="reports and plots directory")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--paper-duration", type=float, default=None)
    parser.add_argument("--spray-duration", type=float, default=None)
    parser.add_argument("--scenarios", nargs="+", default=["paper", "spray"])
    args = parser.parse_args(argv)
    console = Console(width=130)
    builders = {"paper": paper_scenario, "spray": spray_scenario}
    durations = {"paper": args.paper_duration, "spray": args.spray_duration}
    checks = {"paper": paper_targets, "spray": spray_targets}
    output: dict = {}
    start = time.perf_counter()
    try:
        with make_progress(console) as bar:
            results = {
                name: compare(
                    builders[name](), list(CONTROLLERS), out_dir=args.out,
                    duration_s=durations[name], progress=bar, make_plots=not args.no_plots,
                )
                for name in args.scenarios
            }  # fmt: skip
    except ConfigError as exc:
        console.print(f"[red]{exc}[/red]")
        return 2
    for name, result in results.items():
        table = result.comparison
        targets = checks[name](table)
        section = {key: value for key, value in table.items() if key != "schema"}
        section["targets"] = targets
        section["duration_s"] = result.scenario.duration_s
        section["tuned_gain_files"] = {
            c: str(study_gains_path(c, result.scenario.vehicle.name))
            for c in CONTROLLERS
            if study_gains_path(c, result.scenario.vehicle.name).is_file()
        }
        output[name] = section
        console.print(_table(table))
        for key, value in targets.items():
            shown = value.get("value_pct", value.get("ratio"))
            shown = "n/a" if shown is None else f"{shown:.2f}"
            console.print(f"  {_ok(value['met'])}  {name}: {key} = {shown}")
    output["wall_time_s"] = time.perf_counter() - start
    output["machine"] = {"python": platform.python_version(), "platform": platform.platform()}
    output["tuned_dir"] = str(GAINS_DIR)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(json_safe(output), indent=2) + "\n")
        console.print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
