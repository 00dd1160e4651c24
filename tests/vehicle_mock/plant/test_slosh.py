"""Slosh physics: tank-fixed frequencies, damping, two-way coupling, momentum."""

import math

import numpy as np
import pytest

from offboard.frames import quat_to_rotation_matrix
from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import ExternalLoads, QuadrotorPlant

BESSEL_1841 = 1.8412


def _cylinder(params, radius_m=0.16, height_m=0.3, liters=20.0):
    tank = params.tank.model_dump()
    tank.update(
        shape="cylindrical",
        radius_m=radius_m,
        length_m=None,
        width_m=None,
        height_m=height_m,
        capacity_l=liters,
        initial_liquid_l=liters,
    )
    return with_changes(params, tank=tank)


def _formula_frequency(params, liquid_kg, axis):
    """omega_1^2 = g k tanh(k h): k = pi/L (rectangular), 1.841/R (cylinder)."""
    tank = params.tank
    if tank.shape.value == "rectangular":
        area = tank.length_m * tank.width_m
        k = math.pi / (tank.length_m if axis == 0 else tank.width_m)
    else:
        area = math.pi * tank.radius_m**2
        k = BESSEL_1841 / tank.radius_m
    h = liquid_kg / tank.liquid_density_kgpm3 / area
    return math.sqrt(params.gravity_mps2 * k * math.tanh(k * h))


def _record(plant, seconds, getter):
    n = round(seconds * plant.physics_hz)
    values = np.empty(n + 1)
    values[0] = getter(plant.state)
    hold = plant.state.rotor_speed_radps
    for i in range(n):
        plant.step(plant.dt_s, hold)
        values[i + 1] = getter(plant.state)
    return values


def _zero_crossing_period(signal, dt_s):
    sign = np.sign(signal)
    idx = np.nonzero(sign[:-1] * sign[1:] < 0)[0]
    # linear interpolation of each crossing
    times = (idx + signal[idx] / (signal[idx] - signal[idx + 1])) * dt_s
    return 2.0 * np.mean(np.diff(times))


@pytest.mark.parametrize("vehicle", ["rectangular", "cylindrical"])
@pytest.mark.parametrize("fill_fraction", [1.0, 0.5, 0.15])
def test_slosh_frequency_matches_the_formula(sprayer, vehicle, fill_fraction):
    params = sprayer if vehicle == "rectangular" else _cylinder(sprayer)
    plant = QuadrotorPlant(params, physics_hz=1000, fixed_base=True)
    liquid_kg = params.tank.capacity_kg * fill_fraction
    zeta = params.tank.slosh_damping_ratio
    for axis in (0, 1):
        displacement = [0.0, 0.0]
        displacement[axis] = 0.005
        plant.reset(liquid_mass_kg=liquid_kg, slosh_displacement_m=displacement)
        expected = _formula_frequency(params, liquid_kg, axis)
        trace = _record(
            plant, 6 * 2 * math.pi / expected, lambda s, a=axis: s.slosh_displacement_m[a]
        )
        damped = 2 * math.pi / _zero_crossing_period(trace, plant.dt_s)
        assert damped / math.sqrt(1 - zeta**2) == pytest.approx(expected, rel=0.02)


def test_slosh_decays_at_the_configured_damping_ratio(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    plant.reset(slosh_displacement_m=(0.01, 0.0))
    omega = _formula_frequency(sprayer, sprayer.tank.initial_liquid_kg, 0)
    trace = _record(plant, 8 * 2 * math.pi / omega, lambda s: s.slosh_displacement_m[0])
    peaks = [
        trace[i]
        for i in range(1, len(trace) - 1)
        if trace[i] > trace[i - 1] and trace[i] >= trace[i + 1] and trace[i] > 0
    ]
    assert len(peaks) >= 6
    decrement = math.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    zeta = decrement / math.sqrt(4 * math.pi**2 + decrement**2)
    assert zeta == pytest.approx(sprayer.tank.slosh_damping_ratio, rel=0.03)


def test_frequency_falls_as_the_tank_drains(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    full = plant.slosh_mode()
    plant.set_liquid_mass_kg(2.0)
    low = plant.slosh_mode()
    assert low.frequency_x_radps < full.frequency_x_radps
    assert low.pendulum_length_x_m == pytest.approx(sprayer.gravity_mps2 / low.frequency_x_radps**2)
    # Graham-Rodriguez mass fraction tends to 8/pi^2 for shallow fills
    h_over_l = low.fill_height_m / sprayer.tank.length_m
    fraction_x = 8 * math.tanh(math.pi * h_over_l) / (math.pi**3 * h_over_l)
    assert fraction_x < 8 / math.pi**2
    assert low.slosh_mass_kg / 2.0 == pytest.approx(8 / math.pi**2, rel=0.05)


def test_tilted_tank_settles_with_the_liquid_downhill(sprayer):
    """Static equilibrium of the spring-mass: d = g_body_x / omega^2."""
    damped = with_changes(sprayer, tank={"slosh_damping_ratio": 0.7})
    plant = QuadrotorPlant(damped, fixed_base=True)
    pitch = 0.1  # nose down: gravity has a +x body component
    q = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    plant.reset(q_body_to_enu=q)
    plant.step(4.0, plant.state.rotor_speed_radps)
    omega = plant.slosh_mode().frequency_x_radps
    g_body = quat_to_rotation_matrix(q).T @ [0, 0, -damped.gravity_mps2]
    assert g_body[0] > 0
    assert plant.state.slosh_displacement_m[0] == pytest.approx(g_body[0] / omega**2, rel=1e-4)


def test_vehicle_acceleration_excites_the_liquid_and_the_liquid_pushes_back(sprayer):
    # stiff in rotation and well damped so the translational coupling shows alone
    params = with_changes(
        sprayer,
        airframe={
            "inertia_kgm2": [1e6, 1e6, 1e6],
            "drag_coefficients_body_n_per_mps2": (0.0, 0.0, 0.0),
            "ground_contact": False,
        },
        tank={"slosh_damping_ratio": 0.7},
    )
    plant = QuadrotorPlant(params)
    hover = plant.hover_rotor_speed_radps()
    plant.reset(position_enu_m=(0, 0, 50), rotor_speed_radps=[hover] * 4)
    push = ExternalLoads(force_world_n=(30.0, 0.0, 0.0))
    plant.step(0.0, [hover] * 4, push)
    total = plant.state.total_mass_kg
    m1 = plant.slosh_mode().slosh_mass_kg
    # at the first instant the slosh mass is left behind: only M - m1 is accelerated
    a0 = plant.state.acceleration_enu_mps2[0]
    assert a0 == pytest.approx(30.0 / (total - m1), rel=1e-3)
    # ... which a rigid-vehicle estimator sees as a slosh force m1 a
    assert total * a0 == pytest.approx(30.0 + plant.truth.slosh_force_world_n[0], rel=1e-4)
    plant.step(3.0, [hover] * 4, push)
    a_steady = plant.state.acceleration_enu_mps2[0]
    assert a_steady == pytest.approx(30.0 / total, rel=1e-3)
    omega = plant.slosh_mode().frequency_x_radps
    # the liquid hangs back by a / omega^2
    assert plant.state.slosh_displacement_m[0] == pytest.approx(-a_steady / omega**2, rel=1e-3)


def test_momentum_balance_while_the_slosh_rocks_the_vehicle(sprayer):
    """M (r_cm(T) - r_cm(0)) = double integral of thrust + weight, slosh internal."""
    params = with_changes(
        sprayer,
        airframe={"drag_coefficients_body_n_per_mps2": (0.0, 0.0, 0.0), "ground_contact": False},
    )
    plant = QuadrotorPlant(params, physics_hz=1000)
    hover = plant.hover_rotor_speed_radps()
    plant.reset(
        position_enu_m=(0, 0, 50),
        rotor_speed_radps=[hover] * 4,
        slosh_displacement_m=(0.03, -0.02),
    )
    n = 2000
    dt = plant.dt_s
    kf = params.rotors.thrust_coefficient_n_per_radps2
    total = plant.state.total_mass_kg
    com = np.empty((n + 1, 3))
    force = np.empty((n + 1, 3))
    slosh = np.empty(n + 1)
    tilt = np.empty(n + 1)
    for i in range(n + 1):
        state = plant.state
        rot = quat_to_rotation_matrix(state.q_body_to_enu)
        thrust = kf * np.sum(state.rotor_speed_radps**2)
        force[i] = rot[:, 2] * thrust + [0, 0, -total * params.gravity_mps2]
        com[i] = state.center_of_mass_enu_m
        slosh[i] = state.slosh_displacement_m[0]
        tilt[i] = rot[2, 0]
        if i < n:
            plant.step(dt, [hover] * 4)
    # the slosh oscillates and tilts the vehicle, so the thrust has a sideways part
    assert np.ptp(slosh) > 0.04
    assert np.ptp(tilt) > 1e-3
    velocity = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (force[1:] + force[:-1]), 0) * dt])
    velocity /= total
    displacement = np.concatenate(
        [[np.zeros(3)], np.cumsum(0.5 * (velocity[1:] + velocity[:-1]), 0) * dt]
    )
    moved = com - com[0]
    assert np.max(np.abs(moved[:, 0])) > 1e-3
    assert np.allclose(moved, displacement, atol=2e-6)


def test_centre_of_mass_drifts_uniformly_without_forces(sprayer):
    params = with_changes(
        sprayer,
        airframe={"drag_coefficients_body_n_per_mps2": (0.0, 0.0, 0.0), "ground_contact": False},
        rotors={"min_speed_radps": 0.0},
    )
    params = params.model_copy(update={"gravity_mps2": 0.0})
    plant = QuadrotorPlant(params)
    plant.reset(
        position_enu_m=(0, 0, 10),
        velocity_enu_mps=(1.0, 0.5, -0.2),
        omega_body_flu_radps=(0.2, -0.1, 0.3),
        rotor_speed_radps=[0.0] * 4,
        slosh_velocity_mps=(0.05, -0.04),
    )
    com, origin = [], []
    for _ in range(10):
        com.append(plant.state.center_of_mass_enu_m)
        origin.append(plant.state.position_enu_m)
        plant.step(0.1, [0.0] * 4)
    times = np.arange(10) * 0.1

    def departure_from_a_line(samples):
        samples = np.array(samples)
        fit = np.polyfit(times, samples, 1)
        return np.max(np.abs(samples - np.outer(times, fit[0]) - fit[1]))

    assert departure_from_a_line(com) < 1e-9
    # while the airframe itself does not move uniformly: it recoils from the liquid
    assert departure_from_a_line(origin) > 1e-4


def test_slosh_can_be_switched_off_leaving_a_frozen_liquid(sprayer):
    frozen = with_changes(sprayer, tank={"slosh_enabled": False})
    plant = QuadrotorPlant(frozen, fixed_base=True)
    plant.reset(slosh_displacement_m=(0.01, 0.0))
    plant.step(1.0, plant.state.rotor_speed_radps)
    assert plant.slosh_mode().slosh_mass_kg == 0.0
    assert np.allclose(plant.state.slosh_displacement_m, 0.0, atol=1e-6)
    assert plant.truth.slosh_force_world_n == pytest.approx(np.zeros(3))
    # the liquid still counts: same mass and CoM as the sloshing vehicle at rest
    sloshing = QuadrotorPlant(sprayer, fixed_base=True)
    assert plant.state.total_mass_kg == sloshing.state.total_mass_kg
    assert plant.state.center_of_mass_enu_m == pytest.approx(sloshing.state.center_of_mass_enu_m)
