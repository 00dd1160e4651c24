"""ControlStep through a link with a round trip: the observers get the command that
produced the state received, the law the state predicted to when its command lands."""

import math

import numpy as np
import pytest

from offboard.app.step import ControlStep, LinkDelay, StepLimits
from offboard.estimation import (
    HoverThrustConfig,
    HoverThrustEstimator,
    TankEstimatorConfig,
    TankMassEstimator,
)
from offboard.estimation.delay import PredictorConfig
from offboard.frames import quat_from_euler, quat_to_rotation_matrix
from offboard.missions import HoverReference
from offboard.state import VehicleState

DT = 0.01


class Recording:
    """A law whose thrust changes every tick (so each tick's command is told apart)
    and that keeps every input it is handed."""

    def __init__(self) -> None:
        self.inputs = []

    def reset(self) -> None:
        self.inputs.clear()

    def step(self, inp):
        self.inputs.append(inp)
        k = len(self.inputs)
        return np.array([0.3 * math.sin(k), 0.2, inp.mass_kg * 9.80665 + 2.0 * k])


def _step(link):
    return ControlStep(
        Recording(),
        HoverThrustEstimator(HoverThrustConfig(max_thrust_n=900.0)),
        StepLimits(math.radians(30.0), 0.05, 0.9, math.radians(200.0)),
        learn_thrust=False,
        link=link,
    )


def _states(count):
    rng = np.random.default_rng(5)
    out = []
    for k in range(count):
        q = quat_from_euler(*rng.normal(0.0, 0.05, 2), 0.1)
        out.append(VehicleState(k * DT, k * DT, rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.5, 3),
                                q, np.zeros(3), k * DT))  # fmt: skip
    return out


def _fly(step, states):
    mass = TankMassEstimator(TankEstimatorConfig(capacity_l=16, dry_mass_kg=18.0)).estimate
    ref = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0])).sample(0.0)
    return [step.compute(DT, s, ref, mass) for s in states], mass


def test_no_delay_hands_the_law_the_measured_state_and_the_last_thrust():
    states = _states(6)
    plain, delayed_zero = _step(None), _step(LinkDelay(delay_s=0.0, measured=True))
    delayed_zero.set_link_delay(float("nan"))  # no round trip measured yet
    a, _ = _fly(plain, states)
    b, _ = _fly(delayed_zero, states)
    for ca, cb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ca.q_body_to_enu, cb.q_body_to_enu)
        assert ca.thrust_norm == cb.thrust_norm
    for k, inp in enumerate(plain.controller.inputs):
        s = states[k]
        np.testing.assert_array_equal(inp.xi[0::2], s.position_enu_m)
        np.testing.assert_array_equal(inp.xi[1::2], s.velocity_enu_mps)
        if k:
            z = quat_to_rotation_matrix(s.q_body_to_enu)[:, 2]
            expected = z * a[k - 1].thrust_norm * 900.0
            np.testing.assert_allclose(inp.applied_input_prev, expected, rtol=1e-15)


def test_the_observer_gets_the_thrust_sent_one_round_trip_before_the_last():
    states = _states(12)
    step = _step(LinkDelay(delay_s=0.03, mode="align"))  # 3 ticks
    commands, _ = _fly(step, states)
    inputs = step.controller.inputs
    for k in range(4):
        assert inputs[k].applied_input_prev is None  # the link has not delivered yet
    for k in range(4, 12):
        z = quat_to_rotation_matrix(states[k].q_body_to_enu)[:, 2]
        expected = z * commands[k - 4].thrust_norm * 900.0
        np.testing.assert_allclose(inputs[k].applied_input_prev, expected, rtol=1e-12)
        np.testing.assert_array_equal(inputs[k].xi[1::2], states[k].velocity_enu_mps)


def test_the_prediction_is_never_taken_for_a_disturbance():
    """An observer fed the predicted velocity and the shifted input sees the residual it
    would see on the measured velocity with the aligned input."""
    states = _states(20)
    step = _step(LinkDelay(delay_s=0.05, predictor=PredictorConfig(residual_filter_s=0.2)))
    commands, mass = _fly(step, states)
    inputs = step.controller.inputs
    m = mass.total_mass_kg
    assert not np.allclose(inputs[10].xi[1::2], states[10].velocity_enu_mps)  # predicted
    for k in range(8, 20):
        z = quat_to_rotation_matrix(states[k].q_body_to_enu)[:, 2]
        aligned = z * commands[k - 6].thrust_norm * 900.0
        seen_pred = (inputs[k].xi[1::2] - inputs[k - 1].xi[1::2]) / DT - (
            inputs[k].applied_input_prev / m
        )
        seen_meas = (states[k].velocity_enu_mps - states[k - 1].velocity_enu_mps) / DT - (
            aligned / m
        )
        np.testing.assert_allclose(seen_pred, seen_meas, rtol=0, atol=1e-8)


def test_a_measured_round_trip_sets_the_delay_within_bounds():
    step = _step(LinkDelay(measured=True, max_delay_s=0.2))
    assert step.delay_ticks(DT) == 0
    step.set_link_delay(0.052)
    assert step.delay_ticks(DT) == 5
    step.set_link_delay(3.0)
    assert step.link_delay_s == pytest.approx(0.2)
    fixed = _step(LinkDelay(delay_s=0.04))
    fixed.set_link_delay(0.1)  # a fixed delay is not overridden
    assert fixed.delay_ticks(DT) == 4


def test_the_profile_sets_the_link_delay_fixed_or_measured():
    from pathlib import Path

    from offboard.app.controllers import build_control_step
    from offboard.configuration import ConfigError
    from offboard.profile import apply_overrides, load_profile

    base = load_profile(Path(__file__).resolve().parents[3] / "configs" / "sim-px4")
    assert build_control_step(base, None).delay_ticks(DT) == 0  # default: none
    fixed = build_control_step(apply_overrides(base, ["control.link_delay_s=0.1"]), None)
    assert fixed.delay_ticks(DT) == 10 and fixed.link.mode == "predict"
    measured = build_control_step(apply_overrides(base, ['control.link_delay_s="measured"']), None)
    assert measured.link.measured and measured.delay_ticks(DT) == 0
    measured.set_link_delay(0.03)
    assert measured.delay_ticks(DT) == 3
    for bad in ("control.link_delay_s=0.9", 'control.link_delay_s="sometimes"'):
        with pytest.raises(ConfigError, match=r"control\.link_delay_s"):
            apply_overrides(base, [bad])
