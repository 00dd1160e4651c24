"""A full or unwritable disk never blocks the controller and never costs the summary."""

from __future__ import annotations

import json
import math
import os

import pytest

from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.app.record import COLUMNS, FlightRecorder, RecordUnavailable, RecordWriter
from offboard.mavlink import TlogWriter, read_tlog
from tests.offboard.faults.disk import FullDisk
from tests.offboard.mock_harness import sim_profile


def _row(i: int) -> tuple:
    return tuple(float(i) if name != "phase" else "mission" for name in COLUMNS)


def test_rows_are_streamed_to_disk_during_the_flight(tmp_path):
    writer = RecordWriter(tmp_path / "flight.csv", COLUMNS)
    for i in range(500):
        writer.put(_row(i))
    writer.close()
    lines = (tmp_path / "flight.csv").read_text().splitlines()
    assert lines[0].split(",")[0] == "t_s" and len(lines) == 501
    assert writer.rows_written == 500 and writer.rows_dropped == 0 and writer.healthy


def test_a_full_disk_stops_the_recording_and_never_raises(tmp_path):
    disk = FullDisk(budget_bytes=200_000)
    writer = RecordWriter(tmp_path / "flight.csv", COLUMNS, opener=disk)
    for i in range(2000):
        writer.put(_row(i))  # never raises, never blocks
    writer.close()
    assert disk.errors >= 1
    assert "No space left" in (writer.stopped_reason or "")
    assert writer.rows_written + writer.rows_dropped == 2000
    assert 0 < writer.rows_written < 2000


def test_a_queue_the_disk_cannot_drain_drops_rows_instead_of_waiting(tmp_path):
    writer = RecordWriter(tmp_path / "flight.csv", COLUMNS, queue_size=4)
    writer._handle.close()  # the writer thread fails on its first batch
    for i in range(100):
        writer.put(_row(i))
    writer.close()
    assert writer.rows_written == 0 and writer.rows_dropped == 100


def test_the_summary_is_written_when_the_csv_could_not_be(tmp_path):
    recorder = FlightRecorder(tmp_path, "probe", opener=FullDisk(budget_bytes=0))
    assert recorder.check_writable() is not None  # the pre-arm check sees it
    recorder.row(t_s=0.0, phase="mission")
    recorder.write(png=False)
    summary = json.loads((recorder.folder / "summary.json").read_text())
    assert summary["files"]["csv"] is None
    assert any("recording stopped" in p for p in summary["record"]["problems"])


def test_unwritable_record_folder_is_a_clear_refusal(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        if os.access(locked / "x", os.W_OK) or os.geteuid() == 0:
            target = tmp_path / "a-file"  # root ignores permissions: a file in the way
            target.write_text("")
            root = target / "records"
        else:
            root = locked / "records"
        with pytest.raises(RecordUnavailable, match="record folder"):
            FlightRecorder(root, "probe")
    finally:
        os.chmod(locked, 0o700)


@pytest.mark.parametrize("name", ["../escape", "a/b", "", "nul\x00", "..", "x" * 65, "ümlaut"])
def test_profile_names_unsafe_as_a_folder_are_refused(tmp_path, name):
    with pytest.raises(RecordUnavailable):
        FlightRecorder(tmp_path / "records", name)
    assert not (tmp_path / "escape").exists()


async def test_flight_with_unwritable_record_is_refused_before_connecting(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    profile = sim_profile("px4")
    options = FlightOptions(
        connect_url="udpin://127.0.0.1:9", record_dir=blocker / "records",
        console=False, install_signal_handlers=False,
    )  # fmt: skip
    result = await Flight(profile, options).run()
    assert result.outcome is Outcome.REFUSED and result.reason.startswith("record:")
    assert result.exit_code == 3


def test_tlog_on_a_full_disk_stops_quietly(tmp_path):
    disk = FullDisk(budget_bytes=300, fail=("flight.tlog",))
    tlog = TlogWriter(tmp_path / "flight.tlog", opener=disk)
    frame = bytes(range(40))
    for _ in range(100):
        tlog.write(frame)  # never raises
    tlog.close()
    assert tlog.stopped_reason is not None and disk.errors >= 1
    assert not math.isnan(tlog.records)


def test_tlog_still_reads_back(tmp_path):
    from offboard.mavlink import mavlink_dialect as mav
    from offboard.mavlink import new_mavlink

    tlog = TlogWriter(tmp_path / "flight.tlog")
    packer = new_mavlink(1, 1)
    for i in range(50):
        tlog.write(mav.MAVLink_system_time_message(i, i).pack(packer))
    tlog.close()
    assert [m.time_boot_ms for _, m in read_tlog(tmp_path / "flight.tlog")] == list(range(50))
