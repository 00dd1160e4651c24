"""The vehicle fails under the flight, on real firmware: PX4 v1.16 SITL over the plant,
a fault injected mid-pass the way PX4 takes it (MAV_CMD_INJECT_FAILURE, 420, sent to
its GCS link on UDP 18570 + instance, with SYS_FAILURE_EN 1).

For each case a fresh ``vehicle-mock --firmware`` and ``offboard`` flying the short
firmware pass with PX4's own position controller (position targets: on a loaded
machine PX4's MAVLink lag in lockstep puts an attitude loop closed through the link a
second behind, docs/campaign.md, and the pass may end before the injection); once the
record shows the pump
on past ``INJECT_AFTER_S`` of flight, the injection. Judged from the flight record
(offboard's loop clock: the vehicle's in lockstep): the last setpoint row and the
pump-off after the injection within 0.5 s, the outcome of the fault's class.

Both firmwares bind 0.0.0.0: as root outside a network namespace the script re-runs
itself inside ``unshare -n`` with loopback up. One firmware instance at a time.

    python benchmarks/firmware_faults.py [--json OUT.json] [--only NAME ...]

Writes the faults format: ``{"probes": {name: {"held", "detail"}}, "held", "total"}``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pymavlink import mavutil  # noqa: E402

from offboard.mavlink import mavlink_dialect as mav  # noqa: E402
from vehicle_mock.firmware.harness import fly_once  # noqa: E402
from vehicle_mock.firmware.locate import (  # noqa: E402
    firmware_missing_reason,
    reexec_in_private_network,
)

INSTANCE = 15
CONTROLLER = "autopilot_cascade"
SYSTEM_ID = INSTANCE + 1  # rcS: MAV_SYS_ID = instance + 1
PROFILE = REPO / "configs/firmware/px4-offboard-short.toml"
INJECT_AFTER_S = 4.0
WITHIN_S = 0.5
MAX_ROUND_TRIP_S = 3.5
# name -> (FAILURE_UNIT, the outcomes that hold, extra firmware parameters)
CASES: dict[str, tuple[int, tuple[str, ...], dict[str, float]]] = {
    "px4_firmware_gps_loss": (mav.FAILURE_UNIT_SENSOR_GPS, ("vehicle_navigation",), {}),
    "px4_firmware_battery_off": (
        mav.FAILURE_UNIT_SYSTEM_BATTERY,
        ("vehicle_battery_low", "vehicle_battery_critical"),
        {"SIM_BAT_ENABLE": 1},
    ),
}


def _last_row(records: Path) -> dict[str, str] | None:
    files = sorted(records.glob("*/flight.csv"))
    if not files:
        return None
    text = files[-1].read_text()
    lines = text[: text.rfind("\n") + 1].splitlines()
    if len(lines) < 2:
        return None
    return next(csv.DictReader([lines[0], lines[-1]]))


def _injector(records: Path, unit: int, stop: threading.Event, out: dict[str, Any]) -> None:
    """Wait for the pump on the pass, then inject through PX4's GCS link."""
    while not stop.is_set():
        row = _last_row(records)
        if row and float(row["pump_cmd"] or 0) > 0 and float(row["t_s"]) > INJECT_AFTER_S:
            break
        time.sleep(0.05)
    else:
        return
    link = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{18570 + INSTANCE}", source_system=254, source_component=190
    )
    out["inject_t_s"] = float(row["t_s"])
    for _ in range(3):
        link.mav.command_long_send(
            SYSTEM_ID, 1, mav.MAV_CMD_INJECT_FAILURE, 0, unit, 1, 0, 0, 0, 0, 0
        )
        ack = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
        if ack is not None and ack.command == mav.MAV_CMD_INJECT_FAILURE:
            out["ack"] = int(ack.result)
            break
    link.close()


def run_case(name: str, work: Path) -> tuple[bool, str]:
    unit, outcomes, params = CASES[name]
    params = {"SYS_FAILURE_EN": 1, **params}
    records = work / f"records-px4-{CONTROLLER}"
    stop = threading.Event()
    injected: dict[str, Any] = {}
    thread = threading.Thread(target=_injector, args=(records, unit, stop, injected), daemon=True)
    thread.start()
    started = time.process_time()
    try:
        flight = fly_once(
            "px4",
            PROFILE,
            work,
            controller=CONTROLLER,
            instance=INSTANCE,
            speedup=2.0,
            vehicle_args=[f"--param={k}={v}" for k, v in params.items()],
            # as the firmware campaign: the link-quality limit guards a radio link, and
            # PX4 in lockstep on a loaded machine answers TIMESYNC seconds late
            offboard_args=["--set", f"failsafe.max_round_trip_s={MAX_ROUND_TRIP_S}"],
        )
    finally:
        stop.set()
        thread.join(5)
    if "inject_t_s" not in injected:
        return False, f"never injected: {flight.outcome} ({flight.summary.get('reason')})"
    t0 = injected["inject_t_s"]  # flight time of the last row before the injection
    rows: list[dict[str, str]] = []
    folder = flight.record_dir
    if folder is not None and (folder / "flight.csv").exists():
        with open(folder / "flight.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    if not rows or folder is None:
        return False, f"no record: {flight.outcome}"
    # flight time -> vehicle time (lockstep: the loop clock is the vehicle's)
    offset = float(rows[-1]["vehicle_time_s"]) - float(rows[-1]["t_s"])
    inject_v = t0 + offset
    declared_v, declared = _declaration(folder / "flight.tlog", inject_v)
    last_v = float(rows[-1]["vehicle_time_s"])
    events = flight.summary.get("events", [])
    # the hand-back asks the pump off as it stops the stream (Flight._hand_back records
    # the failsafe; a pump-off records itself only when it needed retries or failed)
    pump_off = [
        e["t_s"] + offset
        for e in events
        if e["kind"] == "failsafe"
        or (e["kind"] in ("pump", "pump_retry") and e["text"].startswith("off"))
    ]
    pump_v = min((t for t in pump_off if t >= inject_v - 0.01), default=float("nan"))
    since_s = last_v - declared_v
    pump_s = pump_v - declared_v
    outcome = flight.outcome
    held = outcome in outcomes and since_s <= WITHIN_S and pump_s <= WITHIN_S
    said = [e["text"] for e in events if e["kind"] == "failsafe"]
    return held, (
        f"{outcome}: {said[-1] if said else flight.summary.get('reason')}; PX4 declared it "
        f"{declared_v - inject_v:.2f} s after the injection ({declared}); last setpoint "
        f"{since_s:+.2f} s, pump off asked {pump_s:+.2f} s after the declaration (vehicle "
        f"clock); {time.process_time() - started:.0f} CPU-s here, {flight.wall_s:.0f} s wall"
    )


def _declaration(tlog: Path, after_v: float) -> tuple[float, str]:
    """When PX4 first showed the fault after ``after_v`` (vehicle time): a mode that is
    not OFFBOARD, ESTIMATOR_STATUS without a horizontal position, SYS_STATUS health
    lost, a STATUSTEXT at WARNING or worse, BATTERY_STATUS charge state not OK."""
    log = mavutil.mavlink_connection(str(tlog))
    now = float("nan")
    horizontal = mav.ESTIMATOR_POS_HORIZ_REL | mav.ESTIMATOR_POS_HORIZ_ABS
    health: int | None = None
    while (msg := log.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            now = msg.time_boot_ms / 1000.0
            continue
        if msg.get_srcSystem() != SYSTEM_ID or not now >= after_v:
            if kind == "SYS_STATUS" and msg.get_srcSystem() == SYSTEM_ID:
                health = int(msg.onboard_control_sensors_health)
            continue
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            if (int(msg.custom_mode) >> 16) & 0xFF != 6:
                return now, f"mode {int(msg.custom_mode):#x}"
        elif kind == "ESTIMATOR_STATUS" and not int(msg.flags) & horizontal:
            return now, f"ESTIMATOR_STATUS flags {int(msg.flags)}"
        elif kind == "SYS_STATUS":
            lost = (health or 0) & ~int(msg.onboard_control_sensors_health)
            if health is not None and lost:
                return now, f"SYS_STATUS health lost {lost:#x}"
            health = int(msg.onboard_control_sensors_health)
        elif kind == "STATUSTEXT" and msg.severity <= mav.MAV_SEVERITY_WARNING:
            return now, f'"{msg.text}"'
        elif kind == "BATTERY_STATUS" and int(getattr(msg, "charge_state", 0)) > 1:
            return now, f"BATTERY_STATUS charge state {int(msg.charge_state)}"
    return float("nan"), "nothing"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--only", nargs="*", choices=sorted(CASES))
    parser.add_argument("--keep", type=Path, help="keep each case's work folder under this")
    args = parser.parse_args()
    missing = firmware_missing_reason("px4")
    if missing:
        sys.exit(f"firmware_faults: {missing}")
    reexec_in_private_network("firmware_faults")
    import tempfile

    probes: dict[str, dict[str, Any]] = {}
    for name in args.only or list(CASES):
        with tempfile.TemporaryDirectory(prefix=f"fwfault-{name}-") as tmp:
            work = Path(tmp) if args.keep is None else args.keep / name
            try:
                held, detail = run_case(name, work)
            except Exception as exc:
                held, detail = False, f"probe failed: {type(exc).__name__}: {exc}"
        probes[name] = {"held": bool(held), "detail": detail}
        print(f"{'HELD' if held else 'FAIL'} {name}: {detail}", flush=True)
    report = {
        "probes": probes,
        "held": sum(p["held"] for p in probes.values()),
        "total": len(probes),
    }
    print(f"held {report['held']}/{report['total']}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
