"""The link-delay predictor against a point mass flown through a delayed link."""

import numpy as np
import pytest

from offboard.estimation import GRAVITY_MPS2
from offboard.estimation.delay import CommandHistory, PredictorConfig, SentCommand, StatePredictor

DT = 0.01
MASS = 20.0


def _fly(forces, disturbance=(0.0, 0.0, 0.0)):
    """Exact point-mass states at every tick under zero-order-held world forces."""
    p, v = np.array([1.0, -2.0, 5.0]), np.array([0.5, 0.2, -0.1])
    states = [(p.copy(), v.copy())]
    for force in forces:
        a = force / MASS + np.asarray(disturbance) - np.array([0.0, 0.0, GRAVITY_MPS2])
        p = p + v * DT + 0.5 * a * DT * DT
        v = v + a * DT
        states.append((p.copy(), v.copy()))
    return states


@pytest.mark.parametrize("constant", [True, False])
def test_the_prediction_recovers_the_undelayed_state_of_a_point_mass(constant):
    rng = np.random.default_rng(3)
    hover = np.array([0.0, 0.0, MASS * GRAVITY_MPS2])
    forces = [
        hover + (np.array([8.0, -5.0, 3.0]) if constant else rng.normal(0.0, 10.0, 3))
        for _ in range(200)
    ]
    states = _fly(forces)
    n = 10  # round trip 0.1 s at 100 Hz
    predictor = StatePredictor(PredictorConfig(residual_filter_s=0.0))
    sent = [SentCommand(f, None, 0.0, MASS, DT) for f in forces]
    for k in range(n, 200):
        # received now (tick k): the state of tick k - n; in flight: commands k-n..k-1
        p_meas, v_meas = states[k - n]
        p, v = predictor.predict(p_meas, v_meas, sent[k - n : k])
        np.testing.assert_allclose(p, states[k][0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(v, states[k][1], rtol=0, atol=1e-9)


def test_the_residual_learns_a_constant_disturbance_the_force_model_misses():
    hover = np.array([0.0, 0.0, MASS * GRAVITY_MPS2])
    disturbance = np.array([0.8, -0.4, 0.3])
    forces = [hover] * 600
    states = _fly(forces, disturbance)
    predictor = StatePredictor(PredictorConfig(residual_filter_s=0.3))
    sent = [SentCommand(f, None, 0.0, MASS, DT) for f in forces]
    n = 5
    for k in range(n, 600):
        predictor.observe(DT, states[k - n][1], forces[k - n - 1], MASS)
    np.testing.assert_allclose(predictor.residual_mps2, disturbance, atol=1e-6)
    p, v = predictor.predict(*states[590], sent[590:595])
    np.testing.assert_allclose(p, states[595][0], atol=1e-6)
    np.testing.assert_allclose(v, states[595][1], atol=1e-6)


def test_the_prediction_is_bounded_and_checked():
    predictor = StatePredictor(PredictorConfig(max_accel_mps2=5.0))
    wild = SentCommand(np.array([1e6, 0.0, 0.0]), None, 0.0, MASS, DT)
    _, v = predictor.predict(np.zeros(3), np.zeros(3), [wild] * 10)
    assert np.linalg.norm(v) == pytest.approx(5.0 * 10 * DT)
    with pytest.raises(ValueError, match="not finite"):
        predictor.predict(np.array([np.nan, 0, 0]), np.zeros(3), [wild])


def test_the_history_reaches_back_by_ticks():
    history = CommandHistory(4)
    for i in range(6):
        history.push(SentCommand(np.zeros(3), float(i), 0.0, MASS, DT))
    assert history.ago(0).thrust_n == 5.0
    assert history.ago(3).thrust_n == 2.0
    assert history.ago(4) is None
    assert [c.thrust_n for c in history.newest(2)] == [4.0, 5.0]
    assert history.newest(0) == []
