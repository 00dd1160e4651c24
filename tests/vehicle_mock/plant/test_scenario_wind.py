"""The paper's scripted scenario, and wind."""

import math

import numpy as np
import pytest

from offboard.frames import euler_from_quat, quat_from_euler
from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import PaperScenarioLoads, QuadrotorPlant, paper_initial_state


def test_paper_mass_profile_steps_5_3_1():
    scenario = PaperScenarioLoads()
    profile = [scenario.liquid_mass_kg(t) for t in (0.0, 9.99, 10.0, 24.99, 25.0, 40.0)]
    assert profile == [5.0, 5.0, 3.0, 3.0, 1.0, 1.0]


@pytest.mark.parametrize("t_s", [0.7, 4.0, 7.3, 12.0, 16.0, 33.3])
def test_paper_loads_follow_section_5(t_s):
    loads = PaperScenarioLoads().at(t_s)
    assert loads.force_body_n == pytest.approx(
        [-0.128 * math.sin(0.4 * t_s), -0.024 * math.sin(0.2 * t_s), 0.0]
    )
    d_x = 8.606 if t_s < 15 else 1.0
    d_y = 0.0 if t_s < 5 else 2.662 if t_s < 15 else 1.0 + 0.3 * math.exp(-2 * t_s)
    assert loads.force_world_n == pytest.approx([d_x, d_y, 0.0])
    tau_pitch = 1.398 if t_s < 15 else 1.0 + 0.3 * math.exp(-2 * t_s)
    tau_yaw = 0.343 if t_s < 15 else 1.0
    assert loads.torque_body_nm == pytest.approx(
        [-0.046 * math.sin(0.4 * t_s), 0.08 * math.sin(0.2 * t_s) + tau_pitch, tau_yaw]
    )


def test_scenario_replays_on_the_paper_plant(paper_vehicle):
    scenario = PaperScenarioLoads()
    plant = QuadrotorPlant(paper_vehicle)
    yaw = 0.5
    rot_z = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    )
    masses = []
    for t in np.arange(0.0, 30.0, 0.5):
        # the body-frame loads are rotated with the attitude the plant is in
        plant.reset(
            position_enu_m=(0, 0, 5),
            q_body_to_enu=quat_from_euler(0, 0, yaw),
            liquid_mass_kg=scenario.liquid_mass_kg(t),
        )
        loads = scenario.at(t)
        plant.step(0.0, [0.0] * 4, loads)
        masses.append(plant.state.total_mass_kg)
        expected = loads.force_world_n + rot_z @ loads.force_body_n
        assert plant.truth.external_force_world_n == pytest.approx(expected, abs=1e-12)
        assert plant.truth.external_torque_body_nm == pytest.approx(loads.torque_body_nm)
    assert sorted(set(np.round(masses, 6))) == [13.0, 15.0, 17.0]


def test_steady_wind_pushes_downwind_with_quadratic_drag(sprayer):
    windy = with_changes(sprayer, wind={"steady_enu_mps": (4.0, -3.0, 0.0)})
    plant = QuadrotorPlant(windy, fixed_base=True)
    plant.step(0.01, plant.state.rotor_speed_radps)
    c = windy.airframe.drag_coefficients_body_n_per_mps2
    assert plant.truth.wind_force_world_n == pytest.approx(
        [c[0] * 4.0 * 4.0, -c[1] * 3.0 * 3.0, 0.0], rel=1e-9
    )


def test_gusts_are_deterministic_for_a_seed_and_have_the_configured_spread(sprayer):
    gusty = with_changes(
        sprayer,
        wind={"gust_std_enu_mps": (1.5, 1.0, 0.3), "gust_time_constant_s": 1.0},
        airframe={"ground_contact": False},
    )

    def wind_trace(seed):
        plant = QuadrotorPlant(gusty, seed=seed, fixed_base=True)
        trace = []
        for _ in range(3000):
            plant.step(0.1, plant.state.rotor_speed_radps)
            trace.append(plant.wind_enu_mps)
        return np.array(trace)

    a, b, c = wind_trace(7), wind_trace(7), wind_trace(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.std(a, axis=0) == pytest.approx([1.5, 1.0, 0.3], rel=0.2)
    # first-order gust: correlation at one time constant is about exp(-1)
    lag = 10
    corr = np.corrcoef(a[:-lag, 0], a[lag:, 0])[0, 1]
    assert corr == pytest.approx(math.exp(-1), abs=0.1)


def test_paper_initial_state_has_the_printed_euler_angles_and_rates(paper_vehicle):
    plant = QuadrotorPlant(paper_vehicle)
    plant.reset(**paper_initial_state())
    state = plant.state
    assert state.position_enu_m == pytest.approx([0.2, 2.0, 0.2])
    assert state.velocity_enu_mps == pytest.approx([-0.2, 2.0, 0.0])
    assert euler_from_quat(state.q_body_to_enu) == pytest.approx((-0.1, 0.3, 0.1))
    # Euler-angle rates by finite differences of the attitude over 1 ms of free rotation
    still = with_changes(paper_vehicle, rotors={"rotor_inertia_kgm2": 0.0})
    plant = QuadrotorPlant(still.model_copy(update={"gravity_mps2": 0.0}))
    plant.reset(**paper_initial_state())
    before = np.array(euler_from_quat(plant.state.q_body_to_enu))
    plant.step(0.001, [0.0] * 4)
    after = np.array(euler_from_quat(plant.state.q_body_to_enu))
    assert (after - before) / 0.001 == pytest.approx([0.0, 0.2, 0.2], abs=2e-3)
