"""The calibrated mock's attitude loop against the firmware's, on one short excitation.

Each firmware flies the hover half of ``benchmarks/attitude_calibration.py``'s
excitation (roll and pitch steps and doublets of 3 deg, full tank, calm air) over the
plant; the calibrated mock personality flies the same profile in-process on the same
plant. Both closed loops are identified the same way (``attitude_id``) and must agree
within margins wider than the benchmark's 15 % (one flight, a loaded machine: the
benchmark pools three fills and two flight conditions).
"""

from __future__ import annotations

import pytest

from vehicle_mock.autopilot.response import calibrated_profile
from vehicle_mock.firmware.harness import fly_once
from vehicle_mock.study import attitude_calibration as ac
from vehicle_mock.study.attitude_id import identify_loop

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

INSTANCES = {"px4": 17, "ardupilot": 18}
# relative margins on the 63 % time and the bandwidth, absolute on delay and overshoot
MARGIN_RELATIVE = 0.30
MARGIN_DELAY_S = 0.025
MARGIN_OVERSHOOT = 0.10


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_calibrated_mock_answers_attitude_steps_as_the_firmware_does(
    autopilot, tmp_path, request
):
    request.getfixturevalue(f"{autopilot}_available")  # skips, saying why, without one
    csv_path = tmp_path / "hover.csv"
    csv_path.write_text(ac.excitation_csv(short=True))
    profile = tmp_path / f"{autopilot}-excitation.toml"
    profile.write_text(ac.excitation_profile_toml(autopilot, csv_path, short=True))
    run = fly_once(
        autopilot,
        profile,
        tmp_path,
        controller="pid",
        instance=INSTANCES[autopilot],
        speedup=3.0,
        vehicle_args=["--wind", "0", "0", "0", "--gust", "0", "--fill", "1"],
        attitude=True,
    )
    assert run.attitude_csv is not None and run.attitude_csv.exists(), run.describe()
    assert run.truth_csv is not None and run.truth_csv.exists(), run.describe()
    firmware_segments = ac.condition_segments(
        *ac.read_firmware_flight(run.attitude_csv, run.truth_csv)
    )
    assert list(firmware_segments) == ["hover"], run.describe()
    firmware = identify_loop(firmware_segments["hover"])

    t_cmd, q_cmd, t_truth, q_truth, diverged = ac.mock_flight(
        autopilot, 1.0, profile, csv_path, mock_profile=calibrated_profile()
    )
    assert diverged is None
    mock = identify_loop(ac.condition_segments(t_cmd, q_cmd, t_truth, q_truth)["hover"])

    described = f"firmware {firmware.as_dict()}\nmock {mock.as_dict()}"
    print(f"{autopilot}:\n{described}")  # shown with -s: how close, beside the margins
    # the excitation was seen, and fitted well, on both
    assert firmware.rms_rad < 0.2 * ac.PROGRAM.amplitude_rad, described
    assert 0.8 < firmware.gain < 1.2 and 0.8 < mock.gain < 1.2, described
    assert mock.time_constant_s == pytest.approx(firmware.time_constant_s, rel=MARGIN_RELATIVE), (
        described
    )
    assert mock.bandwidth_hz == pytest.approx(firmware.bandwidth_hz, rel=MARGIN_RELATIVE), described
    assert mock.delay_s == pytest.approx(firmware.delay_s, abs=MARGIN_DELAY_S), described
    assert mock.overshoot == pytest.approx(firmware.overshoot, abs=MARGIN_OVERSHOOT), described
