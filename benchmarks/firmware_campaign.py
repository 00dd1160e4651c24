"""The firmware campaign: the campaign's mission through real PX4 v1.16 and ArduCopter 4.7.

    python benchmarks/firmware_campaign.py --json OUT.json [--quick] [--seeds K]
        [--autopilots px4 ardupilot] [--controllers aipi_smc pid pid_dob autopilot_own]
        [--workers N | --serial | --scheduler tcp://HOST:8786] [--table RUNS.csv]
        [--speedup 3]

One run = (firmware, controller, cell, seed): a fresh firmware instance flies the
in-process campaign's field (its pump switching, liquid dump and gust step) over the
plant with ``offboard`` in the loop, in a network namespace of its own; its flight
record gives the in-process campaign's row of spray metrics, plus whether the flight
completed. Rows go to the resumable table (default ``OUT-runs.csv``; a rerun skips
the rows already there); the report JSON has per firmware the in-process campaign's
summary with each controller's completed fraction; per firmware a worst-case XTE
heat map (``OUT-<firmware>-xte.png``). The grid, the cells on the firmware, what
``autopilot_own`` is on each stack and the figures: docs/campaign.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vehicle_mock.firmware.locate import firmware_missing_reason  # noqa: E402
from vehicle_mock.study.campaign.execute import execute, pending, spec_key  # noqa: E402
from vehicle_mock.study.campaign.firmware import (  # noqa: E402
    AUTOPILOTS,
    CONTROLLERS,
    FULL_SEEDS,
    QUICK_SEEDS,
    FirmwareRunConfig,
    format_firmware_table,
    full_grid,
    quick_grid,
    summarise_firmware,
)
from vehicle_mock.study.campaign.firmware_run import firmware_run_row, namespace_prefix  # noqa: E402
from vehicle_mock.study.campaign.grid import runs  # noqa: E402
from vehicle_mock.study.campaign.report import write_figure  # noqa: E402
from vehicle_mock.study.campaign.table import ResultsTable  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="report JSON to write")
    parser.add_argument("--quick", action="store_true", help="the reduced grid (< 30 min)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per cell")
    parser.add_argument("--autopilots", nargs="+", default=list(AUTOPILOTS), choices=AUTOPILOTS)
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument("--table", type=Path, default=None, help="results CSV (resumable)")
    parser.add_argument("--workers", type=int, default=None, help="local processes (cores)")
    parser.add_argument("--serial", action="store_true", help="run in this process")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address")
    parser.add_argument("--speedup", type=float, default=3.0, help="at most N x real time")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    missing = {a: firmware_missing_reason(a) for a in args.autopilots}
    missing = {a: why for a, why in missing.items() if why}
    if missing and not args.scheduler:  # on a cluster the workers have the firmware
        for autopilot, why in missing.items():
            print(f"firmware_campaign: {autopilot} firmware not found: {why}", file=sys.stderr)
        print(
            "firmware_campaign: build it (docs/firmware.md) or choose --autopilots",
            file=sys.stderr,
        )
        return 2
    if namespace_prefix() is None and not args.scheduler:
        print(
            "firmware_campaign: the SITL firmware binds 0.0.0.0; run as root (each run "
            "enters 'unshare -n') or inside a private network namespace",
            file=sys.stderr,
        )
        return 2
    cells = quick_grid() if args.quick else full_grid()
    seeds = args.seeds or (QUICK_SEEDS if args.quick else FULL_SEEDS)
    configs = {a: FirmwareRunConfig(a, speedup=args.speedup) for a in args.autopilots}
    specs = {a: list(runs(args.controllers, cells, seeds)) for a in args.autopilots}
    table_path = args.table or args.json.with_name(args.json.stem + "-runs.csv")
    table = ResultsTable(table_path)
    todo = {a: len(pending(specs[a], configs[a], table)) for a in args.autopilots}
    total = sum(len(s) for s in specs.values())
    executor = "dask" if args.scheduler else "serial" if args.serial else "process"
    workers = args.workers or os.cpu_count() or 1
    print(
        f"firmware campaign: {len(args.autopilots)} firmwares x {len(cells)} cells x "
        f"{seeds} seeds x {len(args.controllers)} controllers = {total} runs, "
        f"{total - sum(todo.values())} already in {table_path}; executor {executor}"
        + (f" ({workers} workers, one firmware each)" if executor == "process" else ""),
        flush=True,
    )

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    start = time.perf_counter()
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    ) as progress:
        task = progress.add_task("firmware runs", total=sum(todo.values()))

        def note(row: dict[str, Any]) -> None:
            progress.advance(task)
            if not row["completed"]:
                progress.console.print(
                    f"  {row['autopilot']}/{row['controller']} {row['cell']}: not completed "
                    f"({row['outcome']}: {row['reason']})"
                )

        for autopilot in args.autopilots:
            progress.update(task, description=f"{autopilot} runs")
            execute(
                specs[autopilot],
                configs[autopilot],
                table,
                executor=executor,
                workers=workers,
                scheduler=args.scheduler,
                on_row=note,
                run=firmware_run_row,
            )
    wall = time.perf_counter() - start

    report: dict[str, Any] = {
        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "grid": "quick" if args.quick else "full",
        "cells": [c.key for c in cells],
        "seeds": seeds,
        "speedup_cap": args.speedup,
        "executor": executor,
        "table": str(table_path),
        "wall_time_s": round(wall, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    for autopilot in args.autopilots:
        keys = [spec_key(s, configs[autopilot]) for s in specs[autopilot]]
        rows = table.select(keys)
        count += len(rows)
        entry = summarise_firmware(rows, args.controllers)
        figure: Path | str = args.json.with_name(f"{args.json.stem}-{autopilot}-xte.png")
        try:
            write_figure(rows, args.controllers, Path(figure))
        except ValueError as exc:  # nothing sprayed
            figure = f"none ({exc})"
        entry["figure"] = str(figure)
        report[autopilot] = entry
    report["runs"] = count
    cpu = [report[a].get("cpu_time_s_total", 0.0) for a in args.autopilots if a in report]
    report["cpu_time_s_total"] = round(sum(cpu), 1)
    args.json.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    print(format_firmware_table(report))
    print(f"wrote {args.json}, {table_path} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
