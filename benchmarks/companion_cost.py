"""What ``offboard`` costs a companion computer: CPU, memory and loop period at 100 Hz.

The mock (``vehicle-mock``, PX4 personality, real time, its own process, as
``scripts/fly --real-time`` starts it) stands in for the autopilot; ``offboard``
flies the sim-px4 spray pass against it on the wall clock at 100 Hz, in a process
of its own, three times:

* unconstrained (budget ``1.0``);
* confined to 50 % and 25 % of one core (budgets ``0.5``, ``0.25``): a CPU cgroup
  with a 10 ms period and a 5 ms / 2.5 ms quota (cgroup v2 ``cpu.max``; on a cgroup
  v1 host ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us``, and for a SCHED_FIFO process,
  which the CFS quota does not limit, the same budget as ``cpu.rt_runtime_us`` /
  ``cpu.rt_period_us``). The process joins the cgroup before it executes Python,
  so every thread it starts is confined. A Raspberry Pi 4 core is roughly a quarter
  of this machine's.

The flight process is ``offboard``'s own ``Flight`` (what ``offboard --connect ...``
runs after parsing its command line) with one addition: it takes its CPU time
(``getrusage``, user + system, all threads) and wall time around the control loop
(pre-stream, arming, take-off, the pass, landing; not the imports, the kernel
compilation, the pre-flight checks or the report), and its resident memory
(``VmHWM``, the high-water mark, and ``VmRSS``) at the loop's end. The process's
whole-life CPU and peak RSS (``wait4``; the peak includes drawing report.png) are
reported beside them.

Scheduling (``--sched``): ``fifo`` (default) gives offboard SCHED_FIFO priority 20 as
the field profiles do (``control.realtime_priority``), ``normal`` leaves it to the
default scheduler, ``both`` runs each budget both ways. The mock runs SCHED_FIFO
(it stands in for an autopilot with its own processor) where allowed.

    python benchmarks/companion_cost.py [--json OUT.json] [--sched fifo|normal|both]
        [--repeat N] [--budgets 1.0 0.5 0.25]

Writes ``{"cpu_fraction": x, "rss_mb": m, "period_p99_ms": {"1.0": a, "0.5": b,
"0.25": c}, ...}`` (the headline scheduling; with ``--repeat`` the median over the
repeats, every run kept under ``runs``). Targets (issue 25): under 10 % of one core
at 100 Hz, loop period p99 within 11 ms at a 25 % quota.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import resource
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CGROUP_PERIOD_US = 10_000
PRIORITY = 20
TARGET_CPU_FRACTION = 0.10
TARGET_P99_AT_QUARTER_MS = 11.0
# the pass: 3 lines of 30 m at 4 m/s (about 35 s of the pass; ~50 s of loop with the
# pre-stream, take-off and landing)
PASS = {
    "width_m": 10.0,
    "length_m": 30.0,
    "line_spacing_m": 5.0,
    "speed_mps": 4.0,
    "altitude_m": 3.0,
    "hold_s": 2.0,
}


# --- the confinement ------------------------------------------------------------------


class Cgroup:
    """One CPU cgroup with ``budget`` of one core per 10 ms (v2 or v1)."""

    def __init__(self, name: str, budget: float) -> None:
        quota_us = round(budget * CGROUP_PERIOD_US)
        v2 = Path("/sys/fs/cgroup")
        controllers = v2 / "cgroup.controllers"
        self.version: str
        if controllers.is_file() and "cpu" in controllers.read_text().split():
            self.version = "v2"
            self.path = v2 / name
            self.path.mkdir(exist_ok=True)
            (self.path / "cpu.max").write_text(f"{quota_us} {CGROUP_PERIOD_US}")
            self.procs = self.path / "cgroup.procs"
            self.settings = {"cpu.max": f"{quota_us} {CGROUP_PERIOD_US}"}
            return
        v1 = Path("/sys/fs/cgroup/cpu")
        if not (v1 / "cpu.cfs_quota_us").is_file():
            raise OSError("no writable CPU cgroup (neither v2 cpu.max nor v1 cpu)")
        self.version = "v1"
        self.path = v1 / name
        self.path.mkdir(exist_ok=True)
        self.settings = {
            "cpu.cfs_period_us": str(CGROUP_PERIOD_US),
            "cpu.cfs_quota_us": str(quota_us),
            # a SCHED_FIFO thread is not limited by the CFS quota but by the RT budget
            # (and cannot join a group whose RT budget is 0)
            "cpu.rt_period_us": str(CGROUP_PERIOD_US),
            "cpu.rt_runtime_us": str(quota_us),
        }
        for key, value in self.settings.items():
            if (self.path / key).exists():
                (self.path / key).write_text(value)
        self.procs = self.path / "cgroup.procs"

    def join(self) -> None:
        """Move the calling process into the group (a child's preexec_fn)."""
        self.procs.write_text(str(os.getpid()))

    def throttled(self) -> dict[str, int]:
        stat = self.path / "cpu.stat"
        if not stat.is_file():
            return {}
        return {k: int(v) for k, v in (line.split() for line in stat.read_text().splitlines())}

    def remove(self) -> None:
        for _ in range(50):
            try:
                self.path.rmdir()
                return
            except OSError:
                time.sleep(0.1)


# --- the flight process ---------------------------------------------------------------


def _status_kb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1])
    return float("nan")


def _thread_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) of each thread of this process, by name."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        key = f"{name}/{task.name}"
        out[key] = (int(fields[11]) + int(fields[12])) / tick
    return out


def child(args: argparse.Namespace) -> int:
    """The flight process: offboard's Flight, metered around its control loop."""
    import asyncio
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from offboard.app.flight import Flight, FlightOptions, Outcome
    from offboard.profile import load_profile

    meter: dict[str, Any] = {}

    class MeteredFlight(Flight):
        async def _control_loop(self, session, driver, tick):  # type: ignore[no-untyped-def]
            wall0 = time.monotonic()
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            threads0 = _thread_cpu_s()
            profiler = cProfile.Profile() if args.profile_out else None
            if profiler is not None:
                profiler.enable()
            try:
                return await super()._control_loop(session, driver, tick)
            finally:
                if profiler is not None:
                    profiler.disable()
                    profiler.dump_stats(args.profile_out)
                r1 = resource.getrusage(resource.RUSAGE_SELF)
                meter["loop_wall_s"] = time.monotonic() - wall0
                meter["loop_user_s"] = r1.ru_utime - r0.ru_utime
                meter["loop_sys_s"] = r1.ru_stime - r0.ru_stime
                meter["loop_vcsw"] = r1.ru_nvcsw - r0.ru_nvcsw
                meter["loop_ivcsw"] = r1.ru_nivcsw - r0.ru_nivcsw
                threads1 = _thread_cpu_s()
                meter["loop_thread_cpu_s"] = {
                    k: round(v - threads0.get(k, 0.0), 2) for k, v in threads1.items()
                }
                meter["vm_hwm_mb"] = _status_kb("VmHWM") / 1024.0
                meter["vm_rss_mb"] = _status_kb("VmRSS") / 1024.0
                policy = os.sched_getscheduler(0)
                meter["scheduling"] = "SCHED_FIFO" if policy == os.SCHED_FIFO else "normal"

    profile = load_profile(REPO / "configs" / "sim-px4")
    control = profile.control.model_copy(update={"realtime_priority": args.priority})
    mission = profile.mission.model_copy(
        update={
            "kind": "spray_pass",
            "spray_pass": profile.mission.spray_pass.model_copy(update=PASS),
        }
    )
    profile = profile.model_copy(update={"control": control, "mission": mission})
    options = FlightOptions(
        connect_url=f"udpin://127.0.0.1:{args.port}",
        clock="wall",
        record_dir=Path(args.record_dir),
        console=False,
    )
    flight = MeteredFlight(profile, options)
    flight.compile_kernels()
    result = asyncio.run(flight.run())
    timing = result.summary.get("timing", {})
    payload = {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "completed": result.outcome is Outcome.COMPLETED,
        "timing": timing,
        "record": str(result.record_dir),
        **meter,
    }
    Path(args.out).write_text(json.dumps(payload, indent=2))
    return 0 if result.outcome is Outcome.COMPLETED else 1


# --- the parent -----------------------------------------------------------------------


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_mock(port: int, state_dir: Path) -> subprocess.Popen[bytes]:
    command = [
        sys.executable, "-m", "vehicle_mock.cli", "--autopilot", "px4",
        "--profile", str(REPO / "configs" / "mock" / "fast-test"),
        "--no-default-links", "--onboard-link", f"udpout://127.0.0.1:{port}",
        "--params-file", str(state_dir / "params.json"), "--wipe-params", "--quiet",
    ]  # fmt: skip
    mock = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL)
    try:
        os.sched_setscheduler(mock.pid, os.SCHED_FIFO, os.sched_param(PRIORITY))
    except (AttributeError, OSError) as exc:
        print(f"  (the mock keeps normal scheduling: {exc})", flush=True)
    return mock


def fly_once(
    budget: float, sched: str, record_dir: Path, timeout_s: float, profile_out: Path | None = None
) -> dict[str, Any]:
    port = free_udp_port()
    group: Cgroup | None = None
    confinement = "none"
    if budget < 1.0:
        try:
            group = Cgroup(f"companion-cost-{os.getpid()}-{int(budget * 100)}", budget)
            confinement = f"cgroup {group.version} " + ", ".join(
                f"{k}={v}" for k, v in group.settings.items()
            )
        except OSError as exc:
            raise SystemExit(
                f"companion_cost: cannot confine to {budget:.0%} of a core: {exc}"
            ) from None
    with tempfile.TemporaryDirectory(prefix="companion-cost-") as state:
        out = Path(state) / "child.json"
        mock = start_mock(port, Path(state))
        command = [
            sys.executable, str(Path(__file__).resolve()), "--child", "--port", str(port),
            "--out", str(out), "--record-dir", str(record_dir),
            "--priority", str(PRIORITY if sched == "fifo" else 0),
            *(["--profile-out", str(profile_out)] if profile_out is not None else []),
        ]  # fmt: skip
        wall0 = time.monotonic()
        proc = subprocess.Popen(
            command, cwd=REPO, preexec_fn=group.join if group is not None else None
        )
        try:
            deadline = time.monotonic() + timeout_s
            status, usage = 0, None
            while True:
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    break
                if time.monotonic() > deadline:
                    proc.kill()
                    pid, status, usage = os.wait4(proc.pid, 0)
                    break
                time.sleep(0.2)
            proc.returncode = os.waitstatus_to_exitcode(status)
            wall_s = time.monotonic() - wall0
        finally:
            mock.terminate()
            try:
                mock.wait(timeout=10)
            except subprocess.TimeoutExpired:
                mock.kill()
                mock.wait()
        throttled = group.throttled() if group is not None else {}
        if group is not None:
            group.remove()
        if not out.is_file():
            raise RuntimeError(f"the flight process wrote nothing (exit {proc.returncode})")
        run = json.loads(out.read_text())
    loop_cpu = run["loop_user_s"] + run["loop_sys_s"]
    run.update(
        budget=budget,
        sched=sched,
        confinement=confinement,
        cpu_fraction=loop_cpu / run["loop_wall_s"],
        process_cpu_s=usage.ru_utime + usage.ru_stime,
        process_wall_s=wall_s,
        process_peak_rss_mb=usage.ru_maxrss / 1024.0,
        cgroup_stat=throttled,
    )
    return run


def summarise(runs: list[dict[str, Any]], sched: str) -> dict[str, Any]:
    mine = [r for r in runs if r["sched"] == sched]
    unconstrained = [r for r in mine if r["budget"] == 1.0]
    budgets = sorted({r["budget"] for r in mine}, reverse=True)
    p99 = {
        f"{b:g}" if b != 1.0 else "1.0": statistics.median(
            r["timing"]["period_ms_p99"] for r in mine if r["budget"] == b
        )
        for b in budgets
    }
    out: dict[str, Any] = {"period_p99_ms": p99}
    if unconstrained:
        out["cpu_fraction"] = statistics.median(r["cpu_fraction"] for r in unconstrained)
        out["rss_mb"] = statistics.median(r["vm_hwm_mb"] for r in unconstrained)
        out["rss_peak_with_report_mb"] = statistics.median(
            r["process_peak_rss_mb"] for r in unconstrained
        )
    out["all_completed"] = all(r["completed"] for r in mine)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--sched", choices=("fifo", "normal", "both"), default="fifo")
    parser.add_argument("--budgets", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--record-dir", type=Path, default=None)
    parser.add_argument("--timeout", type=float, default=240.0, help="per flight, s")
    parser.add_argument(
        "--profile-out",
        type=Path,
        help="cProfile the control loop of the (first) flight into this file (slows it)",
    )
    # the flight process
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--priority", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args)

    scheds = ("fifo", "normal") if args.sched == "both" else (args.sched,)
    record_root = args.record_dir or Path(tempfile.mkdtemp(prefix="companion-cost-records-"))
    runs: list[dict[str, Any]] = []
    for repeat in range(args.repeat):
        for sched in scheds:
            for budget in args.budgets:
                print(f"flying: budget {budget:.0%} of a core, {sched} scheduling ...", flush=True)
                profile_out = args.profile_out if not runs else None
                run = fly_once(budget, sched, record_root, args.timeout, profile_out)
                run["repeat"] = repeat
                runs.append(run)
                t = run["timing"]
                print(
                    f"  {run['outcome']}: loop {run['loop_wall_s']:.1f} s, CPU "
                    f"{run['cpu_fraction']:.1%} of a core (user {run['loop_user_s']:.2f} s + "
                    f"sys {run['loop_sys_s']:.2f} s), RSS {run['vm_hwm_mb']:.0f} MB; period "
                    f"p50 {t['period_ms_p50']:.2f} p99 {t['period_ms_p99']:.2f} max "
                    f"{t['period_ms_max']:.2f} ms, overruns {t['overruns']}, "
                    f"{run['scheduling']}; {run['confinement']}",
                    flush=True,
                )
    if args.record_dir is None:
        shutil.rmtree(record_root, ignore_errors=True)
    headline = summarise(runs, scheds[0])
    results: dict[str, Any] = {
        **headline,
        "sched": scheds[0],
        "nominal_period_ms": 10.0,
        "repeats": args.repeat,
        "load_average": os.getloadavg(),
        "targets": {
            "cpu_fraction_below": TARGET_CPU_FRACTION,
            "cpu_met": headline.get("cpu_fraction", 1.0) < TARGET_CPU_FRACTION,
            "period_p99_at_0.25_within_ms": TARGET_P99_AT_QUARTER_MS,
            "p99_met": headline["period_p99_ms"].get("0.25", 99.0) <= TARGET_P99_AT_QUARTER_MS,
        },
        "runs": runs,
    }
    if len(scheds) > 1:
        results["by_sched"] = {s: summarise(runs, s) for s in scheds}
    for sched in scheds:
        s = summarise(runs, sched)
        p99 = ", ".join(f"{k}: {v:.2f} ms" for k, v in s["period_p99_ms"].items())
        cpu = s.get("cpu_fraction")
        print(
            f"{sched}: CPU {'-' if cpu is None else f'{cpu:.1%}'} of a core at 100 Hz "
            f"(target < {TARGET_CPU_FRACTION:.0%}), RSS {s.get('rss_mb', float('nan')):.0f} MB; "
            f"period p99 by budget {p99} (target at 0.25: <= {TARGET_P99_AT_QUARTER_MS} ms)"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
