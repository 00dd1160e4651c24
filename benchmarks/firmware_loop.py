"""Closed loop through real firmware: PX4 v1.16 and ArduCopter 4.7 SITL fly the plant.

For each firmware and each controller a fresh ``vehicle-mock --firmware``
(the firmware, its lockstep bridge to the slosh plant, the companion relay)
is started and ``offboard`` flies the spray pass of
``configs/firmware/<autopilot>-offboard.toml`` against it, with a steady
crosswind and gusts on the plant:

* ``aipi_smc``: AIPI-SMC -> SET_ATTITUDE_TARGET;
* ``pid``: the tuned PID through the same path;
* ``pid_dob``: PID + disturbance observer through the same path;
* ``autopilot_cascade``: position + velocity + acceleration targets, which the
  firmware's own position controller closes.

Figures, from the flight record (the firmware's estimate, what the operator sees):
``xte_p95_m`` the 95th percentile of the cross-track error from the current
spray line while the pump is on, ``height_err_p95_m`` the same for height,
``rms_pos_m`` offboard's 3-D tracking RMS, ``completed`` whether the flight
ended landed and disarmed; per firmware the real-time factor achieved in
flight (lockstep; target >= 3x). With ``--truth`` also ``xte_p95_truth_m`` and
``height_err_p95_truth_m`` (the same errors on the plant's truth) and
``estimate_error_xy_p95_m`` (how far the firmware's position estimate was off it).

Both firmwares bind 0.0.0.0: as root outside a network namespace the script
re-runs itself inside ``unshare -n`` with loopback up.

    python benchmarks/firmware_loop.py [--json OUT.json] [--quick] [--autopilot px4]
        [--controller NAME ...] [--seed N ...] [--truth]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vehicle_mock.firmware.harness import fly_once  # noqa: E402
from vehicle_mock.firmware.locate import (  # noqa: E402
    firmware_missing_reason,
    reexec_in_private_network,
)

CONTROLLERS = ("aipi_smc", "pid", "pid_dob", "autopilot_cascade")
PROFILES = {
    "px4": REPO / "configs/firmware/px4-offboard.toml",
    "ardupilot": REPO / "configs/firmware/ardupilot-offboard.toml",
}
QUICK_PROFILES = {
    "px4": REPO / "configs/firmware/px4-offboard-short.toml",
    "ardupilot": REPO / "configs/firmware/ardupilot-offboard-short.toml",
}
INSTANCES = {"px4": 13, "ardupilot": 14}
WIND_ENU_MPS = (2.0, 1.0, 0.0)  # 2.2 m/s steady, across the lines
GUST_STD_MPS = 0.5
TARGET_RTF = 3.0


def spray_errors(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Cross-track and height errors while the pump is on (flight-record rows)."""
    xte, height = [], []
    for row in rows:
        try:
            pump = float(row["pump_cmd"] or 0.0)
        except ValueError:
            continue
        if pump <= 0.0 or row["phase"] in ("prestream", "land", "landed"):
            continue
        p = np.array([float(row["x_m"]), float(row["y_m"])])
        ref = np.array([float(row["x_ref_m"]), float(row["y_ref_m"])])
        v = np.array([float(row["vx_ref_mps"]), float(row["vy_ref_mps"])])
        speed = float(np.hypot(*v))
        if speed < 0.5:  # in a turn: no line to be across
            continue
        along = v / speed
        d = p - ref
        xte.append(abs(d[0] * along[1] - d[1] * along[0]))
        height.append(abs(float(row["z_m"]) - float(row["z_ref_m"])))
    return np.array(xte), np.array(height)


def truth_errors(rows: list[dict], truth_csv: Path) -> dict:
    """The same spray errors on the plant's truth instead of the firmware's estimate, and
    how far the estimate was off: the record's vehicle clock is matched to the plant's
    by the shift that best lines the two tracks up (PX4's boot clock starts seconds
    after the plant's: searched within 60 s, then to 5 ms), and the estimate's
    constant offset (its local origin) is taken out."""
    with open(truth_csv, newline="") as handle:
        truth = [(float(r["t_s"]), float(r["x_m"]), float(r["y_m"]), float(r["z_m"]))
                 for r in csv.DictReader(handle)]  # fmt: skip
    tt = np.array([r[0] for r in truth])
    txyz = np.array([r[1:] for r in truth])
    usable = [r for r in rows if r.get("vehicle_time_s") not in (None, "")]
    tv = np.array([float(r["vehicle_time_s"]) for r in usable])
    est = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["z_m"])] for r in usable])
    if tv.size < 10 or tt.size < 10:
        return {}

    def fit(shifts: np.ndarray) -> tuple[float, float, np.ndarray]:
        best: tuple[float, float, np.ndarray] | None = None
        for shift in shifts:
            at = np.column_stack([np.interp(tv + shift, tt, txyz[:, i]) for i in range(3)])
            d = est - at
            d -= np.median(d, axis=0)
            cost = float(np.mean(np.sum(d[:, :2] ** 2, axis=1)))
            if best is None or cost < best[0]:
                best = (cost, float(shift), np.median(est - at, axis=0))
        assert best is not None
        return best

    coarse = fit(np.arange(-60.0, 60.0001, 0.1))[1]
    _, shift, offset = fit(np.arange(coarse - 0.15, coarse + 0.1501, 0.005))
    flown = [
        {**r, "x_m": x, "y_m": y, "z_m": z}
        for r, (x, y, z) in zip(
            usable,
            np.column_stack([np.interp(tv + shift, tt, txyz[:, i]) for i in range(3)]) + offset,
            strict=True,
        )
    ]
    xte, height = spray_errors(flown)
    err = est - np.array([[r["x_m"], r["y_m"], r["z_m"]] for r in flown])
    return {
        "xte_p95_truth_m": p95(xte),
        "height_err_p95_truth_m": p95(height),
        "estimate_error_xy_p95_m": p95(np.hypot(err[:, 0], err[:, 1])),
        "clock_shift_s": round(shift, 3),
    }


def p95(values: np.ndarray) -> float | None:
    return None if values.size == 0 else round(float(np.percentile(values, 95)), 3)


def run(
    autopilot: str,
    controller: str,
    quick: bool,
    work: Path,
    speedup: float,
    seed: int | None = None,
    truth: bool = False,
) -> dict:
    profiles = QUICK_PROFILES if quick else PROFILES
    vehicle_args = ["--wind", *map(str, WIND_ENU_MPS), "--gust", str(GUST_STD_MPS)]
    if seed is not None:  # the plant's seed (gusts, sensor noise); None: the profile's
        vehicle_args += ["--seed", str(seed)]
    flight = fly_once(
        autopilot,
        profiles[autopilot],
        work,
        controller=controller,
        instance=INSTANCES[autopilot],
        speedup=speedup,
        vehicle_args=vehicle_args,
        truth=truth,
    )
    result: dict = {
        "completed": flight.outcome == "completed",
        "outcome": flight.outcome,
        "reason": flight.summary.get("reason"),
        "offboard_exit": flight.offboard_exit,
        "wall_s": round(flight.wall_s, 1),
    }
    rows: list[dict] = []
    if flight.record_dir is not None and (flight.record_dir / "flight.csv").exists():
        with open(flight.record_dir / "flight.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    xte, height = spray_errors(rows)
    tracking = flight.summary.get("tracking") or {}
    stats = flight.vehicle_stats
    result.update(
        xte_p95_m=p95(xte),
        height_err_p95_m=p95(height),
        rms_pos_m=None if "rms_pos_m" not in tracking else round(tracking["rms_pos_m"], 3),
        spray_samples=int(xte.size),
        real_time_factor=_round(stats.get("real_time_factor_flight")),
        boot_real_time_factor=_round(stats.get("boot_real_time_factor")),
        liquid_left_l=_round(stats.get("liquid_volume_l")),
    )
    if truth and flight.truth_csv is not None and flight.truth_csv.exists() and rows:
        result.update(truth_errors(rows, flight.truth_csv))
    if not result["completed"]:
        result["notes"] = [*flight.notes, flight.offboard_output.strip()[-400:]]
    return result


def _round(value) -> float | None:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    return round(float(value), 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="the test tier's short pass")
    parser.add_argument("--autopilot", choices=["px4", "ardupilot"], action="append")
    parser.add_argument("--controller", choices=CONTROLLERS, action="append")
    parser.add_argument("--speedup", type=float, default=TARGET_RTF, help="at most N x real time")
    parser.add_argument(
        "--seed", type=int, action="append", help="plant seed; several: one flight each"
    )
    parser.add_argument(
        "--truth",
        action="store_true",
        help="also the errors on the plant's truth, and the firmware estimate's error",
    )
    args = parser.parse_args()
    reexec_in_private_network("firmware_loop")
    autopilots = args.autopilot or ["px4", "ardupilot"]
    controllers = args.controller or list(CONTROLLERS)
    results: dict = {
        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wind_enu_mps": list(WIND_ENU_MPS),
        "gust_std_mps": GUST_STD_MPS,
        "speedup_cap": args.speedup,
        "target_real_time_factor": TARGET_RTF,
    }
    with tempfile.TemporaryDirectory(prefix="firmware-loop-") as tmp:
        for autopilot in autopilots:
            missing = firmware_missing_reason(autopilot)
            if missing:
                results[autopilot] = {"skipped": missing}
                print(f"{autopilot}: skipped: {missing}")
                continue
            per: dict = {}
            seeds: list[int | None] = list(args.seed) if args.seed else [None]
            for controller, seed in ((c, s) for c in controllers for s in seeds):
                work = Path(tmp) / autopilot
                r = run(autopilot, controller, args.quick, work, args.speedup, seed, args.truth)
                r["seed"] = seed
                if len(seeds) == 1:
                    per[controller] = r
                else:
                    per.setdefault(controller, {"seeds": []})["seeds"].append(r)
                    xtes = [s["xte_p95_m"] for s in per[controller]["seeds"] if s["xte_p95_m"]]
                    per[controller]["xte_p95_m_median"] = (
                        round(float(np.median(xtes)), 3) if xtes else None
                    )
                print(
                    f"{autopilot:9s} {controller:17s} seed={seed} completed={r['completed']!s:5s} "
                    f"xte_p95={r['xte_p95_m']} m height_p95={r['height_err_p95_m']} m "
                    f"rms={r['rms_pos_m']} m rtf={r['real_time_factor']} "
                    f"({r['outcome']}: {r['reason']})",
                    flush=True,
                )
            flights = [f for r in per.values() for f in r.get("seeds", [r])]
            rtfs = [f["real_time_factor"] for f in flights if f.get("real_time_factor")]
            per["real_time_factor"] = round(min(rtfs), 2) if rtfs else None
            results[autopilot] = per
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
