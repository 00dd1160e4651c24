"""The attitude-response estimator against a simulated first-order-plus-delay autopilot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.estimation.attitude_response import (
    AttitudeResponseConfig,
    AttitudeResponseEstimator,
    tilt_vector,
)
from offboard.frames import quat_from_euler

DT = 0.01


def _commands(n: int, seed: int) -> np.ndarray:
    """Tilt commands as a position controller in turns makes them: steps held 0.3..1.5 s,
    smoothed, up to 0.15 rad on each axis."""
    rng = np.random.default_rng(seed)
    u = np.zeros((n, 2))
    level = np.zeros(2)
    hold = 0
    for k in range(n):
        if hold <= 0:
            level = rng.uniform(-0.15, 0.15, 2)
            hold = int(rng.uniform(0.3, 1.5) / DT)
        hold -= 1
        u[k] = level if k == 0 else u[k - 1] + 0.3 * (level - u[k - 1])
    return u


def _respond(u: np.ndarray, tau_s: float, delay_s: float, noise_rad: float, seed: int):
    """The autopilot's tilt, integrated at 1 kHz from the held commands, sampled at DT."""
    rng = np.random.default_rng(seed + 1)
    sub = 10
    h = DT / sub
    delay_steps = round(delay_s / h)
    fine_u = np.repeat(u, sub, axis=0)
    y = np.zeros(2)
    out = np.zeros_like(u)
    for j in range(len(fine_u)):
        if j % sub == 0:
            out[j // sub] = y
        src = fine_u[j - delay_steps] if j >= delay_steps else fine_u[0] * 0.0
        y = y + h / tau_s * (src - y)
    return out + rng.normal(0.0, noise_rad, out.shape)


def _identify(tau_s: float, delay_s: float, noise_rad: float = 0.0, seconds: float = 30.0):
    n = int(seconds / DT)
    u = _commands(n, seed=3)
    y = _respond(u, tau_s, delay_s, noise_rad, seed=3)
    est = AttitudeResponseEstimator(AttitudeResponseConfig(dt_s=DT))
    for k in range(1, n):
        est.update(u[k - 1], y[k])
    return est.estimate()


@pytest.mark.parametrize(
    ("tau_s", "delay_s"), [(0.15, 0.0), (0.15, 0.05), (0.31, 0.03), (0.08, 0.1)]
)
def test_recovers_time_constant_and_delay(tau_s, delay_s):
    r = _identify(tau_s, delay_s)
    assert r.identified
    assert r.tau_s == pytest.approx(tau_s, rel=0.15)
    assert r.delay_s == pytest.approx(delay_s, abs=0.15 * max(delay_s, 0.02) + 1e-9)
    assert r.lead_s == pytest.approx(tau_s + delay_s, rel=0.15)


def test_measurement_noise_does_not_bias_the_fit():
    # 0.3 deg of attitude noise, about what an EKF's attitude carries in forward flight
    r = _identify(0.2, 0.04, noise_rad=math.radians(0.3))
    assert r.identified
    assert r.tau_s == pytest.approx(0.2, rel=0.15)
    assert r.delay_s == pytest.approx(0.04, abs=0.011)


def test_a_steady_command_teaches_nothing_and_keeps_the_prior():
    cfg = AttitudeResponseConfig(dt_s=DT, tau_prior_s=0.17, delay_prior_s=0.02)
    est = AttitudeResponseEstimator(cfg)
    rng = np.random.default_rng(0)
    u = np.array([0.05, -0.02])
    for _ in range(3000):  # a steady lean into the wind, measured with noise
        est.update(u, u + rng.normal(0.0, 0.002, 2))
    r = est.estimate()
    assert r.exciting_samples == 0
    assert not r.identified
    assert (r.tau_s, r.delay_s) == (0.17, 0.02)


def test_what_was_learned_survives_a_long_hover():
    n = 3000
    u = _commands(n, seed=5)
    y = _respond(u, 0.25, 0.02, 0.0, seed=5)
    est = AttitudeResponseEstimator(AttitudeResponseConfig(dt_s=DT))
    for k in range(1, n):
        est.update(u[k - 1], y[k])
    before = est.estimate()
    for _ in range(6000):  # a minute of hover at the last attitude
        est.update(y[-1], y[-1])
    after = est.estimate()
    assert after.tau_s == pytest.approx(before.tau_s, rel=1e-6)
    assert after.delay_s == before.delay_s


def test_estimates_stay_within_the_bounds():
    cfg = AttitudeResponseConfig(dt_s=DT, tau_min_s=0.05, tau_max_s=0.4, delay_max_s=0.05)
    n = 2000
    u = _commands(n, seed=7)
    y = _respond(u, 0.9, 0.12, 0.0, seed=7)  # slower and later than the bounds allow
    est = AttitudeResponseEstimator(cfg)
    for k in range(1, n):
        est.update(u[k - 1], y[k])
    r = est.estimate()
    assert 0.05 <= r.tau_s <= 0.4
    assert 0.0 <= r.delay_s <= 0.05


def test_invalid_config_names_the_field():
    with pytest.raises(ValueError, match="tau_prior_s"):
        AttitudeResponseConfig(dt_s=DT, tau_prior_s=2.0)


def test_tilt_vector_points_where_the_thrust_leans():
    # FLU pitch forward (nose down) facing east leans the thrust east (+x ENU)
    t = tilt_vector(quat_from_euler(0.0, 0.1, 0.0))
    assert t[0] == pytest.approx(math.sin(0.1))
    assert t[1] == pytest.approx(0.0, abs=1e-12)
