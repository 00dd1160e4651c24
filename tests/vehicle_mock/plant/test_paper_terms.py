"""The paper's liquid terms: CoM-offset gravity torque (eq. 10), mass-rate terms (eq. 3, 11)."""

import numpy as np
import pytest

from offboard.frames import quat_to_rotation_matrix
from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import QuadrotorPlant


def test_liquid_ahead_of_the_rotors_pitches_the_nose_down(sprayer):
    forward_tank = with_changes(sprayer, tank={"position_body_m": (0.05, 0.0, -0.25)})
    plant = QuadrotorPlant(forward_tank)
    hover = plant.hover_rotor_speed_radps()
    plant.reset(position_enu_m=(0, 0, 20), rotor_speed_radps=[hover] * 4)
    state = plant.state
    liquid = state.liquid_mass_kg
    # eq. 10: r_ql x R m_l g, with the liquid CoM at the tank floor + h/2
    floor_z = -0.25 - 0.5 * forward_tank.tank.height_m
    r_ql = np.array([0.05, 0.0, floor_z + 0.5 * state.fill_height_m])
    expected = np.cross(r_ql, [0.0, 0.0, -liquid * forward_tank.gravity_mps2])
    # The liquid feels gravity less the acceleration of the airframe: in hover the
    # origin accelerates up as the composite body starts to pitch about its CoM, so
    # the torque exceeds the static eq. 10 value, with the same sign.
    rotation = quat_to_rotation_matrix(state.q_body_to_enu)
    specific_force_body = rotation.T @ (
        np.array([0.0, 0.0, -forward_tank.gravity_mps2]) - state.acceleration_enu_mps2
    )
    felt = np.cross(r_ql, liquid * specific_force_body)
    assert plant.truth.other_torque_body_nm == pytest.approx(felt, rel=1e-6, abs=1e-9)
    assert plant.truth.other_torque_body_nm[1] == pytest.approx(expected[1], rel=0.3)
    assert expected[1] > 0  # positive pitch torque = nose down
    plant.step(0.2, [hover] * 4)
    assert plant.state.omega_body_flu_radps[1] > 0


def test_paper_mass_rate_terms_push_along_the_velocity(paper_vehicle):
    # eq. 9 with a nozzle large enough to drain visibly
    draining = with_changes(paper_vehicle, discharge={"nozzle_area_m2": 5e-3})
    assert draining.paper_mass_rate_terms
    plant = QuadrotorPlant(draining)
    plant.reset(
        position_enu_m=(0, 0, 20),
        velocity_enu_mps=(3.0, -1.0, 0.5),
        omega_body_flu_radps=(0.2, -0.1, 0.3),
    )
    plant.set_pump_flow_cmd_lpm(1.0)
    plant.step(0.0, [0.0] * 4)
    state = plant.state
    mdot = state.liquid_mass_rate_kgps
    assert mdot < -1e-3
    # eq. 3: -(mdot / M) V  ->  a force -mdot V on the vehicle
    assert plant.truth.other_force_world_n == pytest.approx(-mdot * state.velocity_enu_mps)
    # switched off, the same flight has no such force
    plain = QuadrotorPlant(draining.model_copy(update={"paper_mass_rate_terms": False}))
    plain.reset(position_enu_m=(0, 0, 20), velocity_enu_mps=(3.0, -1.0, 0.5))
    plain.set_pump_flow_cmd_lpm(1.0)
    plain.step(0.0, [0.0] * 4)
    assert plain.truth.other_force_world_n == pytest.approx(np.zeros(3))


def test_offset_liquid_adds_no_torque_in_free_fall(sprayer):
    """Equivalence principle: with only gravity acting, an offset CoM makes no torque."""
    forward_tank = with_changes(
        sprayer,
        tank={"position_body_m": (0.08, 0.03, -0.25)},
        airframe={"drag_coefficients_body_n_per_mps2": (0.0, 0.0, 0.0)},
    )
    plant = QuadrotorPlant(forward_tank)
    plant.reset(position_enu_m=(0, 0, 200))
    plant.step(0.5, [0.0] * 4)
    assert np.linalg.norm(plant.truth.other_torque_body_nm) < 1e-6
    assert np.linalg.norm(plant.state.omega_body_flu_radps) < 1e-6
