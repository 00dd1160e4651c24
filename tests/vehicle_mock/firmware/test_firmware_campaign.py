"""A one-run firmware campaign on each firmware: the campaign's field, its events and
a perturbed cell flown through real PX4 / ArduCopter give a complete row."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vehicle_mock.study.campaign.execute import execute, spec_key
from vehicle_mock.study.campaign.firmware import FIRMWARE_COLUMNS, FirmwareRunConfig
from vehicle_mock.study.campaign.firmware_run import firmware_run_row
from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.run import METRIC_COLUMNS
from vehicle_mock.study.campaign.table import ResultsTable

from .conftest import require_firmware

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

# half full in a 3 m/s wind, a 30 ms link each way: the dump and the gust step play
CELL = Cell(fill=0.5, latency_s=0.03, wind_mps=3.0)
# on PX4 the offboard attitude controllers do not yet fly this field reliably (in the
# quick campaign 1-40 m XTE p95, some passes handed back: docs/campaign.md); PX4's own
# position controller completes it every time; ArduCopter flies PID
CONTROLLER = {"px4": "autopilot_own", "ardupilot": "pid"}


# ArduCopter flies the same machinery in the quick firmware campaign and PID over the
# plant in test_firmware_flights.py; in the suite one firmware keeps the tier's time
@pytest.mark.parametrize("autopilot", ["px4"])
def test_one_run_campaign_gives_a_complete_row(tmp_path: Path, autopilot: str) -> None:
    require_firmware(autopilot)
    config = FirmwareRunConfig(autopilot)
    spec = RunSpec(CONTROLLER[autopilot], CELL, 0)
    table = ResultsTable(tmp_path / "runs.csv")
    ran = execute([spec], config, table, executor="serial", run=firmware_run_row)
    assert ran == 1
    (row,) = table.select([spec_key(spec, config)])
    assert row["completed"] is True, row
    for name in (*METRIC_COLUMNS, *FIRMWARE_COLUMNS):
        assert name in row, name
    # the field was sprayed and every event had a recovery window
    for name in ("xte_p95_m", "height_err_p95_m", "recovery_mass_peak_m", "recovery_gust_s"):
        assert math.isfinite(float(row[name])), (name, row)
    # the plant played the dump and the gust on the lines (line starts, not a clock)
    assert math.isfinite(float(row["plant_dump_s"])) and math.isfinite(float(row["plant_gust_s"]))
    assert row["plant_gust_s"] > row["plant_dump_s"]
    # the tank level came over MQTT: the estimate saw the dump within 2 s
    assert 0.0 < float(row["mass_dump_seen_s"]) <= 2.0, row
    # half a tank less the 40 % dump, less what the pump sprayed
    assert float(row["liquid_left_l"]) < 0.6 * 8.0
    # wide margins: the loop is closed through the firmware, not tuned
    assert float(row["xte_p95_m"]) < 1.5
    assert float(row["height_err_p95_m"]) < 1.0
    # a rerun finds the row and flies nothing
    assert execute([spec], config, ResultsTable(table.path), run=firmware_run_row) == 0
