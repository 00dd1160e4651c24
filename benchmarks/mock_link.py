"""Vehicle-mock link benchmark over loopback UDP (the mock runs as its own process).

Round trip: the wall time from sending a SET_ATTITUDE_TARGET to receiving the
ATTITUDE that reflects it, measured in the client.

* "Reflects it", precisely: the mock applies a setpoint at the first tick
  (``[sim] tick_s``, 2 ms) that starts after it was received, and logs, per
  SET_ATTITUDE_TARGET in order of arrival, the ``time_boot_ms`` at the *end* of that
  tick (``setpoint_applied_time_boot_ms`` in ``--stats-json``). The reflecting
  ATTITUDE is the first one whose ``time_boot_ms`` is at or after that stamp: the
  first attitude report computed from a state on which the setpoint has acted.
  The client pairs its i-th setpoint with the mock's i-th log entry (one client,
  loopback UDP, every setpoint counted) after the run, so an ATTITUDE already in
  flight when the setpoint was sent is never mistaken for the answer.
* Real time (the headline ``roundtrip_ms_p50`` / ``roundtrip_ms_p99``): as a
  low-latency client would, the benchmark first asks for ATTITUDE at the highest
  rate with SET_MESSAGE_INTERVAL (the mock serves up to one per tick, 500 Hz; its
  default onboard rate stays PX4's 100 Hz). Setpoints go out one at a time at a
  random phase against the tick grid, so the figure includes the wait for the
  next tick (0..2 ms) plus simulate -> send -> receive.
* Lockstep (``roundtrip_lockstep_ms_*``): the mock advances one lockstep period
  (10 ms sim) as soon as the setpoint arrives and publishes at once, so this is
  the bare receive -> simulate a period -> send path.

Sustained setpoint rate: setpoints at increasing rates for a few seconds each, in
real time; the highest rate with no setpoint lost and the simulation still on
real time (sim/wall within 2 %, no schedule overrun, no tick more than 20 ms late)
is ``sustained_setpoint_hz``. The machine is shared, so a rate gets up to three
attempts (a single descheduling of the mock by another process can make one tick
late); every attempt is in ``sustained_runs``.

Mock CPU: the mock process's CPU time / wall time (from /proc) while it hovers in
PX4 Hold after a take-off in real time, default onboard rates, no setpoints
(``mock_cpu_percent_idle_hover``), and during each sustained run.

    python benchmarks/mock_link.py [--json OUT.json] [--quick]

Targets: real-time round trip p99 < 5 ms, 1 kHz sustained.
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import json
import os
import random
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from offboard.mavlink import MavlinkEndpoint  # noqa: E402
from offboard.mavlink import mavlink_dialect as mav  # noqa: E402

TARGET_P99_MS = 5.0
TARGET_SUSTAINED_HZ = 1000.0
MAX_LAG_MS = 20.0
WARMUP = 50
ATTEMPTS = 3
CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def _setpoint(thrust: float = 0.3):
    return mav.MAVLink_set_attitude_target_message(
        0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, thrust
    )


def _command(command: int, *params: float):
    values = [*params] + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(1, 1, command, 0, *values)


async def _start_mock(port: int, workdir: Path, *extra: str, stats: Path | None = None):
    args = [
        sys.executable,
        "-m",
        "vehicle_mock.cli",
        "--autopilot",
        "px4",
        "--profile",
        "fast-test",
        "--no-default-links",
        "--onboard-link",
        f"udpout://127.0.0.1:{port}",
        "--params-file",
        str(workdir / "params.json"),
        "--quiet",
        *extra,
    ]
    if stats is not None:
        args += ["--stats-json", str(stats)]
    return await asyncio.create_subprocess_exec(*args, cwd=REPO)


async def _stop_mock(process) -> None:
    if process.returncode is None:
        process.send_signal(signal.SIGINT)
        try:
            await asyncio.wait_for(process.wait(), 10)
        except TimeoutError:
            process.kill()
            await process.wait()


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q / 100.0 * (len(ordered) - 1))))
    return ordered[index]


async def _request_attitude_at_max_rate(client: MavlinkEndpoint) -> None:
    # 1 ms asked; the mock grants its finest period, one tick
    acks = client.subscribe("COMMAND_ACK")
    client.send(_command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 1000.0))
    async with asyncio.timeout(5):
        while True:
            ack = await acks.get()
            if ack.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                if ack.result != mav.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"SET_MESSAGE_INTERVAL refused: {ack.result}")
                return


async def roundtrip(samples: int, lockstep: bool, workdir: Path) -> dict:
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=191)
    port = client.local_address[1]
    stats_path = workdir / f"roundtrip-{'lockstep' if lockstep else 'realtime'}.json"
    process = await _start_mock(
        port, workdir, *(["--lockstep"] if lockstep else []), stats=stats_path
    )
    arrivals: dict[int, float] = {}  # ATTITUDE time_boot_ms -> first arrival (perf_counter)
    sent_at: list[float] = []
    rng = random.Random(1)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=30)
        if not lockstep:
            await _request_attitude_at_max_rate(client)
        loop = asyncio.get_running_loop()
        newest_stamp = -1
        waiter: asyncio.Future | None = None
        wait_beyond = -1

        def on_attitude(msg) -> None:
            nonlocal newest_stamp
            now = time.perf_counter()
            arrivals.setdefault(msg.time_boot_ms, now)
            newest_stamp = max(newest_stamp, msg.time_boot_ms)
            if waiter is not None and not waiter.done() and msg.time_boot_ms > wait_beyond:
                waiter.set_result(None)

        client.add_handler(on_attitude, "ATTITUDE")
        await asyncio.sleep(0.3)  # the faster stream is flowing
        for _ in range(samples + WARMUP):
            # pace: wait for a fresh ATTITUDE after each send, so one setpoint is in
            # flight at a time (the exact pairing is done after the run)
            waiter = loop.create_future()
            wait_beyond = newest_stamp
            sent_at.append(time.perf_counter())
            client.send(_setpoint())
            await asyncio.wait_for(waiter, 2)
            if not lockstep:
                # let any in-flight ATTITUDE land, then a random phase against the tick grid
                await asyncio.sleep(0.003 + rng.uniform(0.0, 0.002))
        await asyncio.sleep(0.1)
    finally:
        await _stop_mock(process)
        await client.close()
    stats = json.loads(stats_path.read_text())
    applied = stats["setpoint_applied_time_boot_ms"]
    if stats["setpoints_received"] != len(sent_at) or len(applied) != len(sent_at):
        raise RuntimeError(
            f"mock saw {stats['setpoints_received']} setpoints (log {len(applied)}), "
            f"sent {len(sent_at)}"
        )
    stamps = sorted(arrivals)
    latencies = []
    missing = 0
    for i, (sent, applied_ms) in enumerate(zip(sent_at, applied, strict=True)):
        k = bisect.bisect_left(stamps, applied_ms)
        if k == len(stamps):
            missing += 1
            continue
        if i >= WARMUP:  # warm-up: caches, first lockstep entry
            latencies.append((arrivals[stamps[k]] - sent) * 1000.0)
    if missing:
        raise RuntimeError(f"{missing} setpoints never reflected in an ATTITUDE")
    return {
        "p50": statistics.median(latencies),
        "p90": _percentile(latencies, 90),
        "p99": _percentile(latencies, 99),
        "max": max(latencies),
        "samples": len(latencies),
        "tick_s": stats["tick_s"],
        "lockstep_period_s": stats["lockstep_period_s"],
    }


async def idle_hover_cpu(seconds: float, workdir: Path) -> dict:
    """CPU % of the mock hovering in Hold after a take-off (real time, default rates)."""
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=191)
    port = client.local_address[1]
    process = await _start_mock(port, workdir)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=30)
        await asyncio.sleep(1.5)  # fast-test: pre-arm passes after 1 s
        client.send(_command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, float("nan")))
        await asyncio.sleep(0.2)
        client.send(_command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        positions = client.subscribe("LOCAL_POSITION_NED")
        async with asyncio.timeout(30):  # climb to MIS_TAKEOFF_ALT, then Hold
            while True:
                msg = await positions.get()
                if -msg.z > 2.0 and abs(msg.vz) < 0.1:
                    break
        await asyncio.sleep(1.0)
        cpu0, wall0 = _cpu_s(process.pid), time.monotonic()
        await asyncio.sleep(seconds)
        cpu1, wall1 = _cpu_s(process.pid), time.monotonic()
        while not positions.empty():
            msg = positions.get_nowait()
        height_m = -msg.z
    finally:
        await _stop_mock(process)
        await client.close()
    return {"cpu_percent": 100.0 * (cpu1 - cpu0) / (wall1 - wall0), "height_m": height_m}


async def sustained(rate_hz: float, seconds: float, workdir: Path) -> dict:
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=191)
    port = client.local_address[1]
    stats_path = workdir / f"stats-{int(rate_hz)}.json"
    process = await _start_mock(port, workdir, stats=stats_path)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=30)
        await asyncio.sleep(0.5)
        loop = asyncio.get_running_loop()
        message = _setpoint()
        sent = 0
        cpu0 = _cpu_s(process.pid)
        start = loop.time()
        tick_s = 0.001
        ticks = round(seconds / tick_s)
        for k in range(1, ticks + 1):
            due = round(k * tick_s * rate_hz)  # drift-free: setpoints owed by now
            while sent < due:
                client.send(message)
                sent += 1
            delay = start + k * tick_s - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
        elapsed = loop.time() - start
        cpu_percent = 100.0 * (_cpu_s(process.pid) - cpu0) / elapsed
        await asyncio.sleep(0.3)
    finally:
        await _stop_mock(process)
        await client.close()
    stats = json.loads(stats_path.read_text())
    received = stats["setpoints_received"]
    max_lag_ms = stats["max_lag_s"] * 1000.0
    return {
        "rate_hz": rate_hz,
        "sent": sent,
        "received": received,
        "send_rate_hz": sent / elapsed,
        "realtime_factor": stats["realtime_factor"],
        "overruns": stats["overruns"],
        "max_lag_ms": max_lag_ms,
        "late_ticks": stats["late_steps"],
        "mock_cpu_percent": cpu_percent,
        "ok": received == sent
        and stats["overruns"] == 0
        and abs(stats["realtime_factor"] - 1) < 0.02
        and max_lag_ms <= MAX_LAG_MS,
    }


async def main_async(args) -> dict:
    # the machine may be shared: the tails depend on what else runs (see the load)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        samples = 300 if args.quick else 2000
        realtime = await roundtrip(samples, False, workdir)
        lockstep = await roundtrip(samples, True, workdir)
        hover = await idle_hover_cpu(3.0 if args.quick else 5.0, workdir)
        rates = [250, 1000, 4000] if args.quick else [250, 500, 1000, 2000, 4000, 8000]
        runs = []
        for rate in rates:
            for _attempt in range(ATTEMPTS):
                result = await sustained(rate, 2.0 if args.quick else 3.0, workdir)
                runs.append(result)
                print(
                    f"  {rate:6.0f} Hz: sent {result['sent']}, received {result['received']}, "
                    f"sim/wall {result['realtime_factor']:.3f}, "
                    f"max lag {result['max_lag_ms']:.1f} ms ({result['late_ticks']} ticks late), "
                    f"mock CPU {result['mock_cpu_percent']:.0f} %"
                    f" -> {'ok' if result['ok'] else 'FAIL'}"
                )
                if result["ok"]:
                    break
            if not result["ok"]:
                break
    passing = [r["rate_hz"] for r in runs if r["ok"]]
    return {
        "roundtrip_ms_p50": realtime["p50"],
        "roundtrip_ms_p99": realtime["p99"],
        "sustained_setpoint_hz": max(passing) if passing else 0.0,
        "roundtrip_ms_p90": realtime["p90"],
        "roundtrip_ms_max": realtime["max"],
        "roundtrip_samples": realtime["samples"],
        "roundtrip_lockstep_ms_p50": lockstep["p50"],
        "roundtrip_lockstep_ms_p99": lockstep["p99"],
        "roundtrip_lockstep_ms_p90": lockstep["p90"],
        "roundtrip_lockstep_ms_max": lockstep["max"],
        "roundtrip_lockstep_samples": lockstep["samples"],
        "tick_s": realtime["tick_s"],
        "lockstep_period_s": lockstep["lockstep_period_s"],
        "mock_cpu_percent_idle_hover": hover["cpu_percent"],
        "idle_hover_height_m": hover["height_m"],
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "cpu_count": os.cpu_count(),
        "sustained_runs": runs,
    }


def _verdict(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def print_table(result: dict) -> None:
    tick_ms = result["tick_s"] * 1000.0
    period_ms = result["lockstep_period_s"] * 1000.0
    rows = [
        (
            f"round trip, real time ({tick_ms:g} ms tick), p50",
            f"{result['roundtrip_ms_p50']:.2f} ms",
            "",
            "",
        ),
        (
            f"round trip, real time ({tick_ms:g} ms tick), p99",
            f"{result['roundtrip_ms_p99']:.2f} ms",
            f"< {TARGET_P99_MS:g} ms",
            _verdict(result["roundtrip_ms_p99"] < TARGET_P99_MS),
        ),
        (
            f"round trip, lockstep ({period_ms:g} ms period), p50",
            f"{result['roundtrip_lockstep_ms_p50']:.2f} ms",
            "",
            "",
        ),
        (
            f"round trip, lockstep ({period_ms:g} ms period), p99",
            f"{result['roundtrip_lockstep_ms_p99']:.2f} ms",
            f"< {TARGET_P99_MS:g} ms",
            _verdict(result["roundtrip_lockstep_ms_p99"] < TARGET_P99_MS),
        ),
        (
            "sustained setpoint rate (real time)",
            f"{result['sustained_setpoint_hz']:.0f} Hz",
            f">= {TARGET_SUSTAINED_HZ:g} Hz",
            _verdict(result["sustained_setpoint_hz"] >= TARGET_SUSTAINED_HZ),
        ),
        (
            "mock CPU, idle hover (real time)",
            f"{result['mock_cpu_percent_idle_hover']:.1f} %",
            "",
            "",
        ),
    ]
    width = max(len(row[0]) for row in rows)
    load = result["load_average_1min"]
    print(
        f"(load average {load[0]:.1f} -> {load[1]:.1f} on {result['cpu_count']} CPUs; "
        "the p99 tails grow with it)"
    )
    print(f"{'figure':<{width}}  {'measured':>10}  {'target':>10}")
    for name, measured, target, verdict in rows:
        print(f"{name:<{width}}  {measured:>10}  {target:>10}  {verdict}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--quick", action="store_true", help="fewer samples and rates")
    args = parser.parse_args()
    result = asyncio.run(main_async(args))
    print_table(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
