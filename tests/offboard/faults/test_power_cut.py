"""The companion loses power in the air: ``offboard`` killed by SIGKILL mid-pass (no
handler runs, nothing is finished) leaves a record that reads back: the CSV whole up
to its last row, the tlog parseable, a summary written as the flight went, and
``offboard report`` works on it. Two processes, the mock in lockstep."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from typer.testing import CliRunner

from offboard.app.record import COLUMNS, IN_FLIGHT, FlightRecorder
from offboard.app.report import report_app
from tests.offboard.mock_harness import REPO, free_udp_port

pytestmark = pytest.mark.slow


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _rows(folder: Path) -> int:
    path = folder / "flight.csv"
    return path.read_text().count("\n") - 1 if path.exists() else 0


def _checkpoint_events(folder: Path) -> list[str]:
    """The event kinds of the summary checkpoint on disk (empty: none yet)."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return []
    return [str(e["kind"]) for e in summary.get("events", [])]


def test_sigkill_mid_flight_leaves_a_record_that_reads_back(tmp_path):
    port = free_udp_port()
    mock = subprocess.Popen(
        [
            sys.executable, "-m", "vehicle_mock.cli", "--autopilot", "px4",
            "--profile", str(REPO / "configs" / "mock" / "fast-test"), "--lockstep",
            "--no-default-links", "--link", f"udpout://127.0.0.1:{port}", "--quiet",
            "--params-file", str(tmp_path / "px4-params.json"),
        ],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    records = tmp_path / "records"
    offboard = subprocess.Popen(
        [
            sys.executable, "-m", "offboard.cli", "--connect", f"udpin://127.0.0.1:{port}",
            "--profile", str(REPO / "configs" / "sim-px4"), "--clock", "vehicle",
            "--record-dir", str(records), "--quiet",
        ],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        _wait(lambda: records.exists() and any(records.iterdir()), 60.0, "the record folder")
        (folder,) = records.iterdir()
        # into the flight (3 s at 100 Hz): rows and a checkpoint summary
        _wait(lambda: _rows(folder) > 300, 90.0, "300 rows")
        # the checkpoints come once a second: wait for one written after the engage
        _wait(lambda: "engaged" in _checkpoint_events(folder), 10.0, "a checkpoint in flight")
        os.kill(offboard.pid, signal.SIGKILL)
        assert offboard.wait(10) == -signal.SIGKILL
    finally:
        for process in (offboard, mock):
            if process.poll() is None:
                process.kill()
                process.wait(10)

    # the summary: a checkpoint written as the flight went, whole JSON
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["outcome"] == IN_FLIGHT
    assert summary["profile"] == "sim-px4"
    kinds = [e["kind"] for e in summary["events"]]
    assert "engaged" in kinds  # the flight's events up to the last checkpoint
    assert not (folder / "report.png").exists()  # nothing was finished

    # the CSV: every row whole up to the last one read (a cut last line is dropped)
    recorder = FlightRecorder.load(folder)
    assert len(recorder.rows) > 300
    with (folder / "flight.csv").open(newline="") as handle:
        lines = list(csv.reader(handle))
    assert lines[0] == list(COLUMNS)
    whole = [line for line in lines[1:] if len(line) == len(COLUMNS)]
    assert len(whole) >= len(lines) - 2  # at most the last line cut short
    assert len(recorder.rows) == len(whole)
    times = [float(line[0]) for line in whole]
    assert times == sorted(times)

    # the tlog: parseable to its end
    log = mavutil.mavlink_connection(str(folder / "flight.tlog"))
    kinds_seen: set[str] = set()
    while (msg := log.recv_match()) is not None:
        kinds_seen.add(msg.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET"} <= kinds_seen

    # offboard report reads it back and draws it (`offboard report DIR`, in-process)
    report = CliRunner().invoke(report_app, [str(folder)])
    assert report.exit_code == 0, report.output
    assert IN_FLIGHT in report.output
    assert (folder / "report.png").exists()
