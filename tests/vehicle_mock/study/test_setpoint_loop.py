"""The setpoint-path study: the field's ControlStep flown through the mock's PX4-style
attitude/rate loops on the plant, in lockstep simulated time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from offboard.app.controllers import build_control_step, controller_for
from offboard.app.step import ControlStep
from offboard.estimation import GRAVITY_MPS2
from offboard.missions import HoverReference, ReferenceSample
from offboard.profile import load_profile
from offboard.wire import PX4
from vehicle_mock.study.scenario import InitialState, Scenario
from vehicle_mock.study.setpoint_loop import (
    DEFAULT_PROFILE,
    SetpointTick,
    simulate_setpoint,
)

HOVER_AT = (0.0, 0.0, 3.0)


@dataclass(frozen=True)
class _StepInX:
    """Hold ``HOVER_AT``, then (at ``at_s``) a point 1 m east: an unsmoothed step."""

    at_s: float = 1.0
    duration_s: float = 10.0

    def sample(self, t_s: float) -> ReferenceSample:
        position = np.array(HOVER_AT) + (np.array([1.0, 0.0, 0.0]) if t_s >= self.at_s else 0.0)
        zero = np.zeros(3)
        return ReferenceSample(position, zero, zero, 0.0, 0.0, False)


@pytest.fixture(scope="module")
def sprayer():
    from vehicle_mock.plant import load_vehicle

    return load_vehicle("sprayer-30kg")  # still air


def _scenario(vehicle, reference, duration_s: float) -> Scenario:
    return Scenario(
        name="setpoint_test", description="", vehicle=vehicle, reference=reference,
        duration_s=duration_s, initial_state=InitialState(position_enu_m=HOVER_AT),
    )  # fmt: skip


@pytest.mark.parametrize("controller", ["aipi_smc", "pid", "autopilot_cascade"])
def test_hovers_at_equilibrium_with_thrust_equal_to_weight(sprayer, controller):
    scenario = _scenario(sprayer, HoverReference(position_enu_m=HOVER_AT, duration_s=8.0), 8.0)
    result = simulate_setpoint(scenario, controller)
    trace = result.trace
    assert result.diverged is None
    settled = trace.t_s >= 4.0
    weight = trace.total_mass_true_kg[settled] * GRAVITY_MPS2
    # the thrust the autopilot allocated from the setpoint carries the weight
    np.testing.assert_allclose(trace.thrust_sp_n[settled], weight, rtol=0.02)
    error = np.linalg.norm(trace.position_enu_m - trace.position_ref_enu_m, axis=1)
    assert np.max(error[settled]) < 0.05
    tilt = np.arccos(np.clip(1 - 2 * (trace.q_body_to_enu[:, 1] ** 2
                                      + trace.q_body_to_enu[:, 2] ** 2), -1, 1))  # fmt: skip
    assert np.max(tilt[settled]) < np.radians(1.0)


@pytest.mark.parametrize("controller", ["aipi_smc", "pid", "autopilot_cascade"])
def test_tracks_a_one_metre_step_with_bounded_error(sprayer, controller):
    scenario = _scenario(sprayer, _StepInX(), 10.0)
    result = simulate_setpoint(scenario, controller)
    trace = result.trace
    assert result.diverged is None
    x_error = trace.position_enu_m[:, 0] - trace.position_ref_enu_m[:, 0]
    after = trace.t_s >= 1.0
    assert np.max(np.abs(x_error[after])) <= 1.0 + 1e-6  # never further than the step
    assert np.max(trace.position_enu_m[:, 0]) < 1.5  # overshoot below half the step
    late = trace.t_s >= 8.0
    assert np.max(np.abs(x_error[late])) < 0.1
    vertical = trace.position_enu_m[:, 2] - HOVER_AT[2]
    assert np.max(np.abs(vertical)) < 0.3


def test_the_setpoint_is_control_steps_command(sprayer):
    """The loop flies the field's tick and so its ControlStep: a fresh ControlStep built
    from the same profile for the same stack, fed the same inputs in the same order,
    gives the identical commands, and the autopilot flies exactly that attitude and
    normalised thrust."""
    scenario = _scenario(sprayer, _StepInX(), 2.0)
    ticks: list[SetpointTick] = []
    result = simulate_setpoint(scenario, "aipi_smc", on_tick=ticks.append)
    assert type(result.control_step) is ControlStep
    assert len(ticks) == result.trace.t_s.size == 200
    profile = load_profile(DEFAULT_PROFILE)
    replay = build_control_step(profile, controller_for(profile, "aipi_smc"), PX4)
    replay.reset(ticks[0].state.q_body_to_enu)
    for tick in ticks:
        replay.learn(tick.dt_s, tick.state, tick.mass, airborne=True)
        command = replay.compute(tick.dt_s, tick.state, tick.reference, tick.mass)
        assert tick.command is not None
        np.testing.assert_array_equal(command.q_body_to_enu, tick.command.q_body_to_enu)
        assert command.thrust_norm == tick.command.thrust_norm
    # through the wire's frames and back: equal to rounding
    np.testing.assert_allclose(
        result.trace.q_sp_body_to_enu[-1], ticks[-1].command.q_body_to_enu, rtol=0, atol=1e-12
    )
    thrust_max = result.autopilot.thrust_max_n
    assert result.trace.thrust_sp_n[-1] == pytest.approx(ticks[-1].command.thrust_norm * thrust_max)


@pytest.mark.slow
def test_spray_metrics_in_the_result(sprayer):
    from vehicle_mock.study.scenario_catalogue import spray_scenario

    result = simulate_setpoint(spray_scenario(), "aipi_smc", duration_s=40.0)
    assert result.diverged is None
    quality = result.metrics["spray_quality"]
    assert quality["lines"] >= 1
    assert 0.0 <= quality["xte_rms_m"] < 0.5
    assert quality["xte_p95_m"] >= quality["xte_rms_m"] * 0.5
    assert all(np.isfinite(v) for v in result.metrics["iae_position"].values())


def test_unknown_controller_is_refused(sprayer):
    scenario = _scenario(sprayer, HoverReference(position_enu_m=HOVER_AT), 1.0)
    with pytest.raises(ValueError, match="unknown controller"):
        simulate_setpoint(scenario, "px4_cascade")
