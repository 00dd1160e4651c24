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


def _roll_step_response(settings: AttitudeResponseSettings) -> tuple[np.ndarray, np.ndarray]:
    """The ArduPilot personality's own loop (Autopilot.step), in the air at hover, given
    a 3 deg roll setpoint at t = 0: (time, roll)."""
    from vehicle_mock.autopilot import build_autopilot
    from vehicle_mock.plant import PlantResetArguments, QuadrotorPlant, load_vehicle
    from vehicle_mock.study.attitude_calibration import REPO

    plant = QuadrotorPlant(load_vehicle(REPO / "configs/vehicles/sprayer-30kg.toml"), seed=1)
    profile = MockProfile()
    profile = profile.model_copy(
        update={"ardupilot": profile.ardupilot.model_copy(update={"attitude_response": settings})}
    )
    ap = build_autopilot("ardupilot", plant, profile, rng=np.random.default_rng(0))
    # booted on the ground, now 20 m up at hover: the landed detector sees it fly
    reset = PlantResetArguments(position_enu_m=np.array([0.0, 0.0, 20.0]))
    plant.reset(**reset, rotor_speed_radps=np.full(4, plant.hover_rotor_speed_radps()))
    ap.set_mode(20)  # GUIDED_NOGPS
    ap.arm(force=True)
    hover = ap.hover_thrust_fraction()
    level = np.array([1.0, 0.0, 0.0, 0.0])
    for _ in range(100):  # settle level
        ap.set_attitude_target(level, None, hover)
        ap.step(0.002)
    times, rolls = [], []
    for k in range(300):
        ap.set_attitude_target(_q(np.radians(3.0)), None, hover)
        ap.step(0.002)
        times.append((k + 1) * 0.002)
        rolls.append(ap.estimate.roll_rad)
    return np.array(times), np.array(rolls)


def test_the_personalitys_own_loop_takes_the_setpoint_later_and_harder() -> None:
    t, neutral = _roll_step_response(AttitudeResponseSettings())
    _, late = _roll_step_response(AttitudeResponseSettings(setpoint_delay_s=0.04))
    _, strong = _roll_step_response(AttitudeResponseSettings(torque_authority=2.0))

    def first_at(roll: np.ndarray, fraction: float) -> float:
        return float(t[np.argmax(roll >= fraction * np.radians(3.0))])

    # a pure delay shifts the response; more authority makes it faster
    assert first_at(late, 0.3) - first_at(neutral, 0.3) == pytest.approx(0.04, abs=0.006)
    assert first_at(strong, 0.5) < first_at(neutral, 0.5) - 0.005
