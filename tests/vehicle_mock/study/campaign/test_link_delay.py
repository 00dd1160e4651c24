"""AIPI-SMC through a 50 ms link (each way) with and without knowing its round trip:
the campaign's still-air cell at fill 100 %, in lockstep."""

import shutil

import numpy as np
import pytest

from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.run import RunConfig, flat_metrics, simulate_run
from vehicle_mock.study.gain_files import default_gains_path, vehicle_gains_dir

DURATION_S = 20.0


@pytest.fixture(scope="module")
def hand_defaults(tmp_path_factory):
    """A gains folder holding the hand defaults, the gains the figures below were
    measured with: these tests are on the delay handling, not on a gain set. (The
    tuned aipi_smc.toml, measured the same way: XTE p95 1.05 -> 0.057 m, height p95
    1.31 -> 0.076 m, saturated 93 % -> 5.4 %.)"""
    folder = tmp_path_factory.mktemp("hand-defaults")
    source = default_gains_path("aipi_smc", vehicle_gains_dir("sprayer-30kg"))
    shutil.copy(source, folder / "aipi_smc.toml")
    return folder


def _run(cell, known, gains_dir):
    config = RunConfig(gains_dir=gains_dir, duration_s=DURATION_S, link_delay_known=known)
    result, events = simulate_run(RunSpec("aipi_smc", cell, 0), config)
    assert result.diverged is None
    return result, events


def _metrics(cell, known, gains_dir):
    return flat_metrics(*_run(cell, known, gains_dir))


def test_knowing_the_round_trip_ends_aipi_smcs_limit_cycle_under_latency(hand_defaults):
    cell = Cell(fill=1.0, latency_s=0.05, wind_mps=0.0)
    blind, aware = _metrics(cell, False, hand_defaults), _metrics(cell, True, hand_defaults)
    # measured (seeds 0-2): XTE p95 0.50-0.72 -> 0.075 m, height p95 0.58-0.69 -> 0.05 m,
    # saturated up to 84 % -> 1 %
    assert blind["xte_p95_m"] > 0.4  # the limit cycle this guards against
    assert aware["xte_p95_m"] < 0.25 * blind["xte_p95_m"]
    assert aware["xte_p95_m"] < 0.12
    assert aware["height_err_p95_m"] < 0.4 * blind["height_err_p95_m"]
    assert aware["height_err_p95_m"] < 0.12
    assert aware["saturated_fraction"] < 0.05


def test_without_latency_the_tick_flies_as_before(hand_defaults):
    cell = Cell(fill=1.0, latency_s=0.0, wind_mps=0.0)
    (aware, _), (blind, _) = _run(cell, True, hand_defaults), _run(cell, False, hand_defaults)
    np.testing.assert_array_equal(aware.trace.position_enu_m, blind.trace.position_enu_m)
    np.testing.assert_array_equal(aware.trace.q_sp_body_to_enu, blind.trace.q_sp_body_to_enu)
    np.testing.assert_array_equal(aware.trace.thrust_sp_n, blind.trace.thrust_sp_n)
