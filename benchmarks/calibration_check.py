"""Does the calibrated mock judge the controllers as the firmware does?

Two comparisons, each with the mock as it stood (``before``: the stock personality)
and calibrated to the firmware (``after``: ``vehicle_mock/autopilot/response.py``):

* the spray pass of ``benchmarks/firmware_loop.py`` (5 lines of 30 m at 4 m/s,
  2.2 m/s wind across the lines, 0.5 m/s gusts), flown in-process on the mock
  personality for each controller and seed: XTE p95 while spraying against the
  firmware's, read from ``firmware_loop`` JSON files (``--firmware-loop``, several:
  every flight of every file counts as one seed). Target: the mock's median within
  25 % of the firmware's, per firmware and controller.
* the in-process campaign's runs (``vehicle_mock/study/campaign``) on the cells the
  firmware campaign flew on PX4 (``--firmware-campaign`` runs CSV), on the gains the
  firmware campaign flew (``--campaign-profile``, default the PX4 firmware profile's
  hand defaults): is the ranking of the controllers by XTE p95 the firmware's? (The
  in-process campaign flies the PX4 personality; ArduCopter's cells are listed for
  reference.)

The mock's XTE is the plant's truth; the firmware's comes from the flight record (the
firmware's estimate, what the operator sees).

    python benchmarks/calibration_check.py --json OUT.json --firmware-loop A.json [B.json]
        [--firmware-campaign RUNS.csv] [--campaign-profile P.toml] [--seeds 3]
        [--spray-json EARLIER.json]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vehicle_mock.autopilot.response import calibrated_profile  # noqa: E402
from vehicle_mock.study.attitude_calibration import spray_pass_mock  # noqa: E402

CONTROLLERS = ("aipi_smc", "pid", "pid_dob", "autopilot_cascade")
TOLERANCE = 0.25
# the firmware campaign's name for the firmware's own position controller -> the campaign's
CAMPAIGN_NAME = {"autopilot_own": "px4_cascade"}


def firmware_spray(paths: list[Path]) -> dict[str, dict[str, list[float]]]:
    """autopilot -> controller -> XTE p95 of every completed flight in the files."""
    out: dict[str, dict[str, list[float]]] = {}
    for path in paths:
        data = json.loads(path.read_text())
        for autopilot in ("px4", "ardupilot"):
            for controller, entry in (data.get(autopilot) or {}).items():
                if not isinstance(entry, dict) or controller not in CONTROLLERS:
                    continue
                for flight in entry.get("seeds", [entry]):
                    if flight.get("completed") and flight.get("xte_p95_m") is not None:
                        out.setdefault(autopilot, {}).setdefault(controller, []).append(
                            float(flight["xte_p95_m"])
                        )
    return out


def median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 3) if values else None


def spray_comparison(firmware: dict[str, dict[str, list[float]]], seeds: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for autopilot, per in firmware.items():
        rows: dict[str, Any] = {}
        for controller in CONTROLLERS:
            fw = per.get(controller, [])
            row: dict[str, Any] = {"firmware": fw, "firmware_median": median(fw)}
            for label, profile in (("before", None), ("after", calibrated_profile())):
                runs = [
                    spray_pass_mock(autopilot, controller, profile, seed) for seed in range(seeds)
                ]
                xtes = [r["xte_p95_m"] for r in runs if r["completed"] and r["xte_p95_m"]]
                m = median(xtes)
                row[f"mock_{label}"] = xtes
                row[f"mock_{label}_median"] = m
                row[f"mock_{label}_diverged"] = [r["diverged"] for r in runs if r["diverged"]]
                fm = row["firmware_median"]
                if m is not None and fm:
                    row[f"gap_{label}"] = round(abs(m - fm) / fm, 3)
                    row[f"within_{label}"] = bool(abs(m - fm) <= TOLERANCE * fm)
            rows[controller] = row
            print(f"spray {autopilot} {controller}: {json.dumps(row)}", flush=True)
        out[autopilot] = rows
    return out


def campaign_ranking(runs_csv: Path, seeds: int, profile: Path) -> dict[str, Any]:
    from vehicle_mock.study.campaign.grid import Cell, RunSpec
    from vehicle_mock.study.campaign.run import RunConfig, run_row

    with open(runs_csv, newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("completed") == "True"]
    out: dict[str, Any] = {}
    for autopilot in ("px4", "ardupilot"):
        cells = sorted({r["cell"] for r in rows if r["autopilot"] == autopilot})
        per_cell: dict[str, Any] = {}
        for key in cells:
            fw: dict[str, list[float]] = {}
            for r in rows:
                if r["autopilot"] == autopilot and r["cell"] == key:
                    name = CAMPAIGN_NAME.get(r["controller"], r["controller"])
                    fw.setdefault(name, []).append(float(r["xte_p95_m"]))
            fw_median = {k: median(v) for k, v in fw.items()}
            entry: dict[str, Any] = {
                "firmware": fw_median,
                "firmware_ranking": sorted(fw_median, key=lambda k: fw_median[k] or 1e9),
            }
            if autopilot == "px4":
                cell = Cell.from_key(key)
                for label, calibrated in (("before", False), ("after", True)):
                    config = RunConfig(profile=profile, calibrated=calibrated)
                    mock: dict[str, float | None] = {}
                    for controller in fw_median:
                        xtes = [
                            float(run_row(RunSpec(controller, cell, seed), config)["xte_p95_m"])
                            for seed in range(seeds)
                        ]
                        mock[controller] = median([x for x in xtes if np.isfinite(x)])
                    entry[f"mock_{label}"] = mock
                    ranking = sorted(mock, key=lambda k: mock[k] or 1e9)
                    entry[f"mock_{label}_ranking"] = ranking
                    entry[f"ranking_equal_{label}"] = ranking == entry["firmware_ranking"]
            per_cell[key] = entry
            print(f"campaign {autopilot} {key}: {json.dumps(entry)}", flush=True)
        out[autopilot] = per_cell
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, required=True)
    parser.add_argument("--firmware-loop", type=Path, nargs="+", required=True)
    parser.add_argument("--firmware-campaign", type=Path, default=None)
    parser.add_argument("--seeds", type=int, default=3, help="mock seeds per controller")
    parser.add_argument(
        "--campaign-profile", type=Path, default=REPO / "configs/firmware/px4-offboard.toml"
    )
    parser.add_argument("--spray-json", type=Path, help="reuse the spray part of an earlier run")
    args = parser.parse_args()
    cpu = time.process_time()
    results: dict[str, Any] = {
        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "tolerance": TOLERANCE,
        "firmware_loop": [str(p) for p in args.firmware_loop],
    }
    if args.spray_json is not None:
        results["spray_pass"] = json.loads(args.spray_json.read_text())["spray_pass"]
    else:
        results["spray_pass"] = spray_comparison(firmware_spray(args.firmware_loop), args.seeds)
    if args.firmware_campaign is not None:
        results["firmware_campaign"] = str(args.firmware_campaign)
        results["campaign_profile"] = str(args.campaign_profile)
        results["campaign_cells"] = campaign_ranking(
            args.firmware_campaign, args.seeds, args.campaign_profile
        )
    results["cpu_s"] = round(time.process_time() - cpu, 1)
    args.json.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
