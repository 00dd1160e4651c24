"""Flight profiles: the bundled ones load, errors name the field, defaults are safe."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.configuration import ConfigError
from offboard.profile import Profile, load_profile

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["sim-px4", "sim-ardupilot", "field-px4", "field-ardupilot"])
def test_bundled_profiles_load(name):
    profile = load_profile(REPO / "configs" / name)
    assert profile.name == name
    if name.startswith("field"):
        assert profile.connection.signing.enabled
        assert profile.flight.arming == "pilot"
        assert profile.limits.max_tilt_deg <= 25.0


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
