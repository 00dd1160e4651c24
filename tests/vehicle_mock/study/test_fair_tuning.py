"""The fair tuning protocol: one seeded search and budget for all, missions apart from
the evaluation, tuned files that fly."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.app.controllers import controller_for
from offboard.missions import SprayPass
from offboard.profile import load_profile
from vehicle_mock.autopilot.cascade import CascadeGains
from vehicle_mock.study import fair_tuning as ft
from vehicle_mock.study.campaign.mission import field_config
from vehicle_mock.study.scenario_catalogue import spray_scenario

REPO = Path(__file__).resolve().parents[3]


def _recording(space, cost):
    seen: list[np.ndarray] = []

    def evaluate(batch):
        seen.extend(batch)
        return [cost(x) for x in batch]

    return evaluate, seen


def test_same_seed_same_candidates_and_budget_for_every_controller():
    design_unit = {}
    for name, space in ft.search_spaces().items():
        evaluate, seen = _recording(space, lambda x: float(np.sum(x**2)))
        result = ft.search(space, evaluate, budget=12, seed=3)
        assert result.evaluations == 12 == len(seen)
        # the design stage: defaults first, then the same unit-cube points for all
        n_design = round(ft.LHS_FRACTION * 12)
        np.testing.assert_array_equal(seen[0], np.zeros(space.dims))
        design_unit[name] = space.to_unit(np.array(seen[1:n_design]))
    reference = ft.unit_design(3, round(ft.LHS_FRACTION * 12) - 1)
    for name, unit in design_unit.items():
        np.testing.assert_allclose(unit, reference[:, : unit.shape[1]], atol=1e-9, err_msg=name)
    # a different seed draws other candidates
    assert not np.allclose(ft.unit_design(4, 5), ft.unit_design(3, 5))
    # and the whole search repeats exactly for a seed
    space = ft.search_spaces()["aipi_smc"]
    runs = [ft.search(space, _recording(space, lambda x: float(np.sum(np.abs(x - 0.3))))[0],
                      budget=20, seed=5) for _ in range(2)]  # fmt: skip
    np.testing.assert_array_equal(np.array(runs[0].candidates), np.array(runs[1].candidates))


def test_latin_hypercube_fills_every_stratum():
    design = ft.unit_design(0, 7)
    assert design.shape == (7, ft.MAX_DIMS)
    for column in design.T:
        assert sorted(np.floor(column * 7).astype(int)) == list(range(7))


def test_search_finds_the_minimum_of_a_synthetic_cost():
    space = ft.search_spaces()["pid"]
    target = np.log([2.0, 0.5, 1.5])  # factors inside the 1/4..4 bounds

    def cost(x):
        return float(np.sum((x - target) ** 2))

    result = ft.search(space, _recording(space, cost)[0], budget=60, seed=0)
    assert result.default_cost == pytest.approx(cost(np.zeros(3)))
    found = np.exp(result.best_log_factors)
    np.testing.assert_allclose(found, np.exp(target), rtol=0.1)
    assert result.best_cost < 1e-2 * result.default_cost
    # the design alone is far coarser: the refinement did the work
    n_design = round(ft.LHS_FRACTION * 60)
    assert result.best_cost < 0.2 * min(result.costs[:n_design])


def test_factors_scale_the_translational_gains_only():
    space = ft.search_spaces()["pid"]
    base = ft.default_gains("pid")
    tuned = space.apply(base, {"kp": 2.0, "ki": 1.0, "kd": 0.5})
    assert tuned.kp[:3] == pytest.approx(tuple(2.0 * v for v in base.kp[:3]))
    assert tuned.kp[3:] == base.kp[3:] and tuned.ki == base.ki
    assert tuned.kd[:3] == pytest.approx(tuple(0.5 * v for v in base.kd[:3]))
    cascade = ft.search_spaces()[ft.CASCADE]
    for knob in cascade.knobs:  # never past a PX4 parameter range
        assert knob.high * getattr(CascadeGains(), knob.fields[0]) <= 15.0 + 1e-9


def test_mission_cost_terms():
    quality = {
        "xte_p95_m": 0.15, "height_error_p95_m": 0.10, "saturated_time_s": 0.0,
        "recovery": [{"peak_error_m": 0.25, "time_to_within_tolerance_s": None}],
    }  # fmt: skip
    cost = ft.mission_cost({"spray_quality": quality}, flown_s=20.0, duration_s=20.0,
                           event_window_s=2.0, diverged=None)  # fmt: skip
    assert cost == pytest.approx(1.0 + 1.0 + 0.5 * (0.5 + 0.5))
    diverged = ft.mission_cost({"spray_quality": quality}, flown_s=5.0, duration_s=20.0,
                               event_window_s=2.0, diverged="ControlFault")  # fmt: skip
    assert diverged == pytest.approx(100.0 * 1.75)


def _info(controller, gains_cost=1.0):
    return {
        "controller": controller, "cost": gains_cost, "default_cost": 2.0, "budget": 4,
        "evaluations": 4, "seed": 0, "quick": True, "missions": list(ft.TUNING_MISSIONS),
        "command": "python benchmarks/tune_campaign.py --budget 4", "factors": {"kp": 2.0},
    }  # fmt: skip


def test_tuned_file_round_trips_and_flies_through_the_profile(tmp_path):
    space = ft.search_spaces()["aipi_smc"]
    gains = space.apply(ft.default_gains("aipi_smc"), {n: 1.5 for n in space.names})
    path = ft.write_tuned(tmp_path, "aipi_smc", gains, _info("aipi_smc"))
    assert path.name == "aipi_smc.toml"
    controller, loaded = ft.load_tuned(path)
    assert controller == "aipi_smc" and loaded == gains
    # a profile naming the file as its gain file flies exactly these gains
    text = (REPO / "configs" / "sim-px4.toml").read_text()
    gains_line = next(line for line in text.splitlines() if line.startswith("gains = {"))
    text = text.replace(gains_line, f'gains = {{ aipi_smc = "{path}" }}')
    profile_path = tmp_path / "tuned-profile.toml"
    profile_path.write_text(text)
    tuned_profile = load_profile(profile_path)
    assert controller_for(tuned_profile, "aipi_smc").gains == gains  # type: ignore[union-attr]
    assert "Command: python benchmarks/tune_campaign.py" in path.read_text()


def test_the_chosen_stages_reach_the_campaign_control_step(tmp_path):
    from vehicle_mock.study.campaign.run import RunConfig, _control_step

    profile = load_profile(ft.DEFAULT_PROFILE)
    gains = ft.default_gains("pid")
    stages = {"attitude_lag": "identified", "shaper": "notch"}
    assert stages in ft.STAGE_CHOICES
    ft.write_tuned(tmp_path, "pid", gains, {**_info("pid"), "stages": stages})
    assert ft.load_stages(ft.tuned_path(tmp_path, "pid")) == stages
    step = _control_step("pid", RunConfig(gains_dir=tmp_path))
    assert step.lag.mode == "identified" and step.shaper is not None
    untuned = _control_step("pid", RunConfig())
    assert untuned.lag.mode == profile.control.attitude_lag
    assert (untuned.shaper is None) == (profile.control.shaper == "off")


def test_cascade_file_round_trips_into_cascade_gains_and_sets_the_parameters(tmp_path):
    space = ft.search_spaces()[ft.CASCADE]
    gains = space.apply(CascadeGains(), {n: 0.8 for n in space.names})
    path = ft.write_tuned(tmp_path, ft.CASCADE, gains, _info(ft.CASCADE))
    controller, loaded = ft.load_tuned(path)
    assert controller == ft.CASCADE and isinstance(loaded, CascadeGains) and loaded == gains
    from offboard.configuration import read_toml

    assert read_toml(path)["tuning"]["px4_params"]["MPC_XY_P"] == pytest.approx(0.8 * 0.95)
    # the hook sets them on the mock's PX4 personality before the first tick
    from vehicle_mock.study.runner import make_plant
    from vehicle_mock.study.setpoint_loop import build_autopilot

    scenario = ft.tuning_mission("tune_spray", quick=True)
    autopilot = build_autopilot(make_plant(scenario), "px4", scenario.seed)
    ft.cascade_configurer(loaded)(autopilot)
    assert autopilot.position_ctrl.gains.xy_vel_p == pytest.approx(0.8 * 1.8)
    assert autopilot.position_ctrl.gains.z_vel_i == pytest.approx(0.8 * 2.0)


def _line_segments(scenario, dt=0.1):
    from offboard.missions.spray_quality import spray_lines

    t = np.arange(0.0, scenario.reference.duration_s, dt)
    samples = [scenario.reference.sample(float(s)) for s in t]
    ref = np.array([s.position_enu_m for s in samples])
    pump = np.array([s.pump_on for s in samples])
    return ref, [(ref[line.start, :2], ref[line.stop - 1, :2]) for line in spray_lines(ref, pump)]


def _segment_distance(a, b, p):
    ab = b - a
    s = float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab - p))


def test_tuning_missions_share_no_reference_with_the_evaluation():
    evaluation = {"spray": spray_scenario()}
    evaluation["campaign"] = type("M", (), {"reference": SprayPass(field_config())})()
    _, eval_lines = zip(*[_line_segments(s) for s in evaluation.values()], strict=True)
    eval_segments = [seg for lines in eval_lines for seg in lines]
    names = set()
    for quick in (False, True):
        for mission in ft.tuning_missions(quick):
            names.add(mission.name)
            assert mission.seed != evaluation["spray"].seed
            ref, lines = _line_segments(mission)
            assert len(lines) == 2
            assert mission.reference.config != evaluation["spray"].reference.config
            # no tuning spray line comes within 2 m of an evaluation spray line
            for a, b in lines:
                for c, d in eval_segments:
                    gap = min(_segment_distance(c, d, a), _segment_distance(c, d, b),
                              _segment_distance(a, b, c), _segment_distance(a, b, d))  # fmt: skip
                    assert gap > 2.0
            spray_ref = np.array(
                [evaluation["spray"].reference.sample(float(t)).position_enu_m
                 for t in np.arange(0.0, 30.0, 0.5)]
            )  # fmt: skip
            assert np.min(np.linalg.norm(ref[::10, None, :] - spray_ref[None], axis=2)) > 1.0
    assert names == set(ft.TUNING_MISSIONS)


def test_an_evaluation_is_deterministic_and_scored_by_spray_metrics():
    # the first line of the quick low-fill mission (run-up and 16 m sprayed)
    gains = ft.default_gains("pid")
    runs = [
        ft.fly_mission("pid", gains, "tune_spray_low_fill", quick=True, duration_s=7.5)
        for _ in range(2)
    ]
    assert runs[0] == runs[1]
    assert runs[0].diverged is None and 0.0 < runs[0].metrics["xte_p95_m"] < 0.25
    assert math.isfinite(runs[0].cost) and runs[0].cost < 10.0


@pytest.mark.parametrize("controller", ["pid", "aipi_smc", "pid_dob", ft.CASCADE])
def test_the_shipped_tuned_files_are_the_hand_defaults_times_their_factors(controller):
    from offboard.configuration import read_toml

    path = ft.tuned_path(ft.TUNED_GAINS_DIR, controller)
    name, tuned = ft.load_tuned(path)
    assert name == controller
    factors = read_toml(path)["tuning"]["factors"]
    space = ft.search_spaces()[controller]
    # what the tuner wrote is what its recorded factors make of the hand defaults
    defaults = ft.default_gains(controller)
    if controller == "aipi_smc":
        # tuned before the hand defaults held Theta and clamped in the law (docs/control.md,
        # "The limit cycle on ArduCopter"); it flies without them until it is tuned again
        before = {"pi_adaptation_hold_tolerance", "clamp_to_envelope", "attitude_limits"}
        fields = type(defaults).model_fields
        defaults = defaults.model_copy(update={k: fields[k].get_default() for k in before})
    assert tuned == space.apply(defaults, factors)
    assert tuned != ft.default_gains(controller)


@pytest.mark.parametrize("profile", ["sim-px4", "sim-ardupilot"])
def test_the_sprayer_profiles_fly_what_the_tuner_writes(profile):
    from vehicle_mock.study.campaign.run import DEFAULT_GAINS_DIR

    gains = load_profile(REPO / "configs" / profile).control.gains
    for kind in ("pid", "pid_dob"):
        flown = Path(getattr(gains, kind)).resolve()
        assert flown == ft.tuned_path(ft.TUNED_GAINS_DIR, kind).resolve(), kind
    # AIPI-SMC's tuned file flies worse over MAVLink than its defaults (configs/README.md)
    default = (ft.TUNED_GAINS_DIR / "aipi_smc-default.toml").resolve()
    assert Path(gains.aipi_smc).resolve() == default
    assert DEFAULT_GAINS_DIR == ft.TUNED_GAINS_DIR  # and the campaign reads the same folder


@pytest.mark.parametrize(
    "profile",
    ["firmware/px4-offboard", "firmware/px4-offboard-short",
     "firmware/ardupilot-offboard", "firmware/ardupilot-offboard-short"],
)  # fmt: skip
def test_the_firmware_profiles_fly_the_gains_measured_on_the_firmware(profile):
    gains = load_profile(REPO / "configs" / profile).control.gains
    for kind in ("aipi_smc", "pid", "pid_dob"):
        flown = Path(getattr(gains, kind)).resolve()
        # AIPI-SMC on ArduCopter: the hand defaults less what the firmware measured to
        # cost there (docs/control.md, "The limit cycle on ArduCopter")
        name = "ardupilot" if kind == "aipi_smc" and "ardupilot" in profile else "default"
        assert flown == (ft.TUNED_GAINS_DIR / f"{kind}-{name}.toml").resolve(), kind
