"""One firmware campaign run, in its own network namespace (the I/O edge of
:mod:`.firmware`).

``firmware_run_row(spec, config)`` is what the campaign's executors call (a
process-pool worker or a Dask worker): it starts ``python -m
vehicle_mock.study.campaign.firmware_run`` inside ``unshare -n`` with loopback up (or
directly when this process is already in a private namespace), which flies the
run with :func:`vehicle_mock.firmware.harness.fly_once` (``vehicle-mock --firmware`` with the cell's
options, then ``offboard`` with the generated profile) and writes the row as JSON.
Each run thus has a namespace of its own and a firmware instance id no other run
on the machine holds (:func:`claimed_instance`); nothing binds a port outside it.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import fcntl
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vehicle_mock.firmware.launch import run_in_own_group
from vehicle_mock.study.campaign.firmware import (
    OFFBOARD_CONTROLLER,
    FirmwareRunConfig,
    build_row,
    firmware_params,
    mass_dump_seen_s,
    offboard_profile,
    profile_text,
    record_metrics,
    vehicle_args,
)
from vehicle_mock.study.campaign.grid import Cell, RunSpec

REPO = Path(__file__).resolve().parents[3]
# wall time: a loaded 2-core machine ran flights at 0.2x real time (load average 15-19),
# where offboard's own 300 s ran out before a campaign field was flown
FLIGHT_TIMEOUT_S = 600.0
RUN_TIMEOUT_S = 1200.0


def namespace_prefix() -> list[str] | None:
    """The command prefix that gives a child its own network namespace; [] when this
    process already has one; None when neither is possible here."""
    from vehicle_mock.firmware.locate import isolated_network

    if isolated_network():
        return []
    unshare = shutil.which("unshare")
    if os.geteuid() != 0 or unshare is None:
        return None
    return [unshare, "-n", "sh", "-c", 'ip link set lo up && exec "$0" "$@"']


INSTANCES = range(10, 50)
LOCK_DIR = Path(tempfile.gettempdir())


@contextlib.contextmanager
def claimed_instance(lock_dir: Path = LOCK_DIR) -> Iterator[int]:
    """A firmware instance id no other run on this machine holds, for the run's length.

    PX4 keeps its server lock and socket in /tmp by instance id, outside any network
    namespace: two runs on one id collide whatever their namespaces. Each run holds
    an exclusive lock on ``fwc-instance-<id>.lock`` (released if the process dies).
    """
    for instance in INSTANCES:
        handle = open(lock_dir / f"fwc-instance-{instance}.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            yield instance
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError(
        f"every firmware instance id {INSTANCES.start}..{INSTANCES.stop - 1} is taken"
    )


def firmware_run_row(spec: RunSpec, config: FirmwareRunConfig) -> dict[str, Any]:
    """Fly one run on the firmware and return its row (an unfinished flight is a row too,
    ``completed`` False; a run that could not start at all raises)."""
    prefix = namespace_prefix()
    if prefix is None:
        raise RuntimeError(
            "the SITL firmware binds 0.0.0.0: run as root (each run enters 'unshare -n') "
            "or inside a private network namespace"
        )
    payload = {
        "autopilot": config.autopilot,
        "controller": spec.controller,
        "cell": spec.cell.key,
        "seed": spec.seed,
        "speedup": config.speedup,
    }
    with (
        claimed_instance() as instance,
        tempfile.TemporaryDirectory(prefix=f"fwc-{config.autopilot}-") as tmp,
    ):
        payload["instance"] = instance
        out = Path(tmp) / "row.json"
        argv = [
            *prefix,
            sys.executable,
            "-m",
            "vehicle_mock.study.campaign.firmware_run",
            "--spec",
            json.dumps(payload),
            "--work",
            tmp,
            "--out",
            str(out),
        ]
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.monotonic()
        returncode, output = run_in_own_group(argv, Path(tmp) / "run.log", RUN_TIMEOUT_S, REPO)
        wall = time.monotonic() - started
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if not out.exists():
            ended = "timed out" if returncode is None else f"exit {returncode}"
            raise RuntimeError(
                f"{config.autopilot}/{spec.controller} {spec.cell.key} seed {spec.seed}: "
                f"the run wrote no row ({ended} after {wall:.0f} s): {output[-1500:]}"
            )
        flight = json.loads(out.read_text())
    flight["wall_s"] = wall
    flight["cpu_s"] = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    return build_row(spec, config, flight["metrics"], flight)


def fly_spec(payload: dict[str, Any], work: Path) -> dict[str, Any]:
    """In the namespace: fly the run, compute its metrics (what the row is built from)."""
    from vehicle_mock.firmware.harness import fly_once

    autopilot = str(payload["autopilot"])
    controller = str(payload["controller"])
    cell = Cell.from_key(str(payload["cell"]))
    seed = int(payload["seed"])
    profile = work / f"{autopilot}-{controller}.toml"
    profile.write_text(profile_text(offboard_profile(autopilot, controller, cell)))
    extra = [f"--param={k}={v}" for k, v in firmware_params(autopilot, cell).items()]
    flight = fly_once(
        autopilot,
        profile,
        work,
        controller=OFFBOARD_CONTROLLER[controller],
        instance=int(payload["instance"]),
        speedup=float(payload["speedup"]),
        vehicle_args=[*vehicle_args(cell, seed), *extra],
        flight_timeout_s=FLIGHT_TIMEOUT_S,
    )
    completed = flight.outcome == "completed"
    rows: list[dict[str, str]] = []
    if flight.record_dir is not None and (flight.record_dir / "flight.csv").exists():
        with open(flight.record_dir / "flight.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    stats = flight.vehicle_stats
    events = stats.get("field_events") or []
    dump = next((t for t, text in events if str(text).startswith("dump")), None)
    gust = next((t for t, text in events if text == "gust"), None)
    result: dict[str, Any] = {
        "completed": completed,
        "outcome": flight.outcome,
        "reason": flight.summary.get("reason")
        or (flight.notes[-1] if flight.notes else None)
        or flight.offboard_output.strip()[-200:],
        "real_time_factor": stats.get("real_time_factor_flight"),
        "liquid_left_l": stats.get("liquid_volume_l"),
        "plant_dump_s": dump,
        "plant_gust_s": gust,
        "mass_dump_seen_s": mass_dump_seen_s(rows),
        "metrics": record_metrics(rows, completed=completed),
    }
    if not completed:
        result["log"] = flight.describe()[-4000:]
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicle_mock.study.campaign.firmware_run")
    parser.add_argument("--spec", required=True, help="the run, as JSON")
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    result = fly_spec(json.loads(args.spec), args.work)
    log = result.pop("log", None)
    keep_all = os.environ.get("SPRAYER_FWC_KEEP_DIR")
    if keep_all:  # every run's work folder (records, logs), for a look afterwards
        name = f"{time.strftime('%H%M%S')}-{os.getpid()}"
        shutil.copytree(args.work, Path(keep_all) / name, dirs_exist_ok=True)
    if log:
        (args.work / "failed-run.log").write_text(log)
        keep = os.environ.get("SPRAYER_FWC_FAILED_DIR")
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            name = f"{time.strftime('%H%M%S')}-{os.getpid()}.log"
            (Path(keep) / name).write_text(args.spec + "\n" + log)
    args.out.write_text(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
