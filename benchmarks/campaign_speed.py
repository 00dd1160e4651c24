"""Campaign speed: CPU seconds of one representative campaign run per controller.

    python benchmarks/campaign_speed.py --json OUT.json [--cell 1] [--seed 0] [--repeat 1]

One run per controller (aipi_smc, pid, pid_dob, px4_cascade) on one quick-grid cell
(default: index 1, the windy, sluggish cell at a full tank; the one whose profile the
campaign-speed issue quotes), flown exactly as the campaign flies it
(``run_row``). Each run is timed twice:

- plain: CPU seconds (``time.process_time``) of ``run_row``; the real-time factor
  per core is the simulated seconds over those CPU seconds;
- split: the same run with a timer around each component (exclusive times, nested
  calls charged to the innermost component), to say where the time goes. The
  timers cost a little themselves: the split is given as fractions of the timed
  run, applied to the plain run's CPU seconds.

Components: ``offboard tick`` (offboard's FlightTick.update, the field's code);
``mock autopilot`` (the personality's outer loop, attitude P, rate PID);
``plant`` (allocation, stepping, state read-out); ``compiled rate ticks`` (the
stretches between events where the autopilot's loops, the mixer and the plant run in
one compiled call, :mod:`vehicle_mock.study.rate_kernels`); ``level sensor``; ``setup``
(scenario, profile, gains, autopilot and tick construction); ``metrics`` (the
spray metrics at the end); ``setpoint loop`` (everything else: the loop's own
bookkeeping, the trace, the delays). Numba compilation is excluded (a short
warm-up run per controller first).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vehicle_mock.study.campaign.grid import RunSpec, quick_grid  # noqa: E402
from vehicle_mock.study.campaign.run import (  # noqa: E402
    CONTROLLERS,
    DEFAULT_GAINS_DIR,
    DEFAULT_PROFILE,
    RunConfig,
    run_row,
)

SETPOINT_LOOP = "setpoint loop"
COMPILED = "compiled rate ticks"
COMPONENTS = (
    "offboard tick",
    "mock autopilot",
    "plant",
    COMPILED,
    "level sensor",
    SETPOINT_LOOP,
    "metrics",
    "setup",
)


def _targets() -> list[tuple[str, Any, str]]:
    """(component, owner, attribute) of every timed callable that exists here."""
    from offboard.app.tick import FlightTick
    from vehicle_mock.autopilot import cascade
    from vehicle_mock.autopilot.navigator import Navigator
    from vehicle_mock.plant.plant import QuadrotorPlant
    from vehicle_mock.study import setpoint_loop
    from vehicle_mock.study.campaign import run
    from vehicle_mock.study.sensing import LevelSensor

    wanted = [
        ("offboard tick", FlightTick, "update"),
        ("offboard tick", FlightTick, "start_airborne"),
        ("mock autopilot", Navigator, "external"),
        ("mock autopilot", cascade.AttitudeControl, "update"),
        ("mock autopilot", cascade.RateControl, "update"),
        ("mock autopilot", cascade.RateControl, "set_saturation"),
        ("plant", QuadrotorPlant, "step"),
        ("plant", QuadrotorPlant, "allocate"),
        ("plant", QuadrotorPlant, "set_liquid_mass_kg"),
        ("plant", QuadrotorPlant, "set_pump_flow_cmd_lpm"),
        ("plant", QuadrotorPlant, "_make_state"),
        ("plant", QuadrotorPlant, "read_inner"),
        (COMPILED, setpoint_loop, "_compiled_rate_ticks"),
        (COMPILED, setpoint_loop, "_compiled_position_ticks"),
        ("level sensor", LevelSensor, "read"),
        ("metrics", setpoint_loop, "setpoint_metrics"),
        ("metrics", run, "flat_metrics"),
        ("setup", run, "campaign_scenario"),
        ("setup", run, "flight_setup"),
        ("setup", run, "configure_autopilot"),
        ("setup", setpoint_loop, "make_plant"),
        ("setup", setpoint_loop, "build_autopilot"),
        ("setup", setpoint_loop, "build_flight_tick"),
        ("setup", setpoint_loop, "load_profile"),
    ]
    return [(c, owner, name) for c, owner, name in wanted if hasattr(owner, name)]


class _Split:
    """Exclusive wall time per component (a call's time less that of timed calls in it)."""

    def __init__(self) -> None:
        self.own: dict[str, float] = dict.fromkeys(COMPONENTS, 0.0)
        self._stack: list[list[float]] = []  # [start, time of timed children]

    def wrap(self, component: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock = time.perf_counter
        own, stack = self.own, self._stack

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            frame = [clock(), 0.0]
            stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                stack.pop()
                elapsed = clock() - frame[0]
                own[component] += elapsed - frame[1]
                if stack:
                    stack[-1][1] += elapsed

        return timed


@contextmanager
def _timed(split: _Split) -> Iterator[None]:
    patched = []
    for component, owner, name in _targets():
        original = owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name)
        if original is None:  # inherited: patch the attribute as looked up
            original = getattr(owner, name)
        patched.append((owner, name, original))
        setattr(owner, name, split.wrap(component, original))
    try:
        yield
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)


def measure(spec: RunSpec, config: RunConfig, repeat: int) -> dict[str, Any]:
    best = float("inf")
    row: dict[str, Any] = {}
    for _ in range(repeat):
        started = time.process_time()
        row = run_row(spec, config)
        best = min(best, time.process_time() - started)
    split = _Split()
    wall_start = time.perf_counter()
    with _timed(split):
        run_row(spec, config)
    timed_wall = time.perf_counter() - wall_start
    split.own[SETPOINT_LOOP] += timed_wall - sum(split.own.values())
    fractions = {k: max(v, 0.0) / timed_wall for k, v in split.own.items()}
    return {"cpu_s": best, "row": row, "fractions": fractions}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--cell", type=int, default=1, help="index into the quick grid")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1, help="plain runs each (best kept)")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    args = parser.parse_args(argv)

    cell = quick_grid()[args.cell]
    config = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=None)
    warm = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=0.5)
    cpu: dict[str, float] = {}
    split: dict[str, dict[str, float]] = {}
    rtf: dict[str, float] = {}
    sim_s = 0.0
    for controller in args.controllers:
        spec = RunSpec(controller, cell, args.seed)
        run_row(spec, warm)  # numba compile / cache load, imports
        result = measure(spec, config, args.repeat)
        from vehicle_mock.study.campaign.mission import campaign_scenario

        sim_s = campaign_scenario(cell, args.seed).duration_s
        cpu[controller] = round(result["cpu_s"], 3)
        rtf[controller] = round(sim_s / result["cpu_s"], 2)
        split[controller] = {
            k: round(f * result["cpu_s"], 3) for k, f in result["fractions"].items()
        }
        if result["row"].get("diverged"):
            print(f"warning: {controller} diverged on this cell", file=sys.stderr)
    total_cpu = sum(cpu.values())
    overall = len(cpu) * sim_s / total_cpu
    print(f"cell {cell.key}, seed {args.seed}, {sim_s:.1f} s simulated per run")
    header = f"{'component (CPU-s)':<20}" + "".join(f"{c:>13}" for c in cpu)
    print(header)
    for component in COMPONENTS:
        print(f"{component:<20}" + "".join(f"{split[c][component]:>13.3f}" for c in cpu))
    print(f"{'total':<20}" + "".join(f"{cpu[c]:>13.3f}" for c in cpu))
    print(f"{'real-time factor':<20}" + "".join(f"{rtf[c]:>13.1f}" for c in cpu))
    print(f"real_time_factor_per_core {overall:.1f} (target >= 50)")
    if args.json is not None:
        report = {
            "real_time_factor_per_core": round(overall, 2),
            "cpu_s_per_run": cpu,
            "real_time_factor_per_run": rtf,
            "cpu_s_by_component": split,
            "sim_s_per_run": sim_s,
            "cell": cell.key,
            "seed": args.seed,
            "target_real_time_factor_per_core": 50.0,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
