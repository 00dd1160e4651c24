"""HoverThrustEstimator on a vertical point mass whose thrust map is 20 % weaker
than the datasheet, with motor lag and a noisy accelerometer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.estimation import GRAVITY_MPS2, HoverThrustConfig, HoverThrustEstimator

DT_S = 0.01


def hover_flight(est, true_k_n, mass_fn, duration_s, seed=0, tilt_rad=0.0):
    """Altitude hold by a PD law that uses the estimator's own thrust map."""
    rng = np.random.default_rng(seed)
    z, vz, thrust_n_actual = 0.0, 0.0, mass_fn(0.0) * GRAVITY_MPS2
    t = 0.0
    history = []
    for _ in range(round(duration_s / DT_S)):
        mass = mass_fn(t)
        z_ref = 0.5 * math.sin(0.3 * t)
        desired_force_n = mass * (GRAVITY_MPS2 + 2.0 * (z_ref - z) - 2.5 * vz)
        thrust_norm = est.thrust_to_normalised(desired_force_n / math.cos(tilt_rad))
        thrust_norm = min(max(thrust_norm, 0.0), 1.0)
        # motors: first order, 50 ms
        thrust_n_actual += (1 - math.exp(-DT_S / 0.05)) * (true_k_n * thrust_norm - thrust_n_actual)
        accel = thrust_n_actual * math.cos(tilt_rad) / mass - GRAVITY_MPS2
        vz += accel * DT_S
        z += vz * DT_S
        t += DT_S
        measured = accel + rng.normal(0.0, 0.5)
        est.update(DT_S, thrust_norm, math.cos(tilt_rad), measured, mass)
        history.append((t, z - z_ref))
    return np.array(history)


def test_learns_a_weaker_thrust_map():
    cfg = HoverThrustConfig(max_thrust_n=600.0)
    est = HoverThrustEstimator(cfg)
    true_k = 0.8 * 600.0
    hover_flight(est, true_k, lambda t: 30.0, 60.0)
    assert est.thrust_scale_n == pytest.approx(true_k, rel=0.03)
    # hover thrust is the normalised command that balances gravity
    assert est.hover_thrust_norm(30.0) == pytest.approx(30.0 * GRAVITY_MPS2 / true_k, rel=0.03)


def test_thrust_scale_is_mass_independent_while_the_tank_drains():
    cfg = HoverThrustConfig(max_thrust_n=600.0)
    est = HoverThrustEstimator(cfg)
    true_k = 540.0
    hover_flight(est, true_k, lambda t: 36.0 - 0.1 * t, 120.0, seed=3)
    assert est.thrust_scale_n == pytest.approx(true_k, rel=0.03)
    assert est.hover_thrust_norm(24.0) == pytest.approx(24.0 * GRAVITY_MPS2 / true_k, rel=0.03)


def test_tilted_flight_does_not_bias_the_estimate():
    est = HoverThrustEstimator(HoverThrustConfig(max_thrust_n=600.0))
    hover_flight(est, 500.0, lambda t: 30.0, 60.0, tilt_rad=0.3)
    assert est.thrust_scale_n == pytest.approx(500.0, rel=0.03)


def test_no_learning_on_the_ground_or_from_garbage():
    est = HoverThrustEstimator(HoverThrustConfig(max_thrust_n=600.0))
    assert not est.update(DT_S, 0.5, 1.0, 0.0, 30.0, airborne=False)
    assert not est.update(DT_S, math.nan, 1.0, 0.0, 30.0)
    assert not est.update(DT_S, 0.5, 1.0, 20.0, 30.0)  # violent manoeuvre
    assert est.thrust_scale_n == 600.0


def test_estimate_is_bounded_around_the_prior():
    cfg = HoverThrustConfig(max_thrust_n=600.0, max_deviation_fraction=0.2)
    est = HoverThrustEstimator(cfg)
    for _ in range(5000):  # the vehicle "hovers" at thrust 0.9: k would be ~330 N for 30 kg
        est.update(DT_S, 0.9, 1.0, 0.0, 30.0)
    assert est.thrust_scale_n == pytest.approx(600.0 * 0.8)


def test_starting_from_the_autopilots_hover_asks_for_the_thrust_it_flies():
    # the profile sizes a 920 N vehicle; the autopilot hovers this 34 kg one at 0.5
    est = HoverThrustEstimator(HoverThrustConfig(max_thrust_n=920.0))
    assert est.hover_thrust_norm(34.0) == pytest.approx(0.3626, abs=1e-3)
    assert est.start_from_hover(0.5, 34.0)
    assert est.hover_thrust_norm(34.0) == pytest.approx(0.5)
    assert est.prior_n == pytest.approx(34.0 * GRAVITY_MPS2 / 0.5)
    # the learning bounds moved with it: a true k 30 % above the new prior is reachable
    true_k = 1.3 * est.prior_n
    hover_flight(est, true_k, lambda t: 34.0, 60.0)
    assert est.thrust_scale_n == pytest.approx(true_k, rel=0.05)


@pytest.mark.parametrize(
    ("hover", "tilt_cos"), [(0.02, 1.0), (0.99, 1.0), (math.nan, 1.0), (0.5, 0.3)]
)
def test_an_implausible_autopilot_hover_keeps_the_prior(hover, tilt_cos):
    est = HoverThrustEstimator(HoverThrustConfig(max_thrust_n=920.0))
    assert not est.start_from_hover(hover, 34.0, tilt_cos)
    assert est.thrust_scale_n == 920.0


def test_one_noisy_first_sample_after_taking_over_in_the_air_does_not_move_k():
    """The first acceleration after a take-over comes from one velocity difference
    (noise of metres per second squared): with the wide prior of ``start_from_hover``,
    learning from it unfiltered moved k by 14 % in one tick, a thrust step of 0.07."""
    est = HoverThrustEstimator(HoverThrustConfig(max_thrust_n=920.0))
    assert est.start_from_hover(0.36, 34.0)
    prior = est.thrust_scale_n
    rng = np.random.default_rng(1)
    # the first sample a -2 m/s^2 spike, then a true hover with accelerometer noise, 1 s
    accels = [-2.0, *rng.normal(0.0, 0.5, 100)]
    largest_step = 0.0
    for accel in accels:
        before = est.hover_thrust_norm(34.0)
        est.update(DT_S, 0.36, 1.0, accel, 34.0)
        largest_step = max(largest_step, abs(est.hover_thrust_norm(34.0) - before))
    assert abs(est.thrust_scale_n / prior - 1.0) < 0.02
    assert largest_step < 0.005
