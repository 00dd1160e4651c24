"""The mock's attitude response beyond the cascade: delay line, torque lag, authority."""

from __future__ import annotations

import numpy as np
import pytest

from vehicle_mock.autopilot.response import (
    FIRMWARE_ATTITUDE_PARAMS,
    FIRMWARE_RESPONSE,
    AttitudeResponse,
    AttitudeResponseSettings,
    calibrated_profile,
)
from vehicle_mock.profile import MockProfile
from vehicle_mock.study.attitude_calibration import firmware_parameters

DT = 0.002


def _q(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def test_neutral_settings_change_nothing() -> None:
    response = AttitudeResponse(AttitudeResponseSettings(), DT)
    assert response.neutral
    q, rate = _q(0.1), np.array([0.1, 0.0, 0.0])
    assert response.setpoint(q, 300.0, rate, 0.2) == (q, 300.0, rate, 0.2)
    torque = np.array([1.0, -2.0, 3.0])
    assert response.torque(torque) is torque


def test_the_setpoint_arrives_whole_ticks_later() -> None:
    response = AttitudeResponse(AttitudeResponseSettings(setpoint_delay_s=0.01), DT)
    assert response.delay_ticks == 5
    taken = [response.setpoint(_q(0.01 * k), 100.0 + k, None, 0.0) for k in range(12)]
    # the first setpoint while the line fills, then each one five ticks late
    assert [t[1] for t in taken] == [100.0] * 6 + [101.0 + k for k in range(6)]
    np.testing.assert_allclose(taken[-1][0], _q(0.01 * 6))
    response.reset()
    assert response.setpoint(_q(0.5), 7.0, None, 0.0)[1] == 7.0


def test_the_torque_is_scaled_and_lagged_first_order() -> None:
    lag = 0.05
    settings = AttitudeResponseSettings(torque_lag_s=lag, torque_authority=0.5)
    response = AttitudeResponse(settings, DT)
    out = response.torque(np.zeros(3))
    np.testing.assert_allclose(out, 0.0)
    steps = round(lag / DT)
    for _ in range(steps):
        out = response.torque(np.array([10.0, 0.0, -4.0]))
    # one time constant of a step to 0.5 x: 63 % of the way (discrete filter, 2 % slack)
    assert out[0] == pytest.approx(5.0 * (1 - np.exp(-1)), rel=0.02)
    assert out[2] == pytest.approx(-2.0 * (1 - np.exp(-1)), rel=0.02)


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="setpoint_delay_s"):
        AttitudeResponseSettings(setpoint_delay_s=-0.01)
    with pytest.raises(ValueError, match="torque_authority"):
        AttitudeResponseSettings(torque_authority=0.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_calibrated_profile_flies_the_firmwares_own_parameters(autopilot: str) -> None:
    on_file = firmware_parameters(autopilot)
    for name, value in FIRMWARE_ATTITUDE_PARAMS[autopilot].items():
        assert on_file[name] == pytest.approx(value), name
    profile = calibrated_profile(MockProfile())
    section = getattr(profile, autopilot)
    assert section.attitude_response == FIRMWARE_RESPONSE[autopilot]
    assert section.params == FIRMWARE_ATTITUDE_PARAMS[autopilot]
