"""Through the autopilot's attitude lag, in the study's setpoint loop: the sprayer flies
the tuning waypoints through the mock's PX4 attitude loop with its roll/pitch P gains
halved (the lag doubled, where it matters most), with the lead off and identified."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.profile import apply_overrides, load_profile
from vehicle_mock.autopilot.cascade import AttitudeControl
from vehicle_mock.study.scenario_catalogue import nominal_scenario
from vehicle_mock.study.setpoint_loop import DEFAULT_PROFILE, simulate_setpoint

CONTROLLER = "aipi_smc"


def _halve_attitude_gain(autopilot) -> None:
    g = autopilot.attitude_ctrl.gains
    autopilot.attitude_ctrl = AttitudeControl(
        g.model_copy(update={"roll_p": 0.5 * g.roll_p, "pitch_p": 0.5 * g.pitch_p})
    )


@pytest.fixture(scope="module")
def scenario():
    return nominal_scenario("sprayer-30kg", duration_s=20)


def _turn_windows(scenario, t_s: np.ndarray) -> np.ndarray:
    """Samples from 0.25 s before to 1.5 s after each corner of the waypoint path (where
    the reference's horizontal acceleration jumps)."""
    acc = np.array([scenario.reference.sample(t).acceleration_enu_mps2[:2] for t in t_s])
    corners = t_s[1:][np.linalg.norm(np.diff(acc, axis=0), axis=1) > 0.3]
    inside = np.zeros(t_s.shape, bool)
    for t in corners:
        inside |= (t_s >= t - 0.25) & (t_s <= t + 1.5)
    return inside


def _ardupilot_guided_nogps(autopilot) -> None:
    """ArduCopter flown as the field flies it: GUIDED_NOGPS, GUID_OPTIONS bit 3 (thrust
    is thrust), then the halved attitude gain."""
    autopilot.params.set("GUID_OPTIONS", 8.0, persist=False)
    assert autopilot.set_mode(20)
    _halve_attitude_gain(autopilot)


def _fly(scenario, *assignments: str, personality: str = "px4"):
    profile = apply_overrides(load_profile(DEFAULT_PROFILE), list(assignments))
    hook = _halve_attitude_gain if personality == "px4" else _ardupilot_guided_nogps
    result = simulate_setpoint(
        scenario, CONTROLLER, profile=profile, configure_autopilot=hook, personality=personality
    )
    step = result.control_step
    assert result.diverged is None
    trace = result.trace
    error = np.linalg.norm((trace.position_enu_m - trace.position_ref_enu_m)[:, :2], axis=1)
    turns = _turn_windows(scenario, trace.t_s)
    assert 0.2 < turns.mean() < 0.6  # five corners, not the whole flight
    return step, float(np.sqrt(np.mean(error[turns] ** 2))), float(np.max(error[turns]))


@pytest.fixture(scope="module")
def lag_off(scenario):
    return _fly(scenario)


@pytest.fixture(scope="module")
def lag_identified(scenario):
    return _fly(scenario, "control.attitude_lag=identified")


@pytest.mark.slow
def test_without_compensation_the_lag_shows_in_the_turns(lag_off):
    _step, turn_rms, turn_max = lag_off
    # measured 0.097 m RMS, 0.196 m peak with the halved gain (0.047 / 0.084 m at x1)
    assert turn_rms > 0.07
    assert turn_max > 0.15


@pytest.mark.slow
def test_identified_lead_cuts_the_turn_error(lag_off, lag_identified):
    step, turn_rms, turn_max = lag_identified
    response = step.attitude_response.estimate()
    # halved P: a first-order time constant near 1 / 3.25 s; the fit shares it between
    # lag and delay (measured tau 0.18 s + delay 0.10 s)
    assert response.identified
    assert 0.18 < response.lead_s < 0.45
    # measured 0.097 -> 0.055 m RMS (-44 %), peak 0.196 -> 0.123 m
    assert turn_rms < 0.75 * lag_off[1]
    assert turn_max < 0.85 * lag_off[2]


@pytest.mark.slow
def test_rate_feed_forward_cuts_the_turn_error_where_the_stack_uses_it(scenario):
    # ArduCopter adds the body rates to its attitude loop (PX4 drops roll/pitch rates)
    _off, off_rms, _off_max = _fly(scenario, personality="ardupilot")
    _on, on_rms, _on_max = _fly(scenario, "control.rate_feedforward=true", personality="ardupilot")
    # measured 0.152 -> 0.107 m RMS (-29 %)
    assert on_rms < 0.8 * off_rms
