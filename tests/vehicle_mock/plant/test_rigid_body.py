"""Rigid-body behaviour: hover equilibrium, free fall, rotor torques, mixer."""

import math

import numpy as np
import pytest

from offboard.frames import euler_from_quat, quat_from_euler
from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import QuadrotorPlant, mixer_matrix


def test_hover_speed_is_the_analytic_one_and_holds_position(sprayer):
    plant = QuadrotorPlant(sprayer, physics_hz=1000, seed=0)
    mass = sprayer.airframe.mass_kg + sprayer.tank.initial_liquid_kg
    expected = math.sqrt(
        mass * sprayer.gravity_mps2 / (4 * sprayer.rotors.thrust_coefficient_n_per_radps2)
    )
    hover = plant.hover_rotor_speed_radps()
    assert hover == pytest.approx(expected, rel=1e-12)
    plant.reset(position_enu_m=(0, 0, 10), rotor_speed_radps=[hover] * 4)
    plant.step(5.0, [hover] * 4)
    state = plant.state
    # level, liquid centred under the rotors: no force, no torque, nothing moves
    assert np.allclose(state.position_enu_m, [0, 0, 10], atol=1e-9)
    assert np.allclose(state.velocity_enu_mps, 0, atol=1e-9)
    assert np.allclose(state.acceleration_enu_mps2, 0, atol=1e-9)
    assert np.allclose(state.omega_body_flu_radps, 0, atol=1e-9)
    assert np.allclose(state.slosh_displacement_m, 0, atol=1e-9)
    # one percent less speed: it sinks at g (1 - 0.99^2)
    plant.reset(position_enu_m=(0, 0, 10), rotor_speed_radps=[0.99 * hover] * 4)
    plant.step(0.05, [0.99 * hover] * 4)
    assert plant.state.acceleration_enu_mps2[2] == pytest.approx(
        -sprayer.gravity_mps2 * (1 - 0.99**2), rel=1e-4
    )


def test_free_fall_follows_g_t2_over_2(sprayer):
    still_air = with_changes(
        sprayer,
        airframe={"drag_coefficients_body_n_per_mps2": (0.0, 0.0, 0.0)},
        rotors={"min_speed_radps": 0.0},
    )
    plant = QuadrotorPlant(still_air, physics_hz=1000)
    plant.reset(position_enu_m=(1, 2, 100), velocity_enu_mps=(0.5, 0, 0))
    plant.step(2.0, [0, 0, 0, 0])
    g = still_air.gravity_mps2
    state = plant.state
    assert state.position_enu_m[2] == pytest.approx(100 - 0.5 * g * 2.0**2, abs=1e-9)
    assert state.position_enu_m[0] == pytest.approx(2.0, abs=1e-9)
    assert state.velocity_enu_mps[2] == pytest.approx(-g * 2.0, abs=1e-9)
    # the liquid falls with the tank: nothing sloshes in free fall
    assert np.allclose(state.slosh_displacement_m, 0, atol=1e-12)


def test_resting_on_the_ground_until_thrust_exceeds_weight(sprayer):
    plant = QuadrotorPlant(sprayer)
    plant.step(1.0, [100.0] * 4)
    assert plant.state.on_ground
    assert plant.state.position_enu_m[2] == 0.0
    climb = 1.05 * plant.hover_rotor_speed_radps()
    plant.step(2.0, [climb] * 4)
    assert not plant.state.on_ground
    assert plant.state.position_enu_m[2] > 0.5


def test_rotor_drag_yaws_against_the_faster_rotors_spin(sprayer):
    plant = QuadrotorPlant(sprayer)
    hover = plant.hover_rotor_speed_radps()
    # rotors 1, 2 spin CCW (seen from above): their drag turns the body clockwise
    ccw_fast = [1.05 * hover, 1.05 * hover, 0.95 * hover, 0.95 * hover]
    plant.reset(position_enu_m=(0, 0, 20), rotor_speed_radps=ccw_fast)
    plant.step(0.5, ccw_fast)
    assert sprayer.rotors.spin_directions[:2] == (1, 1)
    assert plant.state.omega_body_flu_radps[2] < -1e-3
    _, _, yaw = euler_from_quat(plant.state.q_body_to_enu)
    assert yaw < 0


def test_rotor_lag_is_first_order(sprayer):
    plant = QuadrotorPlant(sprayer)
    tau = sprayer.rotors.motor_time_constant_s
    plant.reset(position_enu_m=(0, 0, 50), rotor_speed_radps=[200.0] * 4)
    plant.step(tau, [300.0] * 4)
    expected = 300.0 - 100.0 * math.exp(-1.0)
    assert np.allclose(plant.state.rotor_speed_radps, expected, rtol=1e-6)


def test_pitch_torque_tilts_nose_down_and_accelerates_forward(sprayer):
    plant = QuadrotorPlant(sprayer)
    hover = plant.hover_rotor_speed_radps()
    plant.reset(position_enu_m=(0, 0, 30), rotor_speed_radps=[hover] * 4)
    w = plant.allocate(plant.state.total_mass_kg * sprayer.gravity_mps2, [0.0, 2.0, 0.0])
    plant.step(0.3, w)
    _, pitch, _ = euler_from_quat(plant.state.q_body_to_enu)
    assert pitch > 0.0  # positive pitch = nose down (FLU convention)
    hover_w = [hover] * 4
    plant.step(1.0, hover_w)
    assert plant.state.velocity_enu_mps[0] > 0.0


def test_allocation_inverts_the_mixer_exactly(sprayer):
    plant = QuadrotorPlant(sprayer)
    mixer = mixer_matrix(sprayer)
    request = np.array([300.0, 3.0, -2.0, 0.5])
    speeds = plant.allocate(request[0], request[1:])
    assert np.allclose(mixer @ speeds**2, request, rtol=1e-10)


def test_allocation_saturates_yaw_first_then_thrust(sprayer):
    plant = QuadrotorPlant(sprayer)
    mixer = mixer_matrix(sprayer)
    w_max = sprayer.rotors.max_speed_radps
    w_min = sprayer.rotors.min_speed_radps
    # far too much thrust: the roll torque survives, thrust is cut
    speeds = plant.allocate(5000.0, [20.0, 0.0, 0.0])
    assert np.all(speeds <= w_max + 1e-9) and np.all(speeds >= w_min - 1e-9)
    produced = mixer @ speeds**2
    assert produced[1] == pytest.approx(20.0, rel=1e-9)
    assert produced[0] < 5000.0
    # a huge yaw request at hover thrust: thrust and roll/pitch kept, yaw scaled down
    thrust = 333.0
    speeds = plant.allocate(thrust, [5.0, -5.0, 1000.0])
    produced = mixer @ speeds**2
    assert produced[0] == pytest.approx(thrust, rel=1e-9)
    assert produced[1:3] == pytest.approx([5.0, -5.0], rel=1e-9)
    assert 0 < produced[3] < 1000.0


def test_non_finite_commands_are_rejected(sprayer):
    plant = QuadrotorPlant(sprayer)
    with pytest.raises(ValueError):
        plant.step(0.01, [np.nan, 0, 0, 0])
    with pytest.raises(ValueError):
        plant.allocate(np.inf, [0, 0, 0])


def test_reset_sets_the_attitude_and_rates(sprayer):
    plant = QuadrotorPlant(sprayer)
    q = quat_from_euler(0.1, -0.2, 0.3)
    plant.reset(position_enu_m=(0, 0, 5), q_body_to_enu=q, omega_body_flu_radps=(0.1, 0, 0))
    assert np.allclose(plant.state.q_body_to_enu, q)
    assert np.allclose(plant.state.omega_body_flu_radps, [0.1, 0, 0])


def test_spinning_up_ccw_rotors_kicks_the_body_clockwise(sprayer):
    no_drag_torque = with_changes(
        sprayer, rotors={"drag_torque_coefficient_nm_per_radps2": 0.0, "rotor_inertia_kgm2": 0.01}
    )
    plant = QuadrotorPlant(no_drag_torque)
    hover = plant.hover_rotor_speed_radps()
    plant.reset(position_enu_m=(0, 0, 20), rotor_speed_radps=[hover] * 4)
    cmd = [hover + 50, hover + 50, hover, hover]
    plant.step(0.0, cmd)
    # angular momentum balance about z: J_zz alpha_z = -J_r sum(s_i w_dot_i)
    w_dot = 50.0 / no_drag_torque.rotors.motor_time_constant_s
    j_zz = plant.state.inertia_body_kgm2[2, 2]
    expected = -0.01 * 2 * w_dot / j_zz
    assert plant.state.angular_acceleration_body_radps2[2] == pytest.approx(expected, rel=1e-6)


def test_zero_command_stops_the_motors_positive_ones_idle_at_least(sprayer):
    plant = QuadrotorPlant(sprayer)
    assert np.all(plant.state.rotor_speed_radps == 0.0)
    plant.step(1.0, [1.0] * 4)  # armed, asking for almost nothing: idle speed
    assert plant.state.rotor_speed_radps == pytest.approx(
        [sprayer.rotors.min_speed_radps] * 4, rel=1e-6
    )
    plant.step(2.0, [0.0] * 4)  # disarmed: the motors spin down to rest
    assert np.all(plant.state.rotor_speed_radps < 1e-3)
