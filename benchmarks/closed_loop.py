"""Closed-loop benchmark over MAVLink against the vehicle mock, in real time.

For each controller a fresh ``vehicle-mock`` process (PX4 personality, real
time, no lockstep) is started on a loopback UDP port and ``offboard`` flies the
sim-px4 spray pass against it with the wall-clock scheduler at 100 Hz:

* ``aipi_smc``: AIPI-SMC -> SET_ATTITUDE_TARGET (the project's controller);
* ``pid``: the tuned PID through exactly the same path;
* ``autopilot_cascade``: no control in offboard; the reference goes out as
  SET_POSITION_TARGET_LOCAL_NED and the mock's own PX4-style position cascade
  flies it (what a user gets without us).

Tracking errors are taken over the mission phase (the spray pass itself, after
the climb and before the landing): IAE per axis (m s), RMS and max 3-D error, and
the spray quality (``offboard.missions.spray_quality``: cross-track error from the
spray line while the pump is on, height and speed error, recovery after the pump
switches, effort) from the flight record.

``--in-process`` flies the same pass on the study's setpoint path instead
(``vehicle_mock.study.setpoint_loop``: the same ControlStep and the mock's attitude /
rate loops on the plant, in lockstep simulated time, no MAVLink; deterministic, and
no loop-period figures).

    python benchmarks/closed_loop.py [--json OUT.json] [--quick] [--personality px4]
        [--in-process]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from offboard.app.flight import Flight, FlightOptions, Outcome  # noqa: E402
from offboard.missions import SprayPassConfig  # noqa: E402
from offboard.missions.spray_quality import spray_quality, tilt_from_euler  # noqa: E402
from offboard.profile import load_profile  # noqa: E402

CONTROLLERS = ("aipi_smc", "pid", "autopilot_cascade")
# the benchmark's pass: 3 lines of 30 m at 4 m/s (about 70 s of flight per controller)
BENCH_PASS = SprayPassConfig(
    width_m=15.0, length_m=30.0, line_spacing_m=5.0, speed_mps=4.0, altitude_m=3.0, hold_s=2.0
)
QUICK_PASS = SprayPassConfig(
    width_m=10.0, length_m=20.0, line_spacing_m=5.0, speed_mps=4.0, altitude_m=3.0, hold_s=1.0
)
TARGET_IAE_REDUCTION = 0.40
TARGET_P99_SLACK_MS = 1.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_mock(personality: str, port: int, state_dir: Path) -> subprocess.Popen:
    command = [
        sys.executable,
        "-m",
        "vehicle_mock.cli",
        "--autopilot",
        personality,
        "--profile",
        str(REPO / "configs" / "mock" / "fast-test"),
        "--no-default-links",
        "--onboard-link",
        f"udpout://127.0.0.1:{port}",
        "--params-file",
        str(state_dir / f"{personality}-params.json"),
        "--wipe-params",
        "--quiet",
    ]
    return subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


async def fly_one(
    personality: str,
    controller: str,
    quick: bool,
    record_dir: Path,
    realtime: int,
    gains: dict[str, Path | None],
) -> dict:
    profile = load_profile(REPO / "configs" / f"sim-{personality}")
    overrides = {k: v for k, v in gains.items() if v is not None}
    if overrides:
        files = profile.control.gains.model_copy(update=overrides)
        control = profile.control.model_copy(update={"gains": files})
        profile = profile.model_copy(update={"control": control})
    if realtime:
        control = profile.control.model_copy(update={"realtime_priority": realtime})
        profile = profile.model_copy(update={"control": control})
    spray_pass = QUICK_PASS if quick else BENCH_PASS
    mission = profile.mission.model_copy(update={"kind": "spray_pass", "spray_pass": spray_pass})
    profile = profile.model_copy(update={"mission": mission})
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as state:
        mock = start_mock(personality, port, Path(state))
        if realtime:
            # the mock stands in for the autopilot, which has its own processor on a
            # vehicle: do not let the machine's other work stall its telemetry
            try:
                os.sched_setscheduler(mock.pid, os.SCHED_FIFO, os.sched_param(realtime))
            except (AttributeError, OSError) as exc:
                print(f"  (mock keeps normal scheduling: {exc})")
        try:
            options = FlightOptions(
                connect_url=f"udpin://127.0.0.1:{port}",
                clock="wall",
                controller=controller,
                record_dir=record_dir,
                console=False,
                install_signal_handlers=False,
            )
            started = time.monotonic()
            result = await Flight(profile, options).run()
            wall_s = time.monotonic() - started
        finally:
            mock.terminate()
            try:
                mock.wait(timeout=10)
            except subprocess.TimeoutExpired:
                mock.kill()
    if result.outcome is not Outcome.COMPLETED:
        raise RuntimeError(f"{controller}: flight {result.outcome.value}: {result.reason}")
    tracking = result.summary["tracking"]
    timing = result.summary["timing"]
    spray = spray_quality_from_record(Path(result.record_dir) / "flight.csv")
    return {
        "spray_quality": spray,
        "iae_x": tracking["iae_x"],
        "iae_y": tracking["iae_y"],
        "iae_z": tracking["iae_z"],
        "rms_pos_m": tracking["rms_pos_m"],
        "max_pos_m": tracking["max_pos_m"],
        "mission_s": tracking["duration_s"],
        "loop_period_ms_p50": timing["period_ms_p50"],
        "loop_period_ms_p99": timing["period_ms_p99"],
        "loop_overruns": timing["overruns"],
        "state_age_ms_p99": timing["state_age_ms_p99"],
        "wall_s": wall_s,
        "record": str(result.record_dir),
    }


def _pump_switch_times(t_s: np.ndarray, pump_on: np.ndarray) -> list[float]:
    return [float(t_s[i]) for i in np.flatnonzero(np.diff(pump_on.astype(int)) != 0) + 1]


def spray_quality_from_record(csv_path: Path) -> dict:
    """The spray quality of a flight record (flight.csv), over the mission phase."""
    import csv

    with csv_path.open() as handle:
        rows = [row for row in csv.DictReader(handle) if row.get("phase") == "mission"]
    if len(rows) < 2:
        raise RuntimeError(f"{csv_path}: no mission phase recorded")

    def column(name: str) -> np.ndarray:
        return np.array([float(row.get(name) or "nan") for row in rows])

    def columns(*names: str) -> np.ndarray:
        return np.column_stack([column(n) for n in names])

    t = column("t_s")
    pump = column("pump_cmd") > 0.5
    thrust = column("thrust_n")
    saturated = column("saturated")
    quality = spray_quality(
        t, columns("x_m", "y_m", "z_m"), columns("x_ref_m", "y_ref_m", "z_ref_m"),
        columns("vx_mps", "vy_mps", "vz_mps"), columns("vx_ref_mps", "vy_ref_mps", "vz_ref_mps"),
        pump, events_s=_pump_switch_times(t, pump),
        tilt_rad=tilt_from_euler(column("roll_rad"), column("pitch_rad")),
        thrust=None if np.all(np.isnan(thrust)) else thrust,
        saturated=None if np.all(np.isnan(saturated)) else saturated > 0.5,
    )  # fmt: skip
    return quality.as_dict()


def fly_in_process(controller: str, quick: bool) -> dict:
    """The pass on the study's setpoint path (lockstep, in-process)."""
    from vehicle_mock.study.scenario_catalogue import spray_pass_scenario
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    spray_pass = QUICK_PASS if quick else BENCH_PASS
    scenario = spray_pass_scenario(spray_pass.model_copy(update={"start_enu_m": (0, 0, 1)}))
    result = simulate_setpoint(scenario, controller, profile=REPO / "configs" / "sim-px4.toml")
    if result.diverged:
        raise RuntimeError(f"{controller}: {result.diverged}")
    metrics = result.metrics
    iae = metrics["iae_position"]
    return {
        "iae_x": iae["x"], "iae_y": iae["y"], "iae_z": iae["z"],
        "rms_pos_m": metrics["rms_position_error_m"], "max_pos_m": metrics["max_position_error_m"],
        "mission_s": result.sim_time_s, "wall_s": result.wall_time_s,
        "spray_quality": metrics["spray_quality"],
    }  # fmt: skip


def print_spray(controller: str, spray: dict) -> None:
    def shown(key: str, fmt: str = ".3f") -> str:
        value = spray.get(key)
        return "-" if value is None else format(value, fmt)

    recoveries = spray.get("recovery", [])
    peak = max((r["peak_error_m"] for r in recoveries), default=None)
    settle = [r["time_to_within_tolerance_s"] for r in recoveries]
    slowest = "never" if None in settle else (f"{max(settle):.2f} s" if settle else "-")
    print(
        f"  {controller:<18} XTE rms {shown('xte_rms_m')} p95 {shown('xte_p95_m')} m, "
        f">0.25 m {shown('xte_fraction_over_limit', '.1%')}; height p95 "
        f"{shown('height_error_p95_m')} m; speed p95 {shown('speed_error_p95_rel', '.1%')}; "
        f"recovery peak {'-' if peak is None else f'{peak:.3f}'} m, within 5 cm {slowest}; "
        f"tilt rate rms {shown('tilt_rate_rms_radps')} rad/s, thrust std "
        f"{shown('thrust_std', '.1f')} N, saturated {shown('saturated_time_s', '.2f')} s",
        flush=True,
    )


async def main_async(args) -> dict:
    record_dir = Path(args.record_dir)
    results: dict = {}
    for controller in args.controllers:
        print(f"flying {controller} ...", flush=True)
        if args.in_process:
            results[controller] = fly_in_process(controller, args.quick)
            r = results[controller]
            print(
                f"  {controller:<18} iae_x {r['iae_x']:7.3f}  iae_y {r['iae_y']:7.3f} m s  "
                f"rms {r['rms_pos_m']:.3f} m  max {r['max_pos_m']:.3f} m  "
                f"({r['mission_s']:.0f} s simulated in {r['wall_s']:.0f} s)",
                flush=True,
            )
            print_spray(controller, r["spray_quality"])
            continue
        gains = {"aipi_smc": args.aipi_gains, "pid": args.pid_gains}
        results[controller] = await fly_one(
            args.personality, controller, args.quick, record_dir, args.realtime, gains
        )
        results[controller]["gains"] = str(gains.get(controller) or "profile")
        r = results[controller]
        print(
            f"  {controller:<18} iae_x {r['iae_x']:7.3f}  iae_y {r['iae_y']:7.3f} m s  "
            f"rms {r['rms_pos_m']:.3f} m  max {r['max_pos_m']:.3f} m  "
            f"period p50 {r['loop_period_ms_p50']:.2f} p99 {r['loop_period_ms_p99']:.2f} ms",
            flush=True,
        )
        print_spray(controller, r["spray_quality"])
    results["path"] = "in-process setpoint loop" if args.in_process else "mavlink"
    results["personality"] = args.personality
    results["quick"] = args.quick
    if args.in_process:
        return results
    periods = [results[c]["loop_period_ms_p99"] for c in args.controllers]
    results["loop_period_ms_p99"] = max(periods)
    results["nominal_period_ms"] = 10.0
    results["realtime_priority"] = args.realtime
    return results


def report_targets(results: dict) -> dict:
    verdict = {}
    if "aipi_smc" in results:
        ours = results["aipi_smc"]
        for other in ("pid", "autopilot_cascade"):
            if other in results:
                for axis in ("iae_x", "iae_y"):
                    reduction = 1.0 - ours[axis] / results[other][axis]
                    verdict[f"{axis}_reduction_vs_{other}"] = reduction
    p99 = results.get("loop_period_ms_p99")
    if p99 is None:  # in-process: no loop period
        reductions = [v for k, v in verdict.items() if k.startswith("iae_")]
        verdict["iae_target_met"] = bool(reductions) and min(reductions) >= TARGET_IAE_REDUCTION
        return verdict
    verdict["loop_p99_within_1ms"] = abs(p99 - results["nominal_period_ms"]) <= TARGET_P99_SLACK_MS
    reductions = [v for k, v in verdict.items() if k.startswith("iae_")]
    verdict["iae_target_met"] = bool(reductions) and min(reductions) >= TARGET_IAE_REDUCTION
    return verdict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--quick", action="store_true", help="a shorter pass (2 lines)")
    parser.add_argument("--personality", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument(
        "--realtime",
        type=int,
        default=20,
        metavar="PRIORITY",
        help="SCHED_FIFO priority of offboard, as on a companion computer (0: normal "
        "scheduling; refused without the privilege, which the record notes)",
    )
    parser.add_argument("--aipi-gains", type=Path, help="AIPI-SMC gain file (default: profile)")
    parser.add_argument("--pid-gains", type=Path, help="PID gain file (default: profile)")
    parser.add_argument("--record-dir", default=str(REPO / "records" / "benchmark"))
    parser.add_argument(
        "--in-process",
        action="store_true",
        help="fly the pass on the study's setpoint path (lockstep, no MAVLink)",
    )
    args = parser.parse_args()
    results = asyncio.run(main_async(args))
    results["targets"] = report_targets(results)
    for key, value in results["targets"].items():
        shown = f"{value:+.1%}" if isinstance(value, float) else str(value)
        print(f"  {key:<36} {shown}")
    if "loop_period_ms_p99" in results:
        print(f"  loop period p99 (worst run)          {results['loop_period_ms_p99']:.2f} ms")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
