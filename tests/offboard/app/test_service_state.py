"""A start after a crash: the marker only an orderly end removes, and what a restarted
flight does (comes back idle; without an engage switch it does not start at all)."""

from __future__ import annotations

import json
import os

import pytest

from offboard.app.flight import Flight, Outcome
from offboard.app.service_state import MARKER, ServiceState
from offboard.cli import main
from tests.offboard.mock_harness import free_udp_port, sim_profile, vehicle_clock_options


def test_a_marker_left_behind_tells_the_next_start_it_follows_a_crash(tmp_path):
    state = ServiceState(tmp_path / "run")
    assert state.begin("field-px4") is None  # the first start
    marker = json.loads((tmp_path / "run" / MARKER).read_text())
    assert marker["pid"] == os.getpid() and marker["profile"] == "field-px4"
    # killed: nothing removed the marker
    previous = ServiceState(tmp_path / "run").begin("field-px4")
    assert previous is not None and previous.pid == os.getpid()
    assert "did not end in order" in previous.describe()
    state.end()  # an orderly end, whatever the flight's outcome
    assert ServiceState(tmp_path / "run").begin("field-px4") is None


def test_a_torn_marker_still_counts(tmp_path):
    (tmp_path / MARKER).write_text("{not json")
    previous = ServiceState(tmp_path).begin("x")
    assert previous is not None and previous.pid == 0


async def test_a_restarted_flight_without_an_engage_switch_does_not_start(tmp_path):
    options = vehicle_clock_options(tmp_path, f"udpin://127.0.0.1:{free_udp_port()}")
    options.restarted = "restarted: the previous run did not end in order"
    result = await Flight(sim_profile("px4"), options).run()
    assert result.outcome is Outcome.REFUSED and result.exit_code == 3
    assert "will not take over by itself" in result.reason
    assert result.summary["restarted"] == options.restarted
    assert [e["kind"] for e in result.summary["events"]] == ["restart"]  # no link opened


def test_the_cli_as_a_service_needs_an_engage_switch(tmp_path, capsys):
    with pytest.raises(SystemExit) as refused:
        main(["--profile", "configs/sim-px4", "--state-dir", str(tmp_path), "--quiet"])
    assert refused.value.code == 2
    assert "engage.source is 'none'" in capsys.readouterr().err
    assert not (tmp_path / MARKER).exists()  # refused before it counted as a start
