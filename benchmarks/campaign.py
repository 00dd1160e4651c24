"""The robustness campaign: every controller on the campaign field over the grid.

    python benchmarks/campaign.py --json OUT.json [--quick] [--seeds K]
        [--controllers aipi_smc pid pid_dob px4_cascade]
        [--gains-dir configs/gains/sprayer-30kg | --profile-gains]
        [--workers N | --serial | --scheduler tcp://HOST:8786 | --local-cluster N]
        [--table RUNS.csv]

One run = (controller, cell, seed) -> a row of spray metrics, appended to the
results table (default ``OUT-runs.csv`` next to the JSON) as it finishes; a rerun
skips the rows already there. Writes the report JSON, the worst-case XTE heat map
(``OUT-xte.png``) and prints the table. The grid, the mission, the metrics and how to
read the figure: docs/campaign.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vehicle_mock.study.campaign.execute import execute, pending  # noqa: E402
from vehicle_mock.study.campaign.grid import (  # noqa: E402
    FULL_SEEDS,
    QUICK_SEEDS,
    full_grid,
    quick_grid,
    runs,
)
from vehicle_mock.study.campaign.report import format_table, summarise, write_figure  # noqa: E402
from vehicle_mock.study.campaign.run import (  # noqa: E402
    ALL_CONTROLLERS,
    CONTROLLERS,
    DEFAULT_GAINS_DIR,
    DEFAULT_PROFILE,
    RunConfig,
    controller_available,
)
from vehicle_mock.study.campaign.table import ResultsTable  # noqa: E402


def _shown(path: Path) -> str:
    """A path as the report names it: relative to the repository when inside it."""
    resolved = Path(path).resolve()
    return str(resolved.relative_to(ROOT) if resolved.is_relative_to(ROOT) else path)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="report JSON to write")
    parser.add_argument("--quick", action="store_true", help="the reduced grid (< 10 min)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per cell")
    parser.add_argument(
        "--controllers",
        nargs="+",
        default=list(CONTROLLERS),
        choices=ALL_CONTROLLERS,
        help="default: the four; aipi_smc_observer / _nn / _switching give the ablation",
    )
    parser.add_argument("--profile", type=Path, default=DEFAULT_PROFILE)
    parser.add_argument(
        "--gains-dir",
        type=Path,
        default=DEFAULT_GAINS_DIR,
        help="the <controller>.toml gain files to fly (default: the sprayer's tuned gains)",
    )
    parser.add_argument(
        "--profile-gains",
        action="store_true",
        help="fly the profile's gain files instead (the cascade on PX4's defaults)",
    )
    parser.add_argument("--table", type=Path, default=None, help="results CSV (resumable)")
    parser.add_argument("--workers", type=int, default=None, help="local processes (cores)")
    parser.add_argument("--serial", action="store_true", help="run in this process")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address")
    parser.add_argument(
        "--local-cluster",
        type=int,
        default=None,
        metavar="N",
        help="start a Dask LocalCluster of N single-threaded worker processes here and "
        "run on it (the distributed path on one machine)",
    )
    parser.add_argument("--duration", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument(
        "--calibrated",
        action="store_true",
        help="fly the mock calibrated to the firmware (docs/firmware.md, 'Calibration')",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.local_cluster is not None:
        if args.scheduler is not None:
            raise SystemExit("--local-cluster starts its own scheduler: not with --scheduler")
        import distributed

        with distributed.LocalCluster(
            n_workers=args.local_cluster,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        ) as cluster:
            args.scheduler = str(cluster.scheduler_address)
            return _campaign(args)
    return _campaign(args)


def _campaign(args: argparse.Namespace) -> int:
    gains_dir = None if args.profile_gains else args.gains_dir
    config = RunConfig(
        profile=args.profile,
        gains_dir=gains_dir,
        duration_s=args.duration,
        calibrated=args.calibrated,
    )
    controllers = []
    for name in args.controllers:
        why = controller_available(name, config)
        if why is None:
            controllers.append(name)
        else:
            print(f"note: {name} skipped (not available on this tree: {why})")
    cells = quick_grid() if args.quick else full_grid()
    seeds = args.seeds or (QUICK_SEEDS if args.quick else FULL_SEEDS)
    specs = list(runs(controllers, cells, seeds))
    table_path = args.table or args.json.with_name(args.json.stem + "-runs.csv")
    table = ResultsTable(table_path)
    todo = len(pending(specs, config, table))
    executor = "dask" if args.scheduler else "serial" if args.serial else "process"
    workers = args.workers or os.cpu_count() or 1
    print(
        f"campaign: {len(cells)} cells x {seeds} seeds x {len(controllers)} controllers = "
        f"{len(specs)} runs, {len(specs) - todo} already in {table_path}; "
        f"executor {executor}" + (f" ({workers} workers)" if executor == "process" else "")
    )

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    start = time.perf_counter()
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    ) as progress:
        task = progress.add_task("runs", total=todo)
        execute(
            specs,
            config,
            table,
            executor=executor,
            workers=workers,
            scheduler=args.scheduler,
            on_row=lambda row: progress.advance(task),
        )
    wall = time.perf_counter() - start

    from vehicle_mock.study.campaign.execute import spec_key

    keys = [spec_key(spec, config) for spec in specs]
    rows = table.select(keys)
    report = summarise(rows, controllers)
    report.update(
        {
            "grid": "quick" if args.quick else "full",
            "wall_time_s": round(wall, 1),
            "executor": executor,
            "table": str(table_path),
            "gains": _shown(gains_dir if gains_dir is not None else args.profile),
            "skipped_controllers": [c for c in args.controllers if c not in controllers],
        }
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    figure: Path | str = args.json.with_name(args.json.stem + "-xte.png")
    try:
        write_figure(rows, controllers, Path(figure))
    except ValueError as exc:  # nothing sprayed (a mission cut short)
        figure = f"none ({exc})"
    report["figure"] = str(figure)
    args.json.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    print(format_table(report))
    print(f"wrote {args.json}, {figure}, {table_path} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
