"""Paired bootstrap CIs against cases with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from vehicle_mock.study.campaign.stats import paired_mean_diff_ci, worst_case_cis, worst_cell


def test_identical_samples_give_a_narrow_interval_around_zero():
    a = np.random.default_rng(1).normal(0.2, 0.05, 200)
    ci = paired_mean_diff_ci(a, a.copy())
    assert ci.low <= 0.0 <= ci.high
    assert ci.high - ci.low < 1e-12


def test_a_constant_shift_gives_the_shift_whatever_the_spread():
    b = np.random.default_rng(2).lognormal(-2.0, 0.8, 150)  # widely spread samples
    ci = paired_mean_diff_ci(b - 0.03, b)
    assert ci.estimate == pytest.approx(-0.03)
    assert ci.low == pytest.approx(-0.03) and ci.high == pytest.approx(-0.03)


def test_noisy_differences_cover_the_true_mean_with_the_normal_width():
    rng = np.random.default_rng(3)
    b = rng.normal(1.0, 0.5, 400)
    a = b + rng.normal(0.1, 1.0, 400)  # paired differences ~ N(0.1, 1)
    ci = paired_mean_diff_ci(a, b)
    assert ci.low < 0.1 < ci.high
    assert ci.high - ci.low == pytest.approx(2 * 1.96 / np.sqrt(400), rel=0.2)


def test_pairs_with_a_missing_value_are_dropped():
    a = np.array([1.0, np.nan, 3.0])
    b = np.array([0.0, 5.0, 1.0])
    assert paired_mean_diff_ci(a, b).estimate == pytest.approx(1.5)


def test_worst_case_reduction_of_a_halved_controller_is_one_half():
    rng = np.random.default_rng(4)
    b = rng.uniform(0.1, 1.0, size=(12, 5))  # (cells, seeds)
    a = 0.5 * b
    cis = worst_case_cis(a, b)
    assert cis["b"].estimate == pytest.approx(np.max(b.mean(axis=1)))
    assert cis["reduction"].estimate == pytest.approx(0.5)
    # paired draws: every resample halves as well
    assert cis["reduction"].low == pytest.approx(0.5) and cis["reduction"].high == pytest.approx(
        0.5
    )
    assert not cis["a"].overlaps(cis["b"])


def test_worst_cell_is_the_largest_seed_mean():
    values = np.array([[0.1, 0.3], [0.5, 0.1], [np.nan, np.nan]])
    assert worst_cell(values) == pytest.approx(0.3)
