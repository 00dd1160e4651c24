"""Short closed-loop runs: every controller on the paper scenario, a custom scenario,
mass sensing, divergence handling and a tuning smoke test (simulated time only)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from offboard.frames import quat_from_euler, quat_to_rotation_matrix
from offboard.missions import HoverReference
from vehicle_mock.study.registry import CONTROLLERS, make_factory
from vehicle_mock.study.runner import run_study
from vehicle_mock.study.scenario import InitialState, Scenario
from vehicle_mock.study.scenario_catalogue import paper_scenario


@pytest.fixture(scope="module")
def paper():
    return paper_scenario()


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_short_paper_run_stays_finite_and_bounded(paper, controller):
    result = run_study(paper, make_factory(controller), duration_s=3.0)
    trace = result.trace
    assert result.diverged is None
    assert trace.t_s[-1] == pytest.approx(3.0 - paper.control_dt_s)
    for array in (trace.xi, trace.thrust_cmd_n, trace.torque_cmd_body_nm):
        assert np.all(np.isfinite(array))
    # paper initial state: 0.8 m off in x, 2 m/s in y, 0.8 m below z_d
    error = np.linalg.norm(trace.position_enu_m - trace.position_ref_enu_m, axis=1)
    assert error.max() < 3.0
    assert np.max(np.abs(trace.euler_rad[:, :2])) < math.radians(60.0)
    limits = paper.vehicle.rotors
    assert np.all(trace.rotor_speed_cmd_radps <= limits.max_speed_radps + 1e-9)
    assert all(math.isfinite(v) for v in result.metrics["iae"].values())


def _custom_scenario(params, **overrides) -> Scenario:
    push = np.array([20.0, 0.0, 0.0])

    def loads(t_s, state):
        from vehicle_mock.plant import ExternalLoads

        return ExternalLoads(force_world_n=push)

    fields = dict(
        name="custom_push",
        description="hover against a constant 20 N push (custom scenario via the API)",
        vehicle=params,
        reference=HoverReference(position_enu_m=[1.0, -1.0, 3.0], duration_s=10.0),
        duration_s=10.0,
        initial_state=InitialState(position_enu_m=(1.0, -1.0, 3.0)),
        loads=loads,
    )
    fields.update(overrides)
    return Scenario(**fields)


@pytest.fixture(scope="module")
def sprayer():
    from vehicle_mock.plant import load_vehicle

    return load_vehicle("sprayer-30kg")


def test_custom_scenario_rejects_a_constant_push(sprayer):
    scenario = _custom_scenario(sprayer)
    result = run_study(scenario, make_factory("pid"), truth_every=1)
    trace = result.trace
    assert result.diverged is None
    late = trace.t_s > 8.0
    error = np.linalg.norm(trace.position_enu_m - trace.position_ref_enu_m, axis=1)
    assert error[late].max() < 0.05  # integral action cancels the push
    # the plant reports the scripted push as disturbance truth (one period late)
    truth = trace.truth["disturbance_force_world_n"][late]
    np.testing.assert_allclose(truth[:, 0], 20.0, atol=0.5)
    # force balance at rest: the rotor force R e3 T (actual attitude) cancels the push
    body_z = np.array(
        [quat_to_rotation_matrix(quat_from_euler(*angles))[:, 2] for angles in trace.euler_rad]
    )
    rotor_force = body_z * trace.thrust_cmd_n[:, None]
    np.testing.assert_allclose(np.mean(rotor_force[late], axis=0)[:2], [-20.0, 0.0], atol=1.0)
    weight = trace.total_mass_true_kg[late].mean() * sprayer.gravity_mps2
    assert np.mean(rotor_force[late, 2]) == pytest.approx(weight, rel=0.01)


def test_controllers_fly_on_the_estimate_and_only_the_reference_on_truth(sprayer):
    scenario = _custom_scenario(
        sprayer,
        reference=HoverReference(position_enu_m=[1.0, -1.0, 3.0], duration_s=6.0, pump_on=True),
        duration_s=6.0,
        pump_flow_lpm=8.0,
        loads=None,
    )
    pid = run_study(scenario, make_factory("pid")).trace
    drained_kg = pid.liquid_mass_true_kg[0] - pid.liquid_mass_true_kg[-1]
    assert drained_kg == pytest.approx(8.0 / 60 * 6.0, rel=0.2)  # 8 L/min for 6 s (pump lag)
    error = pid.total_mass_est_kg - pid.total_mass_true_kg
    assert np.max(np.abs(error)) < 0.5 and np.max(np.abs(error)) > 1e-6
    assert np.mean(pid.mass_rate_est_kgps[pid.t_s > 2.0]) == pytest.approx(-8.0 / 60, rel=0.2)
    reference = run_study(scenario, make_factory("reference")).trace
    np.testing.assert_array_equal(reference.total_mass_est_kg, reference.total_mass_true_kg)


def test_a_failing_controller_ends_the_run_with_a_reason(sprayer):
    from offboard.control import NonFiniteInputError

    class Exploding:
        name = "exploding"

        def reset(self):
            self.calls = 0

        def step(self, inp):
            self.calls += 1
            if self.calls > 50:
                raise NonFiniteInputError("boom")
            return make_factory("pid")(self.context).step(inp)

    def factory(context):
        controller = Exploding()
        controller.context = context
        return controller

    result = run_study(_custom_scenario(sprayer, duration_s=2.0), factory)
    assert result.diverged is not None and "boom" in result.diverged
    assert len(result.trace.t_s) == 50
    assert result.metrics["diverged"] == result.diverged


def test_tuning_never_returns_worse_than_the_defaults(sprayer):
    from offboard.control.pid import PidGains
    from vehicle_mock.study.tuning import cost_of, tune

    scenario = _custom_scenario(sprayer, duration_s=1.5, name="tiny")
    result = tune("pid", scenario, max_evaluations=3)
    assert result.evaluations == 3
    assert isinstance(result.gains, PidGains)

    def flown_cost(gains):
        run = run_study(scenario, make_factory("pid", gains=gains), truth_every=50)
        return cost_of(run, scenario.duration_s)

    # fly the returned gains and the library defaults again, independently of the
    # search's own bookkeeping: the gains it hands back are no worse than the defaults
    # and are the ones its reported cost belongs to
    default_cost = flown_cost(PidGains())
    tuned_cost = flown_cost(result.gains)
    assert result.default_cost == pytest.approx(default_cost, rel=1e-9)
    assert result.cost == pytest.approx(tuned_cost, rel=1e-9)
    assert tuned_cost <= default_cost
    assert result.history[0]["multipliers"] == dict.fromkeys(result.multipliers, 1.0)
    if tuned_cost < default_cost:
        assert result.gains != PidGains()


def test_cli_writes_reports(tmp_path):
    from typer.testing import CliRunner

    from vehicle_mock.study.cli import app

    result = CliRunner().invoke(
        app,
        ["--scenario", "paper", "--controller", "pid", "--controller", "reference",
         "--duration", "0.5", "--out", str(tmp_path), "--no-plots"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "paper" / "pid" / "report.json").read_text())
    assert report["schema"] == "sprayer-study-run/1"
    assert set(report["metrics"]["iae"]) == {"x", "y", "z", "roll", "pitch", "yaw"}
    table = json.loads((tmp_path / "paper" / "comparison.json").read_text())
    assert set(table["iae"]) == {"pid", "reference"}
    assert "IAE, scenario paper" in result.output
