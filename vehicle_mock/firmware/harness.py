"""Fly ``offboard`` against a real-firmware vehicle, both as subprocesses, as a user would.

``fly_once`` starts ``vehicle-mock --firmware``, waits for its "firmware ready"
line (home set, pre-arm passed, local position settled), runs ``offboard
--connect <the firmware's port> --profile ...``, stops the vehicle and
returns what both reported. Used by the firmware test tier and the
firmware_loop benchmark; must itself run inside a private network namespace.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .broker import Broker

REPO_ROOT = Path(__file__).resolve().parents[2]
_READY = re.compile(r"firmware ready .*offboard --connect (\S+)")


@dataclass
class FlightRun:
    autopilot: str
    controller: str
    offboard_exit: int | None
    offboard_output: str
    summary: dict[str, Any]
    vehicle_stats: dict[str, Any]
    vehicle_log: str
    record_dir: Path | None
    wall_s: float
    truth_csv: Path | None = None
    notes: list[str] = field(default_factory=list)
    attitude_csv: Path | None = None

    @property
    def outcome(self) -> str | None:
        return self.summary.get("outcome")

    def describe(self) -> str:
        """Everything a failing assertion should show."""
        events = [
            f"{e['t_s']:.1f} {e['kind']}: {e['text']}" for e in self.summary.get("events", [])
        ]
        return (
            f"{self.autopilot}/{self.controller}: offboard exit {self.offboard_exit}, "
            f"outcome {self.outcome}\n--- offboard\n{self.offboard_output[-3000:]}\n"
            f"--- events\n" + "\n".join(events[-40:]) + f"\n--- vehicle-mock\n"
            f"{self.vehicle_log[-3000:]}\n--- stats {json.dumps(self.vehicle_stats)}\n"
            + "\n".join(self.notes)
        )


def _python() -> str:
    return sys.executable


def fly_once(
    autopilot: str,
    offboard_profile: str | Path,
    work_dir: Path,
    controller: str = "aipi_smc",
    instance: int = 11,
    speedup: float = 3.0,
    firmware: str | None = None,
    ready_timeout_s: float = 240.0,
    flight_timeout_s: float = 300.0,
    vehicle_args: list[str] | None = None,
    offboard_args: list[str] | None = None,
    truth: bool = False,
    tank_mqtt: bool | None = None,
    attitude: bool = False,
) -> FlightRun:
    """``tank_mqtt``: a mosquitto broker for the flight and the plant's tank level
    sensor publishing to it, offboard subscribed (None: when the profile's
    ``tank.source`` is "mqtt"). A profile reading the tank battery on ArduCopter
    gets the sensor feeding the firmware's Lua tank monitor. ``attitude``: keep the
    attitude setpoints as they reached the firmware and the truth at every plant step
    (``FlightRun.attitude_csv``, ``truth_csv``)."""
    work_dir.mkdir(parents=True, exist_ok=True)
    source = profile_tank_source(offboard_profile)
    if tank_mqtt is None:
        tank_mqtt = source == "mqtt"
    broker: Broker | None = None
    vehicle_args = list(vehicle_args or [])
    offboard_args = list(offboard_args or [])
    if tank_mqtt:
        broker = Broker(work_dir / f"broker-{autopilot}-{controller}")
        url = broker.start()
        vehicle_args += ["--tank-mqtt", url]
        offboard_args += ["--set", f"tank.mqtt.broker_url={url}"]
    if source == "battery" and autopilot == "ardupilot":
        vehicle_args.append("--tank-battery")  # the Lua tank monitor, BATTERY_STATUS id 1
    try:
        return _fly_once(
            autopilot,
            offboard_profile,
            work_dir,
            controller,
            instance,
            speedup,
            firmware,
            ready_timeout_s,
            flight_timeout_s,
            vehicle_args,
            offboard_args,
            truth or attitude,
            attitude,
        )
    finally:
        if broker is not None:
            broker.stop()


def profile_tank_source(profile: str | Path) -> str | None:
    """The ``tank.source`` an offboard profile file names (None: unreadable)."""
    try:
        data = tomllib.loads(Path(profile).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return None
    source = data.get("tank", {}).get("source", "fuel_status")
    return str(source)


def _fly_once(
    autopilot: str,
    offboard_profile: str | Path,
    work_dir: Path,
    controller: str,
    instance: int,
    speedup: float,
    firmware: str | None,
    ready_timeout_s: float,
    flight_timeout_s: float,
    vehicle_args: list[str],
    offboard_args: list[str],
    truth: bool,
    attitude: bool = False,
) -> FlightRun:
    stats_path = work_dir / f"{autopilot}-{controller}-vehicle.json"
    truth_path = work_dir / f"{autopilot}-{controller}-truth.csv" if truth else None
    attitude_path = work_dir / f"{autopilot}-{controller}-attitude.csv" if attitude else None
    argv = [
        _python(),
        "-m",
        "vehicle_mock.firmware.cli",
        "--autopilot",
        autopilot,
        "--instance",
        str(instance),
        "--speedup",
        f"{speedup:g}",
        "--stats-json",
        str(stats_path),
        *(["--firmware", firmware] if firmware else []),
        *(["--truth-csv", str(truth_path)] if truth_path else []),
        *(["--attitude-csv", str(attitude_path)] if attitude_path else []),
        *vehicle_args,
    ]
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    started = time.monotonic()
    vehicle = subprocess.Popen(
        argv,
        cwd=REPO_ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    url: list[str] = []
    ready = threading.Event()

    def read_stderr() -> None:
        assert vehicle.stderr is not None
        for line in vehicle.stderr:
            lines.append(line)
            match = _READY.search(line)
            if match and not url:
                url.append(match.group(1))
                ready.set()
        ready.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    offboard_exit: int | None = None
    output = ""
    record_dir: Path | None = None
    notes: list[str] = []
    try:
        ready.wait(ready_timeout_s)
        if not url:
            notes.append(f"no 'firmware ready' within {ready_timeout_s:.0f} s")
        else:
            records = work_dir / f"records-{autopilot}-{controller}"
            cmd = [
                _python(),
                "-m",
                "offboard.cli",
                "--connect",
                url[0],
                "--profile",
                str(offboard_profile),
                "--controller",
                controller,
                "--record-dir",
                str(records),
                "--quiet",
                *offboard_args,
            ]
            try:
                done = subprocess.run(
                    cmd,
                    cwd=REPO_ROOT,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    capture_output=True,
                    text=True,
                    timeout=flight_timeout_s,
                )
                offboard_exit, output = done.returncode, done.stdout + done.stderr
            except subprocess.TimeoutExpired as exc:
                # what was captured before the timeout is bytes, whatever text= said
                partial = (exc.stdout or b"").decode(errors="replace")
                output = f"offboard timed out after {flight_timeout_s:.0f} s\n{partial}"
            match = re.search(r"flight record in (\S+)", output)
            if match:
                record_dir = Path(match.group(1))
                if not record_dir.is_absolute():
                    record_dir = REPO_ROOT / record_dir
    finally:
        if vehicle.poll() is None:
            vehicle.send_signal(signal.SIGTERM)
        try:
            vehicle.wait(30)
        except subprocess.TimeoutExpired:
            vehicle.kill()
            vehicle.wait(10)
        reader.join(5)
    summary: dict[str, Any] = {}
    if record_dir is not None and (record_dir / "summary.json").exists():
        summary = json.loads((record_dir / "summary.json").read_text())
    stats = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    return FlightRun(
        autopilot,
        controller,
        offboard_exit,
        output,
        summary,
        stats,
        "".join(lines),
        record_dir,
        time.monotonic() - started,
        truth_path,
        notes,
        attitude_path,
    )
