"""What one flight tick costs: ``FlightTick.update``, and the edge's per-tick work.

``FlightTick.update`` is timed where the campaign drives it: one campaign run
(``vehicle_mock.study.campaign.run.simulate_run``; the sluggish windy corner: full
tank, mass under-estimated, heavy inertia, soft autopilot, 50 ms latency, 6 m/s
gusty wind, so the link-delay predictor is on) per controller, every call timed with
``time.perf_counter`` (wall) and ``time.thread_time`` (this thread's CPU: what another
process's work on a busy machine steals is left out). The field runs the same tick;
the edge adds, per tick, the telemetry decode (``TelemetryDecoder.handle`` of one
LOCAL_POSITION_NED and one ATTITUDE_QUATERNION, and ``state()``) and the record row
(``FlightRecorder.row``), timed here on their own.

``--save FILE`` keeps every tick's setpoint (quaternion, thrust, body rates) and
``--compare FILE`` checks them against such a file: the same commands, within
floating-point noise, before and after a change to the tick.

    python benchmarks/tick_cost.py [--json OUT.json] [--duration S]
        [--controllers aipi_smc pid pid_dob] [--save F.npz | --compare F.npz] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from offboard.app import tick as tick_module  # noqa: E402

CONTROLLERS = ("aipi_smc", "pid", "pid_dob")


def time_updates(controller: str, duration_s: float, profile: bool) -> dict[str, Any]:
    """One campaign run with every FlightTick.update timed; the setpoints it sent."""
    from vehicle_mock.study.campaign.grid import Cell, RunSpec
    from vehicle_mock.study.campaign.run import RunConfig, simulate_run

    cell = Cell(
        fill=1.0, mass_bias=-0.2, inertia_scale=1.3, attitude_gain=0.5, latency_s=0.05,
        wind_mps=6.0,
    )  # fmt: skip
    samples: list[float] = []
    cpu_samples: list[float] = []  # this thread's CPU time: preemption by other work excluded
    commands: list[np.ndarray] = []
    original = tick_module.FlightTick.update
    profiler = cProfile.Profile() if profile else None

    def timed(self: Any, inp: Any) -> Any:
        if profiler is not None:
            profiler.enable()
        start, cpu_start = time.perf_counter(), time.thread_time()
        out = original(self, inp)
        samples.append(time.perf_counter() - start)
        cpu_samples.append(time.thread_time() - cpu_start)
        if profiler is not None:
            profiler.disable()
        target = out.target
        if target is not None:
            rates = target.body_rate_frd_radps
            commands.append(
                np.concatenate(
                    [
                        np.asarray(target.q_frd_to_ned, dtype=float),
                        [float(target.thrust)],
                        np.full(3, np.nan) if rates is None else np.asarray(rates, dtype=float),
                    ]
                )
            )
        return out

    tick_module.FlightTick.update = timed  # type: ignore[method-assign]
    try:
        cpu0 = time.process_time()
        result, _ = simulate_run(RunSpec(controller, cell, 0), RunConfig(duration_s=duration_s))
        run_cpu_s = time.process_time() - cpu0
    finally:
        tick_module.FlightTick.update = original  # type: ignore[method-assign]
    if result.diverged:
        raise RuntimeError(f"{controller}: {result.diverged}")
    micro = np.array(samples[50:]) * 1e6  # the first ticks warm up
    cpu_micro = np.array(cpu_samples[50:]) * 1e6
    figures = {
        "ticks": len(samples),
        "cpu_median_us": float(np.median(cpu_micro)),
        "cpu_mean_us": float(np.mean(cpu_micro)),
        "median_us": float(np.median(micro)),
        "mean_us": float(np.mean(micro)),
        "p99_us": float(np.percentile(micro, 99)),
        "run_cpu_s": run_cpu_s,
    }
    if profiler is not None:
        print(f"--- {controller}: FlightTick.update under cProfile (tottime) ---")
        pstats.Stats(profiler).sort_stats("tottime").print_stats(25)
    return {"figures": figures, "commands": np.array(commands)}


def edge_costs(repeats: int = 20000) -> dict[str, float]:
    """Per tick at the edge: decoding the state's two messages and the record row."""
    from offboard.app.record import FlightRecorder
    from offboard.autopilot.telemetry import TelemetryDecoder
    from offboard.mavlink import mavlink_dialect as mav

    position = mav.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.5, -0.2, 0.1)
    attitude = mav.MAVLink_attitude_quaternion_message(
        1000, 0.99, 0.05, -0.03, 0.1, 0.01, -0.02, 0.03
    )
    decoder = TelemetryDecoder()
    start = time.perf_counter()
    for k in range(repeats):
        position.time_boot_ms = attitude.time_boot_ms = 1000 + 10 * k
        decoder.handle(position, k * 0.01)
        decoder.handle(attitude, k * 0.01)
        decoder.state()
    decode_us = (time.perf_counter() - start) / repeats * 1e6

    with tempfile.TemporaryDirectory() as folder:
        recorder = FlightRecorder(folder, "bench")
        values = {name: 1.0 for name in ("t_s", "x_m", "y_m", "z_m", "thrust_n", "q_sp_w")}
        values["phase"] = "mission"
        start = time.perf_counter()
        for _ in range(repeats):
            recorder.row(**values)
        row_us = (time.perf_counter() - start) / repeats * 1e6
        recorder.writer.close()
    return {"telemetry_decode_us": decode_us, "record_row_us": row_us}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    parser.add_argument("--save", type=Path, help="keep the setpoints here (.npz)")
    parser.add_argument("--compare", type=Path, help="compare the setpoints with this file")
    parser.add_argument("--profile", action="store_true", help="print a cProfile of update")
    args = parser.parse_args()

    results: dict[str, Any] = {"duration_s": args.duration, "controllers": {}}
    saved: dict[str, np.ndarray] = {}
    worst = 0.0
    reference = np.load(args.compare) if args.compare else None
    for controller in args.controllers:
        run = time_updates(controller, args.duration, args.profile)
        f = run["figures"]
        results["controllers"][controller] = f
        saved[controller] = run["commands"]
        line = (
            f"{controller:10s} FlightTick.update median {f['median_us']:6.1f} us (CPU "
            f"{f['cpu_median_us']:6.1f} us)  mean {f['mean_us']:6.1f} us (CPU "
            f"{f['cpu_mean_us']:6.1f})  p99 {f['p99_us']:7.1f} us  ({f['ticks']} ticks; run "
            f"{f['run_cpu_s']:.2f} CPU-s)"
        )
        if reference is not None:
            before = reference[controller]
            after = run["commands"]
            if before.shape != after.shape:
                raise SystemExit(f"{controller}: {before.shape} setpoints before, {after.shape}")
            diff = float(np.nanmax(np.abs(before - after))) if after.size else 0.0
            same_nan = bool(np.array_equal(np.isnan(before), np.isnan(after)))
            f["max_abs_setpoint_difference"] = diff
            worst = max(worst, diff if same_nan else np.inf)
            line += f"; setpoints vs {args.compare.name}: max |diff| {diff:.2e}"
        print(line, flush=True)
    edge = edge_costs()
    results["edge"] = edge
    print(
        f"edge: telemetry decode {edge['telemetry_decode_us']:.1f} us per tick "
        f"(position + attitude + state), record row {edge['record_row_us']:.1f} us",
        flush=True,
    )
    if args.save:
        np.savez(args.save, **saved)
        print(f"setpoints kept in {args.save}")
    if reference is not None:
        results["max_abs_setpoint_difference"] = worst
        print(f"setpoints: max |difference| against {args.compare}: {worst:.2e}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
