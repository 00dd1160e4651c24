"""``offboard report``: a record folder read back, redrawn, summarised, compared."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from offboard.app.record import COLUMNS, FlightRecorder
from offboard.app.report import report_app, summary_lines


def write_record(
    root, name: str, offset_m: float, outcome: str = "completed", controller: str = "aipi_smc"
):
    recorder = FlightRecorder(root, name, stamp="20260101-000000")
    for i in range(400):
        t = i * 0.01
        values = {c: math.nan for c in COLUMNS}
        values.update(
            t_s=t, phase="mission", x_m=t + offset_m, y_m=0.0, z_m=3.0,
            x_ref_m=t, y_ref_m=0.0, z_ref_m=3.0, tank_est_l=5.0 - t, total_mass_kg=23.0 - t,
            period_ms=10.0, state_age_ms=2.0, pump_cmd=1.0,
        )  # fmt: skip
        recorder.row(**values)
    recorder.summary.update(
        outcome=outcome,
        reason="plan flown",
        profile=name,
        controller="aipi_smc",
        clock="vehicle",
        autopilot_identity={"stack": "px4", "version": "1.16.0", "params": {"SIH_MASS": 1.0}},
        autopilot_params={"COM_OF_LOSS_T": 1.0},
        profile_values={"control": {"controller": controller, "rate_hz": 100.0}},
        tracking=recorder.tracking_errors(),
        timing={"period_ms_p50": 10.0, "period_ms_p99": 11.0},
        tank_final={"total_mass_kg": 19.0, "liquid_volume_l": 1.0, "fault": "none"},
        checks=[{"name": "tank", "ok": False, "detail": "no fuel_status reading in 5 s"}],
    )
    return recorder.write(png=False)


def test_a_folder_is_read_back_as_written(tmp_path):
    folder = write_record(tmp_path, "a", 0.2)
    back = FlightRecorder.load(folder)
    assert len(back.rows) == 400
    assert back.column("phase")[0] == "mission"
    np.testing.assert_allclose(back.column("x_m") - back.column("x_ref_m"), 0.2, atol=1e-5)
    assert back.tracking_errors()["max_pos_m"] == pytest.approx(0.2, abs=1e-5)


def test_summary_names_outcome_autopilot_parameters_and_findings(tmp_path):
    lines = summary_lines(FlightRecorder.load(write_record(tmp_path, "a", 0.2)))
    text = "\n".join(lines)
    assert lines[0].endswith("completed: plan flown")
    assert "px4 1.16.0" in text and "SIH_MASS=1" in text and "COM_OF_LOSS_T=1" in text
    assert "tracking rms 0.200 m" in text
    assert "check tank: no fuel_status reading" in text


def test_report_redraws_one_and_compares_two(tmp_path):
    first = write_record(tmp_path / "one", "a", 0.2)
    second = write_record(tmp_path / "two", "b", 0.5, outcome="handed_back", controller="pid")
    runner = CliRunner()
    result = runner.invoke(report_app, [str(first)])
    assert result.exit_code == 0, result.output
    assert (first / "report.png").stat().st_size > 10_000
    result = runner.invoke(report_app, [str(first), str(second)])
    assert result.exit_code == 0, result.output
    assert "handed_back" in result.output
    # what differed between the two flights, and only that
    assert "control.controller: aipi_smc | pid" in result.output
    assert "control.rate_hz" not in result.output
    assert (first / "compare.png").stat().st_size > 10_000
    assert json.loads((second / "summary.json").read_text())["outcome"] == "handed_back"


def test_not_a_record_is_exit_2(tmp_path):
    result = CliRunner().invoke(report_app, [str(tmp_path)])
    assert result.exit_code == 2


def test_offboard_report_is_a_subcommand_of_the_flight_command(tmp_path, capsys):
    from offboard.cli import main

    folder = write_record(tmp_path, "a", 0.2)
    with pytest.raises(SystemExit) as exit_info:
        main(["report", str(folder), "--no-png"])
    assert exit_info.value.code == 0
    assert "completed: plan flown" in capsys.readouterr().out
