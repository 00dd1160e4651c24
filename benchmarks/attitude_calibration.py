"""The dynamics differential: the closed attitude loop of each firmware against the mock's.

One excitation (roll and pitch steps and doublets of 3 deg, held 0.8 s; in a hover
and at 4 m/s; ``vehicle_mock/study/attitude_calibration.py``) is flown at full, half
and empty tank

* through real PX4 v1.16 / ArduCopter 4.7 SITL over the plant (``fly_once``; offboard
  flies PID and adds the excitation; the relay logs each attitude setpoint as it
  reaches the firmware, the bridge the plant's truth), and
* through the matching mock personality on the same plant, in-process (the field's
  FlightTick, the same profile, the firmware's own attitude parameters), as the mock
  stands today (``before``) and with its calibrated attitude response (``after``,
  ``vehicle_mock/autopilot/response.py``).

Each closed loop, commanded to flown angle, is identified as a second order with a
pure delay (``vehicle_mock/study/attitude_id.py``): time constant (63 %), delay,
overshoot, -3 dB bandwidth, per tank fill, flight condition and axis, and pooled per
firmware. The figures compared are the pooled ones (target: the mock within 15 % of
the firmware; overshoot within 15 % of the firmware's or 0.02 absolute).

Calm air (no wind, no gusts): the loop, not the weather. Both firmwares bind 0.0.0.0:
as root outside a network namespace the script re-runs itself inside ``unshare -n``.

    python benchmarks/attitude_calibration.py --json OUT.json [--autopilot px4|ardupilot]
        [--fill full|half|empty ...] [--mock-only]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vehicle_mock.firmware.locate import (  # noqa: E402
    firmware_missing_reason,
    reexec_in_private_network,
)
from vehicle_mock.study import attitude_calibration as ac  # noqa: E402
from vehicle_mock.study.attitude_id import (  # noqa: E402
    Segment,
    identify_loop,
    relative_gaps,
)

INSTANCES = {"px4": 15, "ardupilot": 16}
TOLERANCE = 0.15
FIGURES = ("time_constant_s", "delay_s", "overshoot", "bandwidth_hz")


def identify(segments: dict[str, list[Segment]]) -> dict[str, Any]:
    """Per condition and axis, and pooled over everything."""
    out: dict[str, Any] = {}
    pooled: list[Segment] = []
    for condition, segs in segments.items():
        for axis in ("roll", "pitch"):
            mine = [s for s in segs if s.label.startswith(axis)]
            if mine:
                out[f"{condition}_{axis}"] = identify_loop(mine).as_dict()
                pooled += mine
    if pooled:
        out["pooled"] = identify_loop(pooled).as_dict()
    return out


def pooled_over_fills(per_fill: dict[str, dict[str, list[Segment]]]) -> dict[str, Any]:
    segs = [s for conds in per_fill.values() for ss in conds.values() for s in ss]
    return identify_loop(segs).as_dict() if segs else {}


def firmware_segments(
    autopilot: str, fill: float, work: Path, profile: Path, speedup: float
) -> tuple[dict[str, list[Segment]], dict[str, Any]]:
    from vehicle_mock.firmware.harness import fly_once

    flight = fly_once(
        autopilot,
        profile,
        work,
        controller="pid",
        instance=INSTANCES[autopilot],
        speedup=speedup,
        vehicle_args=["--wind", "0", "0", "0", "--gust", "0", "--fill", f"{fill:g}"],
        attitude=True,
        flight_timeout_s=400.0,
    )
    info: dict[str, Any] = {
        "outcome": flight.outcome,
        "reason": flight.summary.get("reason"),
        "wall_s": round(flight.wall_s, 1),
        "real_time_factor": flight.vehicle_stats.get("real_time_factor_flight"),
    }
    if flight.attitude_csv is None or flight.truth_csv is None or not flight.truth_csv.exists():
        info["error"] = "no attitude log"
        info["describe"] = flight.describe()[-2000:]
        return {}, info
    t_cmd, q_cmd, t_truth, q_truth = ac.read_firmware_flight(flight.attitude_csv, flight.truth_csv)
    segments = ac.condition_segments(t_cmd, q_cmd, t_truth, q_truth)
    info["conditions"] = sorted(segments)
    if len(segments) < 2:
        info["describe"] = flight.describe()[-2000:]
    return segments, info


def mock_segments(
    autopilot: str, fill: float, profile: Path, csv_path: Path, calibrated: bool
) -> tuple[dict[str, list[Segment]], dict[str, Any]]:
    from vehicle_mock.autopilot.response import calibrated_profile

    cpu = time.process_time()
    t_cmd, q_cmd, t_truth, q_truth, diverged = ac.mock_flight(
        autopilot,
        fill,
        profile,
        csv_path,
        mock_profile=calibrated_profile() if calibrated else None,
    )
    segments = ac.condition_segments(t_cmd, q_cmd, t_truth, q_truth)
    info = {"diverged": diverged, "cpu_s": round(time.process_time() - cpu, 2)}
    return segments, info


def compare(mock: dict[str, Any], firmware: dict[str, Any]) -> dict[str, Any]:
    gaps = relative_gaps(mock, firmware)
    within = {
        k: bool(
            gaps[k] <= TOLERANCE
            if k != "overshoot"
            else abs(mock[k] - firmware[k]) <= max(TOLERANCE * abs(firmware[k]), 0.02)
        )
        for k in FIGURES
    }
    return {"gaps": {k: round(v, 3) for k, v in gaps.items()}, "within": within}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--autopilot", choices=["px4", "ardupilot"], action="append")
    parser.add_argument("--fill", choices=list(ac.FILLS), action="append")
    parser.add_argument("--speedup", type=float, default=3.0, help="at most N x real time")
    parser.add_argument("--mock-only", action="store_true", help="no firmware flights")
    parser.add_argument(
        "--firmware-json", type=Path, help="reuse the firmware figures of an earlier --json"
    )
    args = parser.parse_args()
    if not args.mock_only and args.firmware_json is None:
        reexec_in_private_network("attitude_calibration")
    autopilots = args.autopilot or ["px4", "ardupilot"]
    fills = args.fill or list(ac.FILLS)
    earlier = json.loads(args.firmware_json.read_text()) if args.firmware_json else {}
    results: dict[str, Any] = {
        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "excitation": {
            "amplitude_deg": 3.0,
            "hold_s": ac.PROGRAM.hold_s,
            "starts_s": list(ac.PROGRAM.starts_s),
            "cruise_mps": ac.CRUISE_MPS,
        },
        "fills": {k: ac.FILLS[k] for k in fills},
        "tolerance": TOLERANCE,
        "load_average": list(os.getloadavg()),
    }
    with tempfile.TemporaryDirectory(prefix="attitude-calibration-") as tmp:
        work = Path(tmp)
        csv_path = work / "excitation.csv"
        csv_path.write_text(ac.excitation_csv())
        for autopilot in autopilots:
            profile = work / f"{autopilot}-excitation.toml"
            profile.write_text(ac.excitation_profile_toml(autopilot, csv_path))
            per: dict[str, Any] = {"fills": {}}
            runs: dict[str, dict[str, dict[str, list[Segment]]]] = {
                "before": {},
                "after": {},
                "firmware": {},
            }
            for fill_name in fills:
                fill = ac.FILLS[fill_name]
                entry: dict[str, Any] = {}
                for label, calibrated in (("before", False), ("after", True)):
                    segs, info = mock_segments(autopilot, fill, profile, csv_path, calibrated)
                    runs[label][fill_name] = segs
                    entry[f"mock_{label}"] = {**identify(segs), "run": info}
                if earlier:
                    entry["firmware"] = earlier[autopilot]["fills"][fill_name]["firmware"]
                elif not args.mock_only:
                    missing = firmware_missing_reason(autopilot)
                    if missing:
                        entry["firmware"] = {"skipped": missing}
                    else:
                        segs, info = firmware_segments(
                            autopilot, fill, work / autopilot / fill_name, profile, args.speedup
                        )
                        runs["firmware"][fill_name] = segs
                        entry["firmware"] = {**identify(segs), "run": info}
                per["fills"][fill_name] = entry
                print(f"{autopilot} {fill_name}: " + json.dumps(
                    {k: v.get("pooled") for k, v in entry.items()}), flush=True)  # fmt: skip
            for label in ("before", "after", "firmware"):
                if runs[label]:
                    per[f"pooled_{label}"] = pooled_over_fills(runs[label])
            if earlier and "pooled_firmware" in earlier.get(autopilot, {}):
                per["pooled_firmware"] = earlier[autopilot]["pooled_firmware"]
            if "pooled_firmware" in per:
                for label in ("before", "after"):
                    mine = per[f"pooled_{label}"]
                    per[f"compare_{label}"] = compare(mine, per["pooled_firmware"])
            results[autopilot] = per
            summary = {k: v for k, v in per.items() if k.startswith(("pooled", "compare"))}
            print(f"{autopilot}: " + json.dumps(summary, indent=1), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
