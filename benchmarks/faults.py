"""Fault probes against the vehicle mock in lockstep: does each fault leave the vehicle
handed back (or the flight completed) and the record intact?

Each probe flies (or exercises) the offboard process in-process against the mock
(``configs/mock/fast-test``, lockstep) with one fault: spoofers and floods on other
ports, a lossy and slow link (a UDP relay), lost COMMAND_ACKs at hand-back, a disk
that fills up, SIGHUP and a double Ctrl-C, hostile MQTT payloads, broken profiles;
and the vehicle failing under the flight (GPS loss, battery low / critical, RC loss,
the autopilot's fence, a motor cut in the plant), injected mid-pass the way each
stack takes it (tests/offboard/faults/vehicle.py): the last setpoint and the pump
off within 0.5 s of the injection, never re-engaged, the class's outcome.

    python benchmarks/faults.py [--json OUT.json] [--only NAME ...]

Writes ``{"probes": {name: {"held": bool, "detail": str}}, "held": N, "total": M}``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from offboard.app.flight import Flight, FlightOptions, Outcome  # noqa: E402
from offboard.configuration import ConfigError, validate_config  # noqa: E402
from offboard.mavlink import MavlinkEndpoint, SigningConfig, TlogWriter  # noqa: E402
from offboard.mavlink import mavlink_dialect as mav  # noqa: E402
from offboard.profile import HoverMission, MqttConfig, Profile  # noqa: E402
from offboard.tank.mqtt import MqttTankSource  # noqa: E402
from tests.offboard.faults.disk import FullDisk  # noqa: E402
from tests.offboard.faults.relay import UdpRelay  # noqa: E402
from tests.offboard.faults.test_inputs import BROKEN, _sim_dict, _with  # noqa: E402
from tests.offboard.faults.vehicle import (  # noqa: E402
    ardupilot_battery_low,
    fence_breach,
    motor_cut,
    px4_battery_off,
    px4_gps_loss,
    sag_to,
    set_param,
    vehicle_fault_flight,
)
from tests.offboard.faulty_endpoint import FaultInjector  # noqa: E402
from tests.offboard.mock_harness import (  # noqa: E402
    SHORT_PASS,
    free_udp_port,
    running_mock,
    sim_profile,
    wait_for,
)

Probe = Callable[[Path], Awaitable[tuple[bool, str]]]
PROBES: dict[str, Probe] = {}
HOVER = HoverMission(position_enu_m=(0.0, 0.0, 1.5), duration_s=3.0)


def probe(fn: Probe) -> Probe:
    PROBES[fn.__name__] = fn
    return fn


def _options(tmp: Path, url: str, **kw) -> FlightOptions:
    base = {"install_signal_handlers": False}
    base.update(kw)
    return FlightOptions(
        clock="vehicle", record_dir=tmp / "records", console=False, connect_url=url, **base
    )


def _pass_profile() -> Profile:
    return sim_profile("px4", mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})


def _hover_profile() -> Profile:
    return sim_profile("px4", mission={"kind": "hover", "hover": HOVER})


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _hand_back_event(result) -> str:
    events = [e["text"] for e in result.summary.get("events", []) if e["kind"] == "hand_back"]
    return events[0] if events else "none"


@probe
async def malformed_flood_mid_flight(tmp: Path) -> tuple[bool, str]:
    profile = _hover_profile()
    async with running_mock("px4", tmp) as (_vehicle, _runner, url):
        flight = Flight(profile, _options(tmp, url))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 2.0, timeout_s=90.0)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 0
        try:
            while not task.done() and sent < 20_000:
                for _ in range(200):
                    raw.sendto(os.urandom(60), ("127.0.0.1", _port(url)))
                    sent += 1
                await asyncio.sleep(0.01)
        finally:
            raw.close()
        result = await task
    link = result.summary.get("link", {})
    rms = result.summary.get("tracking", {}).get("rms_pos_m", math.nan)
    held = result.outcome is Outcome.COMPLETED and rms < 0.3 and link.get("malformed", 0) > 0
    return (
        held,
        f"{result.outcome.value} ({result.reason}); {sent} junk datagrams, "
        f"{link.get('malformed')} counted; rms {rms:.3f} m",
    )


@probe
async def spoofed_heartbeats_and_positions(tmp: Path) -> tuple[bool, str]:
    profile = _hover_profile()
    async with running_mock("px4", tmp) as (vehicle, _runner, url):
        flight = Flight(profile, _options(tmp, url))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 1.0, timeout_s=90.0)
        spoofer = await MavlinkEndpoint.open(
            f"udpout:127.0.0.1:{_port(url)}", source_system=1, source_component=1
        )
        stolen = spoofer.subscribe("SET_ATTITUDE_TARGET", "COMMAND_LONG")
        try:
            while not task.done():
                for _ in range(10):
                    spoofer.send(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
                    spoofer.send(
                        mav.MAVLink_local_position_ned_message(
                            int(vehicle.t_s * 1000) + 5, 8.0, 8.0, -2.0, 0, 0, 0
                        )
                    )
                await asyncio.sleep(0.01)
            result = await task
            stolen_n = stolen.qsize()
        finally:
            await spoofer.close()
    link = result.summary.get("link", {})
    rms = result.summary.get("tracking", {}).get("rms_pos_m", math.nan)
    held = (
        result.outcome is Outcome.COMPLETED
        and stolen_n == 0
        and link.get("peer_changes", 1) == 0
        and rms < 0.3
    )
    return held, (
        f"{result.outcome.value}; {link.get('foreign_frames')} spoofed frames ignored, "
        f"{stolen_n} setpoints/commands to the spoofer, rms {rms:.3f} m"
    )


@probe
async def signed_replay_from_a_new_port(tmp: Path) -> tuple[bool, str]:
    key = bytes(range(32))
    server = await MavlinkEndpoint.open(
        "udpin:127.0.0.1:0", source_system=1, source_component=191, signing=SigningConfig(key)
    )
    port = server.local_address[1]
    vehicle = await MavlinkEndpoint.open(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
        signing=SigningConfig(key, link_id=1),
    )  # fmt: skip
    captured: list[bytes] = []
    write = vehicle._fixed_peer.write

    def tap(frame: bytes) -> None:
        captured.append(bytes(frame))
        write(frame)

    vehicle._fixed_peer.write = tap
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.send(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
        await server.recv_match("HEARTBEAT", timeout_s=5)
        old = list(captured)
        before = server.stats.received
        for frame in old:
            raw.sendto(frame, ("127.0.0.1", port))
        vehicle.send(mav.MAVLink_system_time_message(0, 7))
        await server.recv_match("SYSTEM_TIME", timeout_s=5)
        accepted = server.stats.received - before - 1
    finally:
        raw.close()
        await vehicle.close()
        await server.close()
    return (
        accepted == 0,
        f"{len(old)} replayed, {accepted} accepted, {server.stats.bad_signature} rejected",
    )


@probe
async def lost_acks_at_hand_back(tmp: Path) -> tuple[bool, str]:
    profile = _pass_profile()
    async with running_mock("px4", tmp) as (vehicle, _runner, url):
        faults = FaultInjector()
        flight = Flight(profile, _options(tmp, url), open_endpoint=faults.open)
        faults.drop({"COMMAND_ACK"}, when=lambda: flight.flight_time_s > 4.0)
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 5.0, timeout_s=90.0)
        flight.request_stop("signal SIGINT")
        result = await task
        mode = vehicle.ap.mode.name
    held = result.outcome is Outcome.HANDED_BACK and mode == "AUTO.LOITER"
    return (
        held,
        f"{result.outcome.value}; {faults.dropped} ACKs lost; vehicle in {mode}; "
        f"{_hand_back_event(result)}",
    )


async def _relay_flight(tmp: Path, profile: Profile, **impairment) -> tuple:
    companion_port = free_udp_port()
    relay = await UdpRelay.open(companion_port)
    try:
        async with running_mock("px4", tmp, port=relay.vehicle_port) as (vehicle, _r, _u):
            flight = Flight(profile, _options(tmp, f"udpin://127.0.0.1:{companion_port}"))
            task = asyncio.create_task(flight.run())
            await wait_for(lambda: flight.flight_time_s > 3.0, timeout_s=120.0)
            started = time.monotonic()
            relay.impair(**impairment)
            result = await asyncio.wait_for(task, 300.0)
            took_s = time.monotonic() - started
            relay.impair()
            await asyncio.sleep(0.5)
            mode = vehicle.ap.mode.name
    finally:
        relay.close()
    return result, took_s, mode, relay


@probe
async def link_30_percent_loss_100_ms(tmp: Path) -> tuple[bool, str]:
    result, took_s, mode, _relay = await _relay_flight(tmp, _pass_profile(), drop=0.3, delay_s=0.1)
    held = (
        result.outcome is Outcome.HANDED_BACK
        and result.reason.startswith("link degraded")
        and took_s < 15.0
    )
    return held, f"{result.outcome.value} after {took_s:.1f} s wall: {result.reason}; {mode}"


@probe
async def link_10_percent_loss_20_ms(tmp: Path) -> tuple[bool, str]:
    result, _took_s, _mode, relay = await _relay_flight(
        tmp, _hover_profile(), drop=0.1, delay_s=0.02
    )
    rms = result.summary.get("tracking", {}).get("rms_pos_m", math.nan)
    held = result.outcome is Outcome.COMPLETED
    return held, f"{result.outcome.value}: {result.reason}; rms {rms:.3f} m; {relay.dropped} lost"


@probe
async def disk_full_mid_flight(tmp: Path) -> tuple[bool, str]:
    csv_disk = FullDisk(150_000)
    tlog_disk = FullDisk(200_000, fail=("flight.tlog",))

    async def open_endpoint(url, **kwargs):
        path = kwargs.pop("tlog")
        kwargs["tlog"] = None if path is None else TlogWriter(path, opener=tlog_disk)
        return await MavlinkEndpoint.open(url, **kwargs)

    async with running_mock("px4", tmp) as (_vehicle, _runner, url):
        flight = Flight(
            _hover_profile(), _options(tmp, url), open_endpoint=open_endpoint,
            open_record_file=csv_disk,
        )  # fmt: skip
        result = await flight.run()
    summary_ok = (result.record_dir / "summary.json").is_file()
    held = (
        result.outcome is Outcome.COMPLETED
        and summary_ok
        and result.exit_code == 6
        and csv_disk.errors > 0
    )
    return (
        held,
        f"{result.outcome.value}, exit {result.exit_code}; {'; '.join(result.record_problems)}",
    )


@probe
async def sighup_then_double_ctrl_c(tmp: Path) -> tuple[bool, str]:
    async with running_mock("px4", tmp) as (vehicle, _runner, url):
        flight = Flight(_pass_profile(), _options(tmp, url, install_signal_handlers=True))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 4.0, timeout_s=90.0)
        for sig in (signal.SIGHUP, signal.SIGINT, signal.SIGINT):
            os.kill(os.getpid(), sig)
            await asyncio.sleep(0)
        result = await task
        await wait_for(lambda: vehicle.ap.mode.name == "AUTO.LOITER", timeout_s=10.0)
    report = result.record_dir is not None and (result.record_dir / "report.png").is_file()
    held = result.outcome is Outcome.HANDED_BACK and report and result.exit_code == 4
    return (
        held,
        f"{result.outcome.value}, exit {result.exit_code}; "
        f"report.png {'written' if report else 'missing'}",
    )


@probe
async def sigterm_and_sigquit(tmp: Path) -> tuple[bool, str]:
    async with running_mock("px4", tmp) as (vehicle, _runner, url):
        flight = Flight(_pass_profile(), _options(tmp, url, install_signal_handlers=True))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 4.0, timeout_s=90.0)
        os.kill(os.getpid(), signal.SIGQUIT)
        await asyncio.sleep(0)
        os.kill(os.getpid(), signal.SIGTERM)
        result = await task
        await wait_for(lambda: vehicle.ap.mode.name == "AUTO.LOITER", timeout_s=10.0)
    held = result.outcome is Outcome.HANDED_BACK and "SIGQUIT" in result.reason
    return held, f"{result.outcome.value}: {result.reason}"


@probe
async def unwritable_record_folder(tmp: Path) -> tuple[bool, str]:
    blocker = tmp / "blocker"
    blocker.write_text("")
    options = _options(tmp, "udpin://127.0.0.1:9")
    options.record_dir = blocker / "records"
    result = await Flight(_hover_profile(), options).run()
    return (
        result.outcome is Outcome.REFUSED and result.exit_code == 3,
        f"exit {result.exit_code}: {result.reason}",
    )


@probe
async def hostile_mqtt_payloads(tmp: Path) -> tuple[bool, str]:
    got: list = []
    source = MqttTankSource(MqttConfig(), lambda *r: got.append(r))
    hostile = [
        b"9" * 400,
        b'{"liquid_volume_l": ' + b"9" * 5000 + b"}",
        b"[" * 100_000,
        b'{"liquid_volume_l": NaN}',
        b'{"liquid_volume_l": 3, "t": 1e300}',
    ] * 2000
    for raw in hostile:
        source._handle(raw)
    source._handle(b'{"liquid_volume_l": 4.0}')
    held = source.bad_payloads == len(hostile) and len(got) == 1 and source._warn.emitted <= 2
    return (
        held,
        f"{source.bad_payloads} rejected, source alive, {source._warn.emitted} warning lines",
    )


@probe
async def broken_profiles(tmp: Path) -> tuple[bool, str]:
    wrong = []
    for dotted, value, field in BROKEN:
        try:
            validate_config(Profile, _with(_sim_dict(), dotted, value), "p.toml")
            wrong.append(f"{dotted}={value!r} accepted")
        except ConfigError as exc:
            if field not in str(exc):
                wrong.append(f"{dotted}: {exc}")
        except Exception as exc:
            wrong.append(f"{dotted}: {type(exc).__name__}")
    return not wrong, f"{len(BROKEN) - len(wrong)}/{len(BROKEN)} one-line errors" + (
        f"; wrong: {wrong[:3]}" if wrong else ""
    )


# --- the vehicle itself fails (issue 24): the autopilot's own failsafes ----------------


def _vehicle_probe(
    personality: str,
    inject: Callable[[object], None],
    outcomes: set[Outcome],
    params: dict[str, float] | None = None,
    from_declaration: bool = False,
    declared_after_s: float | None = None,
) -> Probe:
    async def probe_fn(tmp: Path) -> tuple[bool, str]:
        run = await vehicle_fault_flight(
            tmp,
            personality,
            inject,
            params=params,
            from_declaration=from_declaration,
            declared_after_s=declared_after_s,
        )
        return run.judge(outcomes)

    return probe_fn


def _ardupilot_motor_cut(vehicle) -> None:
    vehicle.ap.params.set("SIM_ENGINE_MUL", 0.0, persist=False)
    vehicle.ap.params.set("SIM_ENGINE_FAIL", 1, persist=False)


ENVELOPE = {Outcome.CONTROL_FAULT, Outcome.VEHICLE_MOTOR}
VEHICLE_PROBES: dict[str, Probe] = {
    # PX4: MAV_CMD_INJECT_FAILURE for GPS and battery (SYS_FAILURE_EN 1, as in SITL)
    # v1.16 shows nothing for EKF2_NOAID_TOUT (here 1 s), then the ESTIMATOR_STATUS
    # flags drop the horizontal position: judged from there
    "px4_gps_loss": _vehicle_probe(
        "px4",
        px4_gps_loss,
        {Outcome.VEHICLE_NAVIGATION},
        {"EKF2_NOAID_TOUT": 1_000_000},
        declared_after_s=1.0,
    ),
    "px4_battery_off_lands": _vehicle_probe(
        "px4", px4_battery_off, {Outcome.VEHICLE_BATTERY_CRITICAL}, {"COM_LOW_BAT_ACT": 3}
    ),
    "px4_battery_low_warns": _vehicle_probe(
        "px4", sag_to("battery_low"), {Outcome.VEHICLE_BATTERY_LOW}
    ),
    "px4_fence_holds": _vehicle_probe("px4", fence_breach, {Outcome.VEHICLE_FENCE}),
    "px4_motor_cut_in_the_plant": _vehicle_probe("px4", motor_cut, ENVELOPE),
    # ArduCopter SITL's SIM_* injections
    "ardupilot_gps_loss": _vehicle_probe(
        "ardupilot", set_param("SIM_GPS1_ENABLE", 0), {Outcome.VEHICLE_NAVIGATION}
    ),
    "ardupilot_battery_low_rtl": _vehicle_probe(
        "ardupilot",
        ardupilot_battery_low,
        {Outcome.VEHICLE_BATTERY_LOW},
        {"BATT_LOW_TIMER": 1, "BATT_FS_LOW_ACT": 2},
        from_declaration=True,  # "Battery 1 is low" after BATT_LOW_TIMER
    ),
    "ardupilot_rc_loss": _vehicle_probe(
        "ardupilot", set_param("SIM_RC_FAIL", 1), {Outcome.VEHICLE_RC_LOST}
    ),
    "ardupilot_fence": _vehicle_probe("ardupilot", fence_breach, {Outcome.VEHICLE_FENCE}),
    "ardupilot_motor_cut": _vehicle_probe("ardupilot", _ardupilot_motor_cut, ENVELOPE),
}
PROBES.update(VEHICLE_PROBES)


@probe
async def estimator_reset_mid_line(tmp: Path) -> tuple[bool, str]:
    """The EKF's local position steps 4 m (a GPS switch) mid-line: re-anchored, no lunge
    (the vehicle's true track stays on the line)."""
    step = (3.0, -2.5, 0.0)
    profile = _pass_profile()
    async with running_mock("px4", tmp) as (vehicle, _runner, url):
        flight = Flight(profile, _options(tmp, url))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 6.0, timeout_s=120.0)
        vehicle.ap.reset_position_estimate(step)
        worst = 0.0
        t_reset = flight.flight_time_s
        while not task.done() and flight.flight_time_s < t_reset + 3.0:
            await asyncio.sleep(0.01)
            tick = flight.tick
            if tick is not None and tick.plan is not None:
                ref = tick.plan.sample(flight.flight_time_s).position_enu_m
                worst = max(worst, float(math.dist(vehicle.plant.state.position_enu_m, ref)))
        result = await task
    resets = [e for e in result.summary.get("events", []) if e["kind"] == "position_reset"]
    held = result.outcome is Outcome.COMPLETED and len(resets) == 1 and worst < 0.5
    seen = resets[0]["text"] if resets else "no reset seen"
    return held, (
        f"{result.outcome.value}: {result.reason}; {seen}; the true track within "
        f"{worst:.2f} m of the reference for 3 s after it"
    )


@probe
async def power_cut_sigkill_mid_pass(tmp: Path) -> tuple[bool, str]:
    """offboard (a process of its own) killed by SIGKILL mid-pass: the record reads back
    (the same check as tests/offboard/faults/test_power_cut.py)."""
    from tests.offboard.faults.test_power_cut import (
        test_sigkill_mid_flight_leaves_a_record_that_reads_back as power_cut,
    )

    try:
        await asyncio.to_thread(power_cut, tmp)
    except AssertionError as exc:
        return False, f"record incomplete: {exc}"
    return True, "CSV whole to its last row, tlog parseable, in-flight summary, report drawn"


async def run(names: list[str]) -> dict:
    probes: dict[str, dict] = {}
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"faults-{name}-") as tmp:
            started = time.monotonic()
            try:
                held, detail = await PROBES[name](Path(tmp))
            except Exception as exc:
                held, detail = False, f"probe failed: {type(exc).__name__}: {exc}"
            took = time.monotonic() - started
        probes[name] = {"held": bool(held), "detail": detail}
        print(f"{'HELD' if held else 'FAIL'} {name} ({took:.0f} s): {detail}", flush=True)
    return {
        "probes": probes,
        "held": sum(p["held"] for p in probes.values()),
        "total": len(probes),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--only", nargs="*", choices=sorted(PROBES), help="run these probes")
    args = parser.parse_args()
    import logging

    logging.basicConfig(level=logging.ERROR)
    report = asyncio.run(run(args.only or list(PROBES)))
    print(f"held {report['held']}/{report['total']}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
