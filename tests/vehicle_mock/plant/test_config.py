"""Vehicle configs load, and bad ones fail with an error naming the field."""

from pathlib import Path

import pytest

from offboard.configuration import ConfigError
from tests.vehicle_mock.plant.conftest import with_changes
from vehicle_mock.plant import QuadrotorPlant, load_vehicle

SPRAYER = "configs/vehicles/sprayer-30kg.toml"


def test_both_vehicles_load():
    sprayer = load_vehicle(SPRAYER)
    paper = load_vehicle("paper-table1")
    assert 20 <= sprayer.initial_mass_kg <= 40
    assert 10 <= sprayer.tank.capacity_l <= 20
    assert 1 <= sprayer.discharge.pump_max_flow_lpm <= 8
    assert paper.airframe.mass_kg == 12.0
    assert paper.tank.initial_liquid_kg == pytest.approx(5.0, rel=1e-5)
    assert paper.rotors.arm_length_m == 0.225


def _write_variant(tmp_path, old, new):
    text = Path(SPRAYER).read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("mass_kg = 18.0", "mass_kg = -18.0", "airframe.mass_kg"),
        ("initial_liquid_l = 16.0", "initial_liquid_l = 17.0", "initial_liquid_l"),
        ("capacity_l = 16.0", "capacity_l = 30.0", "capacity_l"),
        ("nozzle_area_m2 = 5.5e-6", "nozzle_area_m2 = 0.0", "nozzle_area_m2"),
        ("liquid_density_kgpm3 = 1000.0", "liquid_density_kgpm3 = 0", "liquid_density"),
        ("max_speed_radps = 600.0", "max_speed_radps = 50.0", "max_speed_radps"),
        ("spin_directions = [1, 1, -1, -1]", "spin_directions = [1, 2, -1, -1]", "spin"),
        ("slosh_damping_ratio = 0.03", "slosh_damping_ratio = -0.1", "slosh_damping_ratio"),
        ("inertia_kgm2 = [1.1, 1.1, 2.0]", "inertia_kgm2 = [1.1, -1.1, 2.0]", "inertia_kgm2"),
        ("ground_contact = true", "ground_contact = true\nwheels = 4", "airframe.wheels"),
    ],
)
def test_bad_parameters_name_the_field(tmp_path, old, new, field):
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert field in message and str(path) in message


def test_missing_file_is_a_config_error():
    with pytest.raises(ConfigError, match="no such config file"):
        load_vehicle("configs/vehicles/no-such-vehicle.toml")


def test_flow_through_a_zero_area_nozzle_is_refused(sprayer):
    closed = with_changes(sprayer, discharge={"pump_max_flow_lpm": 0.0, "nozzle_area_m2": 0.0})
    plant = QuadrotorPlant(closed)
    with pytest.raises(ConfigError, match="nozzle_area_m2"):
        plant.set_pump_flow_cmd_lpm(2.0)
    plant.set_pump_flow_cmd_lpm(0.0)  # off is fine


def test_scripted_liquid_mass_beyond_capacity_is_refused(sprayer):
    plant = QuadrotorPlant(sprayer)
    with pytest.raises(ConfigError, match="liquid_mass_kg"):
        plant.set_liquid_mass_kg(sprayer.tank.capacity_kg + 1.0)
    with pytest.raises(ConfigError, match="liquid_mass_kg"):
        plant.set_liquid_mass_kg(-1.0)


def test_warm_up_leaves_state_time_and_random_streams_untouched():
    """Gusts draw from the plant's random stream: a warmed plant flies the same."""
    gusty = load_vehicle(SPRAYER)
    gusty = with_changes(gusty, wind={"gust_std_enu_mps": [1.0, 1.0, 0.5]})
    warmed = QuadrotorPlant(gusty, physics_hz=1000, seed=3)
    cold = QuadrotorPlant(gusty, physics_hz=1000, seed=3)
    warmed.warm_up()
    assert warmed.t_s == 0.0
    hover = warmed.allocate(warmed.state.total_mass_kg * gusty.gravity_mps2 * 1.1, [0, 0, 0])
    for plant in (warmed, cold):
        plant.step(0.5, hover)
    assert warmed.state.position_enu_m[2] > 0.0  # it flew, in gusts
    assert (warmed.state.position_enu_m == cold.state.position_enu_m).all()
    assert (warmed.state.velocity_enu_mps == cold.state.velocity_enu_mps).all()
