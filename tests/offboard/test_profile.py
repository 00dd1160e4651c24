"""Flight profiles: the bundled ones load, errors name the field, defaults are safe."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.configuration import ConfigError
from offboard.profile import Profile, apply_overrides, load_profile

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "name",
    [
        "sim-px4",
        "sim-ardupilot",
        "sim-px4-sih",
        "sim-ardupilot-quad",
        "field-px4",
        "field-ardupilot",
    ],
)
def test_bundled_profiles_load(name):
    profile = load_profile(REPO / "configs" / name)
    assert profile.name == name
    assert profile.is_field is name.startswith("field")
    if name.startswith("field"):
        # PX4 v1.16 never signs: a field-px4 that required signing would hear nothing
        assert profile.connection.signing.enabled is (name == "field-ardupilot")
        assert profile.flight.arming == "pilot" and profile.flight.takeoff == "airborne"
        assert profile.offboard_flight_roles == []
        assert profile.control.link_delay_s == "measured"
        assert profile.preflight.waive == ()
        assert profile.limits.max_tilt_deg <= 25.0
        # AIPI-SMC has not completed the firmware campaign: the field flies PID on the
        # gains measured through the firmware (the profile's comment has the figures)
        assert profile.control.controller == "pid"
        assert profile.control.gains.pid is not None
        assert profile.control.gains.pid.name == "pid-default.toml"


def test_profile_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n[limits]\nmax_tilt_deg = 80\n")
    with pytest.raises(ConfigError, match=r"limits\.max_tilt_deg"):
        load_profile(bad)
    bad.write_text('[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n[tank]\nsource = "mqtt"\n')
    with pytest.raises(ConfigError, match=r"tank.*mqtt"):
        load_profile(bad)
    bad.write_text("[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 100\n")
    with pytest.raises(ConfigError, match="vehicle"):
        load_profile(bad)
    bad.write_text('[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\ncolour = "red"\n')
    with pytest.raises(ConfigError, match=r"vehicle\.colour: unknown key"):
        load_profile(bad)


def test_profile_defaults_are_safe():
    profile = Profile.model_validate({"vehicle": {"dry_mass_kg": 18, "max_thrust_n": 900}})
    assert profile.failsafe.setpoint_watchdog_s < 1.0  # inside PX4's COM_OF_LOSS_T default
    assert profile.autopilot.guid_options_policy == "refuse"
    assert profile.autopilot.offboard_prestream_s > 1.0


def test_patience_fields_are_validated_and_cover_a_booting_autopilot():
    base = {"vehicle": {"dry_mass_kg": 18, "max_thrust_n": 900}}
    profile = Profile.model_validate(base)
    assert profile.autopilot.engage_patience_s >= 5.0
    assert profile.autopilot.ground_stall_patience_s >= 5.0
    with pytest.raises(ValueError, match="engage_patience_s"):
        Profile.model_validate({**base, "autopilot": {"engage_patience_s": 0}})
    with pytest.raises(ValueError, match="ground_stall_patience_s"):
        Profile.model_validate({**base, "autopilot": {"ground_stall_patience_s": -1}})


def test_overrides_change_one_value_each_and_keep_the_rest():
    base = load_profile(REPO / "configs" / "sim-px4")
    changed = apply_overrides(
        base,
        [
            "mission.spray_pass.length_m=20",
            "control.controller=pid",  # a bare word is a string
            'connection.ground_station_url="udpout:127.0.0.1:14551"',
            "autopilot.check_failsafe_params=false",
        ],
    )
    assert changed.mission.spray_pass.length_m == 20.0
    assert changed.control.controller == "pid"
    assert changed.connection.ground_station_url == "udpout:127.0.0.1:14551"
    assert changed.autopilot.check_failsafe_params is False
    # everything else as loaded, the resolved gain files included
    assert changed.control.gains == base.control.gains
    assert changed.vehicle == base.vehicle
    assert apply_overrides(base, []) is base


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("mission.spray_pass.lenght_m=20", r"mission\.spray_pass\.lenght_m: unknown key"),
        ("limits.max_tilt_deg=80", r"limits\.max_tilt_deg"),
        ("geofence.max_radius_m=inf", r"geofence"),  # no inf switches a limit off
        ("nosuch.x=1", "no section 'nosuch'"),
        ("vehicle.dry_mass_kg.x=1", "is a value, not a table"),
        ("length_m=20", "expected section.field=value"),
        ("mission.spray_pass.length_m", "expected section.field=value"),
    ],
)
def test_a_bad_override_is_one_error_naming_it(assignment, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(load_profile(REPO / "configs" / "sim-px4"), [assignment])


FIELD_HEAD = (
    'name = "field-test"\nkind = "field"\n[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n'
)


@pytest.mark.parametrize(
    ("flight", "unstated"),
    [
        ("", "flight.arming and flight.takeoff"),
        ('[flight]\narming = "pilot"\n', "flight.takeoff"),
        ('[flight]\ntakeoff = "airborne"\nlanding = "hold"\n', "flight.arming"),
    ],
)
def test_a_field_profile_must_state_who_arms_and_takes_off(tmp_path, flight, unstated):
    path = tmp_path / "field-test.toml"
    path.write_text(FIELD_HEAD + flight)
    with pytest.raises(ConfigError) as raised:
        load_profile(path)
    message = str(raised.value)
    assert "\n" not in message
    assert f"{unstated}: a field profile states who arms" in message


def test_a_field_profile_stating_its_roles_loads_whatever_it_chose(tmp_path):
    path = tmp_path / "field-test.toml"
    path.write_text(FIELD_HEAD + '[flight]\narming = "offboard"\ntakeoff = "airborne"\n')
    profile = load_profile(path)
    assert profile.is_field
    assert profile.offboard_flight_roles == ["flight.arming = 'offboard'"]
    # a simulation profile keeps the simulators' defaults: it arms and takes off by itself
    sim = load_profile(REPO / "configs" / "sim-px4")
    assert not sim.is_field
    assert sim.offboard_flight_roles == [
        "flight.arming = 'offboard'",
        "flight.takeoff = 'offboard'",
    ]


def test_a_profile_named_field_must_say_it_is_one(tmp_path):
    path = tmp_path / "field-test.toml"
    path.write_text(FIELD_HEAD.replace('kind = "field"\n', ""))
    with pytest.raises(ConfigError, match="kind: a profile named 'field-test' must say kind"):
        load_profile(path)


def test_overrides_keep_a_field_profile_explicit():
    field = load_profile(REPO / "configs" / "field-px4")
    changed = apply_overrides(field, ["flight.arming=offboard", 'preflight.waive=["tank"]'])
    assert changed.offboard_flight_roles == ["flight.arming = 'offboard'"]
    assert changed.preflight.waive == ("tank",)
    # a field- profile cannot pass for a simulation one
    with pytest.raises(ValueError, match="must say kind = 'field'"):
        Profile.model_validate({**field.model_dump(), "kind": "simulation"})


def test_an_excitation_table_is_validated_and_kept_off_field_profiles(tmp_path):
    head = "[vehicle]\ndry_mass_kg = 18\nmax_thrust_n = 900\n"
    path = tmp_path / "sim.toml"
    path.write_text(head + "[excitation]\nstarts_s = [3.0, 20.0]\namplitude_deg = 2.5\n")
    excitation = load_profile(path).excitation
    assert excitation is not None
    assert (excitation.starts_s, excitation.axes) == ([3.0, 20.0], ["roll", "pitch"])
    bare = Profile.model_validate({"vehicle": {"dry_mass_kg": 18, "max_thrust_n": 900}})
    assert bare.excitation is None
    for table, message in (
        ("starts_s = [3.0]\namplitude_deg = 30\n", r"excitation\.amplitude_deg"),
        ("starts_s = [3.0, 5.0]\n", r"excitation.*overlap"),
        ('starts_s = [3.0]\naxes = ["yaw"]\n', r"excitation\.axes"),
    ):
        path.write_text(head + "[excitation]\n" + table)
        with pytest.raises(ConfigError, match=message):
            load_profile(path)
    field = tmp_path / "field-test.toml"
    field.write_text(
        FIELD_HEAD + '[flight]\narming = "offboard"\ntakeoff = "airborne"\n'
        "[excitation]\nstarts_s = [3.0]\n"
    )
    with pytest.raises(ConfigError, match="excitation: identification flights"):
        load_profile(field)
