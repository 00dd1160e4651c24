"""The calibration flight's pieces that need no flight: mission, profile, spray errors."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from offboard.missions.csv_reference import CsvReference
from offboard.profile import load_profile
from vehicle_mock.study import attitude_calibration as ac


def test_the_mission_hovers_through_the_first_program_and_cruises_through_the_second(
    tmp_path,
) -> None:
    path = tmp_path / "excitation.csv"
    path.write_text(ac.excitation_csv())
    ref = CsvReference(path)
    start, cruise = ac.PROGRAM.starts_s
    for t in np.arange(start, start + ac.PROGRAM.duration_s, 0.25):
        assert np.linalg.norm(ref.sample(float(t)).velocity_enu_mps) < 0.05
    for t in np.arange(cruise, cruise + ac.PROGRAM.duration_s, 0.25):
        v = ref.sample(float(t)).velocity_enu_mps
        assert v[0] == pytest.approx(ac.CRUISE_MPS, rel=0.03) and abs(v[1]) < 1e-6
    assert all(not ref.sample(float(t)).pump_on for t in np.arange(0.0, ref.duration_s, 1.0))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_excitation_profile_loads_with_its_gains_from_anywhere(tmp_path, autopilot) -> None:
    csv_path = tmp_path / "m.csv"
    csv_path.write_text(ac.excitation_csv(short=True))
    path = tmp_path / "elsewhere" / "p.toml"
    path.parent.mkdir()
    path.write_text(ac.excitation_profile_toml(autopilot, csv_path, short=True))
    profile = load_profile(path)
    assert profile.excitation is not None and profile.excitation.starts_s == [ac.HOVER_START_S]
    assert profile.mission.kind == "csv" and profile.control.controller == "pid"
    assert profile.control.gains.pid is not None and profile.control.gains.pid.is_file()
    assert tomllib.loads(path.read_text())["name"] == f"calibration-{autopilot}"


def test_spray_errors_measure_across_the_line_while_spraying_only() -> None:
    n = 6
    ref = np.zeros((n, 3))
    ref[:, 0] = np.arange(n)
    v = np.tile([4.0, 0.0, 0.0], (n, 1))
    v[5] = [0.2, 0.0, 0.0]  # in a turn: no line
    pos = ref + np.array([0.5, 0.3, -0.1])  # 0.5 m along, 0.3 m across, 0.1 m low
    pump = np.array([1, 1, 1, 1, 0, 1])
    xte, height = ac.spray_errors(pos, ref, v, pump)
    assert xte.tolist() == pytest.approx([0.3] * 4)
    assert height.tolist() == pytest.approx([0.1] * 4)
