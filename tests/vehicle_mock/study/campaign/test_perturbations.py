"""The campaign's perturbations act physically: latency delays by the right number of
ticks, the mass bias reaches the controller only, the inertia scale reaches the plant
only, the dump empties the tank by its fraction, the attitude gain scales the
autopilot, and a steady wind tilts a hovering vehicle by atan(drag / weight)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.missions import HoverReference
from vehicle_mock.study.campaign.grid import Cell
from vehicle_mock.study.campaign.mission import campaign_scenario, campaign_vehicle, wind_params
from vehicle_mock.study.campaign.run import configure_autopilot
from vehicle_mock.study.runner import make_plant
from vehicle_mock.study.scenario import InitialState, Scenario
from vehicle_mock.study.setpoint_loop import simulate_setpoint

HOVER = (0.0, 0.0, 3.0)
REPO = Path(__file__).resolve().parents[4]


def _hover(vehicle, duration_s: float, liquid_kg: float | None = None) -> Scenario:
    return Scenario(
        name="campaign_test",
        description="",
        vehicle=vehicle,
        reference=HoverReference(position_enu_m=HOVER, duration_s=duration_s),
        duration_s=duration_s,
        initial_state=InitialState(position_enu_m=HOVER, liquid_mass_kg=liquid_kg),
    )


class _Recorder:
    """Wraps the autopilot: counts its rate ticks and logs each setpoint's arrival."""

    def __init__(self) -> None:
        self.rate_ticks = 0
        self.arrivals: list[tuple[int, float]] = []

    def __call__(self, autopilot) -> None:
        external = autopilot.navigator.external
        take = autopilot.set_attitude_target

        def counting(*args, **kwargs):
            self.rate_ticks += 1
            return external(*args, **kwargs)

        def logging(q, rates, thrust):
            self.arrivals.append((self.rate_ticks, float(thrust)))
            return take(q, rates, thrust)

        autopilot.navigator.external = counting
        autopilot.set_attitude_target = logging


@pytest.fixture(scope="module")
def sprayer():
    return campaign_vehicle(Cell())


def test_latency_delays_the_observation_and_the_command_by_whole_rate_ticks(sprayer):
    scenario = _hover(sprayer, 0.3)
    runs = {}
    for delay in (0.0, 0.01):
        recorder = _Recorder()
        ticks = []
        simulate_setpoint(
            scenario,
            "pid",
            configure_autopilot=recorder,
            on_tick=ticks.append,
            observation_delay_s=delay,
            command_delay_s=delay,
        )
        runs[delay] = (recorder.arrivals, ticks)
    on_time, ticks0 = runs[0.0]
    late, ticks1 = runs[0.01]
    # 500 Hz rate loop, 100 Hz control: a command every 5 rate ticks; 10 ms = 5 ticks
    assert [k for k, _ in on_time[:4]] == [0, 5, 10, 15]
    assert [k for k, _ in late[:4]] == [5, 10, 15, 20]
    # the observation ControlStep saw is 10 ms old once the link has filled
    assert [round(t.state.vehicle_time_s, 3) for t in ticks1[2:5]] == [0.01, 0.02, 0.03]
    assert [round(t.state.vehicle_time_s, 3) for t in ticks0[2:5]] == [0.02, 0.03, 0.04]


def test_mass_bias_reaches_the_controller_and_the_dump_empties_the_tank(sprayer):
    scenario = _hover(sprayer, 1.0, liquid_kg=10.0)
    ticks = []
    result = simulate_setpoint(
        scenario, "pid", on_tick=ticks.append, mass_estimate_scale=0.8, liquid_dumps=((0.5, 0.4),)
    )
    told = np.array([t.mass.total_mass_kg for t in ticks])
    true = result.trace.total_mass_true_kg
    assert told[0] == pytest.approx(0.8 * true[0], rel=0.02)
    before = true[result.trace.t_s < 0.5][-1]
    after = true[result.trace.t_s >= 0.5][0]
    assert before - after == pytest.approx(0.4 * 10.0, rel=0.02)


def test_inertia_scale_changes_the_plant_only(sprayer):
    base = campaign_vehicle(Cell())
    heavy = campaign_vehicle(Cell(inertia_scale=1.3))
    i0 = np.diag(make_plant(_hover(base, 1.0, 0.0)).state.inertia_body_kgm2)
    i1 = np.diag(make_plant(_hover(heavy, 1.0, 0.0)).state.inertia_body_kgm2)
    airframe = np.asarray(base.airframe.inertia_kgm2, dtype=float)
    np.testing.assert_allclose(i1 - i0, 0.3 * airframe, rtol=1e-6)
    assert heavy.airframe.mass_kg == base.airframe.mass_kg


def test_attitude_gain_scales_the_autopilot_attitude_p(sprayer):
    seen = {}

    def capture(gain):
        hook = configure_autopilot(gain)

        def inner(autopilot):
            hook(autopilot)
            seen[gain] = autopilot.attitude_ctrl.gains.roll_p

        return inner

    for gain in (1.0, 0.5):
        simulate_setpoint(_hover(sprayer, 0.02), "pid", configure_autopilot=capture(gain))
    assert seen[0.5] == pytest.approx(0.5 * seen[1.0])


def test_the_tuned_cascade_flies_its_file_under_the_scaled_attitude_gain(sprayer):
    from vehicle_mock.study.fair_tuning import load_tuned

    tuned_file = REPO / "configs" / "gains" / "sprayer-30kg" / "autopilot_cascade.toml"
    _, tuned = load_tuned(tuned_file)
    seen = {}

    def capture(autopilot):
        configure_autopilot(0.5, tuned_file)(autopilot)
        seen["position"] = autopilot.position_ctrl.gains
        seen["attitude"] = autopilot.attitude_ctrl.gains

    simulate_setpoint(_hover(sprayer, 0.02), "autopilot_cascade", configure_autopilot=capture)
    assert seen["position"].xy_p == pytest.approx(tuned.xy_p, rel=1e-6)  # float32 parameter
    assert seen["position"].z_vel_p == pytest.approx(tuned.z_vel_p, rel=1e-6)
    assert seen["attitude"].roll_p == pytest.approx(0.5 * tuned.roll_p, rel=1e-6)


def test_a_steady_wind_tilts_the_hover_by_atan_drag_over_weight():
    tilts = {}
    for speed in (0.0, 6.0):
        vehicle = campaign_vehicle(Cell(wind_mps=speed))
        calm_gusts = vehicle.wind.model_copy(update={"gust_std_enu_mps": (0.0, 0.0, 0.0)})
        vehicle = vehicle.model_copy(update={"wind": calm_gusts})
        result = simulate_setpoint(_hover(vehicle, 6.0, liquid_kg=8.0), "autopilot_cascade")
        trace = result.trace
        settled = trace.t_s > 4.0
        q = trace.q_body_to_enu[settled]
        tilts[speed] = float(np.mean(np.arccos(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2))))
        weight = float(np.mean(trace.total_mass_true_kg[settled])) * vehicle.gravity_mps2
    # quadratic drag per body axis (heading 0: body x, y along east, north)
    air = np.array(wind_params(6.0)["steady_enu_mps"][:2])
    c_x, c_y, _ = vehicle.airframe.drag_coefficients_body_n_per_mps2
    drag = math.hypot(c_x * air[0] ** 2, c_y * air[1] ** 2)
    assert tilts[0.0] < math.radians(0.1)
    assert tilts[6.0] == pytest.approx(math.atan(drag / weight), rel=0.05)
    assert math.hypot(*wind_params(6.0)["steady_enu_mps"][:2]) == pytest.approx(6.0)


def test_the_campaign_mission_has_three_lines_and_its_events(sprayer):
    scenario = campaign_scenario(Cell(fill=0.5), seed=0)
    events = scenario.metadata["events"]
    assert 30.0 < scenario.duration_s < 60.0
    assert len(events.pump_s) == 6
    ons = events.pump_s[0::2]
    offs = events.pump_s[1::2]
    assert ons[1] < events.mass_s < offs[1] and ons[2] < events.gust_s < offs[2]
    assert scenario.initial_state.liquid_mass_kg == pytest.approx(8.0)
    assert scenario.loads(events.gust_s + 0.1, None) is not None
    assert scenario.loads(events.gust_s - 0.1, None) is None
