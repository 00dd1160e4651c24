"""Discharge: pump lag, mass conservation, running dry, orifice and eq. 9 laws."""

import math

import numpy as np
import pytest

from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import QuadrotorPlant


def _pumping(plant, flow_lpm, seconds, chunk_s=0.01):
    plant.set_pump_flow_cmd_lpm(flow_lpm)
    n = round(seconds / chunk_s)
    flows = [plant.state.pump_flow_lpm]
    masses = [plant.state.liquid_mass_kg]
    for _ in range(n):
        plant.step(chunk_s, plant.state.rotor_speed_radps)
        flows.append(plant.state.pump_flow_lpm)
        masses.append(plant.state.liquid_mass_kg)
    return np.array(flows), np.array(masses)


def test_liquid_lost_equals_the_first_order_pump_volume(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    flow, tau, t = 6.0, sprayer.discharge.pump_time_constant_s, 20.0
    rho = sprayer.tank.liquid_density_kgpm3
    m0 = plant.state.liquid_mass_kg
    flows, _ = _pumping(plant, flow, t)
    # integral of Q (1 - exp(-t/tau)) dt
    expected_kg = rho * flow / 60000.0 * (t - tau * (1 - math.exp(-t / tau)))
    lost = m0 - plant.state.liquid_mass_kg
    assert lost == pytest.approx(expected_kg, rel=1e-6)
    assert plant.state.dispensed_liquid_kg == pytest.approx(lost, rel=1e-12)
    # the reported flow integrates to the same mass (trapezoid over 10 ms samples)
    integrated = rho / 60000.0 * np.sum(0.5 * (flows[1:] + flows[:-1])) * 0.01
    assert integrated == pytest.approx(lost, rel=1e-4)
    assert plant.state.liquid_mass_rate_kgps == pytest.approx(-rho * flows[-1] / 60000.0)
    assert plant.state.liquid_volume_l == pytest.approx(plant.state.liquid_mass_kg / rho * 1000)


def test_pump_runs_dry_and_never_goes_negative(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    plant.reset(liquid_mass_kg=0.5)
    flows, masses = _pumping(plant, 8.0, 10.0)
    assert np.all(masses >= 0.0)
    assert plant.state.liquid_mass_kg < 1e-6
    assert plant.state.pump_flow_lpm < 1e-3
    assert flows.max() > 7.5
    assert plant.state.fill_height_m < 1e-6
    # the flow command above the pump's range is clamped
    plant.reset()
    plant.set_pump_flow_cmd_lpm(100.0)
    plant.step(5.0, plant.state.rotor_speed_radps)
    assert plant.state.pump_flow_lpm == pytest.approx(sprayer.discharge.pump_max_flow_lpm, rel=1e-3)


def test_mass_and_inertia_follow_the_fill(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    full = plant.state
    plant.set_liquid_mass_kg(4.0)
    low = plant.state
    assert full.total_mass_kg - low.total_mass_kg == pytest.approx(full.liquid_mass_kg - 4.0)
    area = sprayer.tank.length_m * sprayer.tank.width_m
    assert low.fill_height_m == pytest.approx(4.0 / 1000.0 / area)
    # less liquid hanging under the rotors: smaller roll/pitch inertia
    assert low.inertia_body_kgm2[0, 0] < full.inertia_body_kgm2[0, 0]
    assert low.inertia_body_kgm2[1, 1] < full.inertia_body_kgm2[1, 1]
    # the composite CoM rises towards the dry CoM (the body origin)
    assert full.center_of_mass_enu_m[2] < low.center_of_mass_enu_m[2] < 0.0


def test_gravity_orifice_follows_torricelli(sprayer):
    params = with_changes(
        sprayer,
        discharge={"model": "torricelli", "nozzle_area_m2": 2e-5, "discharge_coefficient": 0.6},
    )
    plant = QuadrotorPlant(params, fixed_base=True)
    area = params.tank.length_m * params.tank.width_m
    h0 = plant.state.fill_height_m
    plant.set_pump_flow_cmd_lpm(1.0)  # opens the valve
    plant.step(100.0, plant.state.rotor_speed_radps)
    # dh/dt = -C_d a sqrt(2 g h) / A  =>  sqrt(h) falls linearly
    rate = 0.6 * 2e-5 * math.sqrt(2 * params.gravity_mps2) / (2 * area)
    expected_h = (math.sqrt(h0) - rate * 100.0) ** 2
    assert plant.state.fill_height_m == pytest.approx(expected_h, rel=1e-6)


def test_paper_eq9_drains_exponentially_and_imperceptibly(paper_vehicle):
    plant = QuadrotorPlant(paper_vehicle, fixed_base=True)
    m0 = plant.state.liquid_mass_kg
    plant.set_pump_flow_cmd_lpm(1.0)
    plant.step(30.0, plant.state.rotor_speed_radps)
    dis, tank = paper_vehicle.discharge, paper_vehicle.tank
    # mdot = -k_c rho S_n h with h = m / (rho A): m = m0 exp(-k_c S_n t / A)
    area = tank.length_m * tank.width_m
    expected = m0 * math.exp(-dis.paper_kc_per_s * dis.nozzle_area_m2 * 30.0 / area)
    assert plant.state.liquid_mass_kg == pytest.approx(expected, rel=1e-9)
    # the printed constants drain about 3 mg/s: nowhere near the figures' 5 -> 1 kg
    assert m0 - plant.state.liquid_mass_kg < 1e-3


def test_jet_reaction_lifts_the_vehicle(sprayer):
    plant = QuadrotorPlant(sprayer, fixed_base=True)
    plant.set_pump_flow_cmd_lpm(8.0)
    plant.step(5.0, plant.state.rotor_speed_radps)
    q = plant.state.pump_flow_lpm / 60000.0
    expected = sprayer.tank.liquid_density_kgpm3 * q * q / sprayer.discharge.nozzle_area_m2
    assert plant.truth.other_force_world_n[2] == pytest.approx(expected, rel=1e-9)
    assert expected > 1.0
