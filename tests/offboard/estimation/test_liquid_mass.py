"""TankMassEstimator against a physical tank: a first-order pump that runs dry,
a flow 10 % above the datasheet, and a level sensor disturbed by slosh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.configuration import ConfigError, validate_config
from offboard.estimation import (
    LPM_TO_LPS,
    TankEstimatorConfig,
    TankFault,
    TankMassEstimator,
)

DT_S = 0.01
READING_PERIOD_S = 0.5  # FUEL_STATUS / MQTT at 2 Hz


class TruthTank:
    """The physical tank the estimator does not see: true pump and flow error."""

    def __init__(self, volume_l: float, tau_s: float = 0.4, flow_scale: float = 0.10) -> None:
        self.volume_l = volume_l
        self.flow_lpm = 0.0
        self.tau_s = tau_s
        self.flow_scale = flow_scale

    def step(self, dt_s: float, command_lpm: float) -> None:
        target = command_lpm if self.volume_l > 0.0 else 0.0
        self.flow_lpm += (1.0 - math.exp(-dt_s / self.tau_s)) * (target - self.flow_lpm)
        out_l = self.flow_lpm * (1.0 + self.flow_scale) * LPM_TO_LPS * dt_s
        self.volume_l = max(self.volume_l - out_l, 0.0)
        if self.volume_l == 0.0:
            self.flow_lpm = 0.0


def sensor(truth: TruthTank, t_s: float, rng: np.random.Generator) -> float:
    # slosh makes the free surface rock at ~1.2 Hz, plus electrical noise
    return truth.volume_l + 0.2 * math.sin(2 * math.pi * 1.2 * t_s) + rng.normal(0.0, 0.1)


def fly(
    est,
    truth,
    duration_s,
    command_lpm,
    rng,
    t0_s=0.0,
    reading=None,
    errors=None,
    period_s=READING_PERIOD_S,
):
    """Advance truth and estimator together; ``reading(t, truth)`` -> value or None."""
    steps = round(duration_s / DT_S)
    next_reading_t = t0_s
    t_s = t0_s
    for _ in range(steps):
        truth.step(DT_S, command_lpm)
        est.predict(DT_S, command_lpm)
        t_s += DT_S
        if t_s >= next_reading_t:
            next_reading_t += period_s
            value = sensor(truth, t_s, rng) if reading is None else reading(t_s, truth)
            if value is not None:
                est.update_level(t_s, value, "test")
        if errors is not None:
            errors.append(est.estimate.liquid_volume_l - truth.volume_l)
    return t_s


@pytest.fixture
def cfg() -> TankEstimatorConfig:
    return TankEstimatorConfig(capacity_l=16.0, density_kg_per_l=1.05, dry_mass_kg=22.0)


def test_full_drain_tracks_truth_learns_flow_error_and_stops_at_empty(cfg):
    rng = np.random.default_rng(1)
    truth = TruthTank(16.0)
    est = TankMassEstimator(cfg)
    errors: list[float] = []
    t = fly(est, truth, 5.0, 0.0, rng, errors=errors)  # on the ground, pump off
    # 16 L at 6 L/min * 1.1 drains in ~145 s
    t = fly(est, truth, 170.0, 6.0, rng, t0_s=t, errors=errors)
    e = est.estimate
    assert truth.volume_l == 0.0
    assert e.liquid_volume_l < 0.2
    assert e.liquid_mass_rate_kgps == 0.0  # dry: no flow, no mass change
    assert e.pump_flow_lpm == 0.0
    assert np.max(np.abs(errors)) < 0.6  # litres, against a +-0.3 L slosh reading
    assert np.sqrt(np.mean(np.square(errors))) < 0.2
    assert e.flow_scale == pytest.approx(0.10, abs=0.04)
    assert e.healthy and e.fault is TankFault.NONE
    assert e.total_mass_kg == pytest.approx(cfg.dry_mass_kg + e.liquid_mass_kg)


def test_mass_rate_matches_the_physical_drain_while_spraying(cfg):
    rng = np.random.default_rng(2)
    truth = TruthTank(16.0)
    est = TankMassEstimator(cfg)
    fly(est, truth, 60.0, 5.0, rng)
    true_rate_kgps = -5.0 * 1.1 * LPM_TO_LPS * cfg.density_kg_per_l
    assert est.estimate.liquid_mass_rate_kgps == pytest.approx(true_rate_kgps, rel=0.05)


def test_pump_model_is_first_order(cfg):
    est = TankMassEstimator(cfg)
    tau = cfg.pump_time_constant_s
    steps = round(tau / DT_S)
    for _ in range(steps):
        est.predict(DT_S, 4.0)
    assert est.estimate.pump_flow_lpm == pytest.approx(4.0 * (1 - math.exp(-1)), rel=1e-6)


def test_pump_off_conserves_mass_without_readings(cfg):
    est = TankMassEstimator(cfg.model_copy(update={"initial_volume_l": 9.0}))
    for _ in range(1000):
        est.predict(DT_S, 0.0)
    assert est.estimate.liquid_volume_l == 9.0
    assert est.estimate.liquid_mass_rate_kgps == 0.0
    assert est.estimate.fault is TankFault.NO_DATA and not est.estimate.healthy


def test_dropout_goes_stale_and_the_model_carries_the_estimate(cfg):
    rng = np.random.default_rng(3)
    truth = TruthTank(16.0)
    est = TankMassEstimator(cfg)
    t = fly(est, truth, 40.0, 6.0, rng)
    assert est.estimate.healthy
    errors: list[float] = []
    t = fly(est, truth, 30.0, 6.0, rng, t0_s=t, reading=lambda t, tr: None, errors=errors)
    assert est.estimate.fault is TankFault.STALE
    # the learned flow error keeps the open-loop model close over 30 s of dropout
    assert abs(errors[-1]) < 0.3
    fly(est, truth, 5.0, 6.0, rng, t0_s=t)
    assert est.estimate.fault is TankFault.NONE


# FUEL_STATUS / MQTT at 2 Hz, and the 10 Hz the flight asks for: every frozen reading
# until the fault is caught teaches the flow scale that the pump moves nothing
@pytest.mark.parametrize("period_s", [READING_PERIOD_S, 0.1])
def test_frozen_sensor_is_caught_and_ignored(cfg, period_s):
    rng = np.random.default_rng(4)
    truth = TruthTank(16.0)
    est = TankMassEstimator(cfg)
    t = fly(est, truth, 60.0, 6.0, rng, period_s=period_s)
    frozen_value = sensor(truth, t, rng)
    learned_flow_scale = est.estimate.flow_scale
    errors: list[float] = []
    faults: list[TankFault] = []

    def frozen(t_s, tr):
        faults.append(est.fault)
        return frozen_value

    fly(est, truth, 30.0, 6.0, rng, t0_s=t, reading=frozen, errors=errors, period_s=period_s)
    assert est.estimate.fault is TankFault.STUCK
    # caught within the window plus two readings, while the true level fell ~3 L
    first_stuck = faults.index(TankFault.STUCK) * period_s
    assert first_stuck <= cfg.stuck_window_s + 2 * period_s
    assert truth.volume_l < frozen_value - 2.8
    assert abs(errors[-1]) < 0.5
    # what the pump model learned before the freeze is what it flies on after it
    assert est.estimate.flow_scale == pytest.approx(learned_flow_scale, abs=0.01)


def test_frozen_reading_with_pump_off_is_not_a_fault(cfg):
    est = TankMassEstimator(cfg)
    truth = TruthTank(12.0)
    rng = np.random.default_rng(5)
    fly(est, truth, 30.0, 0.0, rng, reading=lambda t, tr: 12.0)
    assert est.estimate.fault is TankFault.NONE


def test_single_jump_is_rejected(cfg):
    rng = np.random.default_rng(6)
    truth = TruthTank(16.0)
    est = TankMassEstimator(cfg)
    t = fly(est, truth, 20.0, 6.0, rng)
    before = est.estimate.liquid_volume_l
    assert not est.update_level(t + 0.1, truth.volume_l - 6.0)
    assert est.estimate.fault is TankFault.JUMP
    assert est.estimate.liquid_volume_l == before
    fly(est, truth, 2.0, 6.0, rng, t0_s=t + 0.2)
    assert est.estimate.fault is TankFault.NONE


@pytest.mark.parametrize("bad", [math.nan, math.inf, -3.0, 30.0])
def test_out_of_range_readings_are_rejected(cfg, bad):
    est = TankMassEstimator(cfg.model_copy(update={"initial_volume_l": 10.0}))
    est.update_level(0.0, 10.0)
    assert not est.update_level(1.0, bad)
    assert est.estimate.fault is TankFault.OUT_OF_RANGE
    assert est.estimate.liquid_volume_l == pytest.approx(10.0, abs=1e-9)


def test_wrong_start_volume_is_reanchored_by_consistent_readings(cfg):
    est = TankMassEstimator(cfg.model_copy(update={"initial_volume_l": 16.0}))
    truth = TruthTank(8.0)
    rng = np.random.default_rng(7)
    fly(est, truth, 10.0, 0.0, rng)
    assert est.estimate.liquid_volume_l == pytest.approx(8.0, abs=0.3)
    assert est.estimate.healthy


def test_first_reading_anchors_when_no_start_volume(cfg):
    est = TankMassEstimator(cfg)
    assert est.update_level(0.5, 7.5)
    assert est.estimate.liquid_volume_l == 7.5


def test_old_or_repeated_stamps_are_ignored(cfg):
    est = TankMassEstimator(cfg)
    est.update_level(1.0, 7.5)
    assert not est.update_level(1.0, 7.4)
    assert not est.update_level(0.5, 7.4)
    assert est.estimate.readings_accepted == 1


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="capacity_l"):
        validate_config(TankEstimatorConfig, {"capacity_l": -1}, "tank")
    with pytest.raises(ConfigError, match="initial_volume_l"):
        validate_config(TankEstimatorConfig, {"capacity_l": 5, "initial_volume_l": 6}, "tank")


def test_fixed_volume_is_not_drained_by_the_pump_and_ignores_readings(cfg):
    est = TankMassEstimator(cfg)
    est.fix_volume(0.0)  # a vehicle without a tank
    for step in range(1000):
        est.predict(DT_S, 8.0)  # the pump is commanded (a spraying mission), 10 s
        if step % 50 == 0:
            est.update_level(step * DT_S, 12.0, "test")  # a stray reading
    estimate = est.estimate
    assert est.fixed
    assert estimate.liquid_volume_l == 0.0
    assert estimate.total_mass_kg == pytest.approx(cfg.dry_mass_kg)
    assert estimate.liquid_mass_rate_kgps == 0.0
    assert estimate.healthy


def test_model_only_without_readings_drains_from_full(cfg):
    est = TankMassEstimator(cfg)
    for _ in range(6000):
        est.predict(DT_S, 8.0)  # one minute at 8 L/min
    estimate = est.estimate
    assert estimate.fault is TankFault.NO_DATA
    assert estimate.liquid_volume_l == pytest.approx(16.0 - 8.0, abs=0.1)


def test_fixed_volume_outside_the_tank_is_refused(cfg):
    with pytest.raises(ValueError, match="fixed volume"):
        TankMassEstimator(cfg).fix_volume(cfg.capacity_l + 1.0)
