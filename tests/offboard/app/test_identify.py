"""Which simulation profile the bare command picks, from what the vehicle says."""

from __future__ import annotations

import pytest

from offboard.app.identify import (
    FIRMWARE_SPRAYER_PROFILES,
    AutopilotIdentity,
    NoProfileMatch,
    identify_autopilot,
    pick_simulation_profile,
    version_text,
)
from offboard.mavlink import MavlinkEndpoint
from offboard.profile import load_profile
from tests.offboard.mock_harness import REPO, running_mock

MOCK_UID = 0x4D4F434B00000001


def identity(stack: str, uid: int | None = None, **params: float) -> AutopilotIdentity:
    return AutopilotIdentity(stack, 1, 2, "1.0.0", uid, dict(params))


@pytest.mark.parametrize("stack", ["px4", "ardupilot"])
def test_the_mock_flies_the_sprayer_profile(stack):
    # even with SITL-looking parameters: the mock's identity decides
    picked = pick_simulation_profile(identity(stack, MOCK_UID, SYS_AUTOSTART=10040))
    assert picked == f"sim-{stack}"


def test_px4_sih_quadrotor_flies_the_sih_profile():
    sih = identity("px4", 0x4954414C44494E6E, SYS_AUTOSTART=10040, SIH_MASS=1.0)
    assert pick_simulation_profile(sih) == "sim-px4-sih"


def test_ardupilot_sitls_own_quad_flies_the_sitl_quad_profile():
    # sim_vehicle.py -v ArduCopter / arducopter --model quad: a + quad, no sprayer
    sitl = identity("ardupilot", 0, FRAME_CLASS=1, FRAME_TYPE=0, SIM_SPEEDUP=1, SPRAY_ENABLE=0)
    assert pick_simulation_profile(sitl) == "sim-ardupilot-quad"
    assert "SITL, FRAME_CLASS 1, no sprayer output" in sitl.describe()


def test_the_sprayer_plant_through_ardupilot_sitl_flies_the_firmware_profile():
    # configs/firmware/ardupilot-sprayer-30kg.parm: the pump on SERVO9 (SprayerPump)
    sprayer = identity(
        "ardupilot", 0, FRAME_CLASS=1, FRAME_TYPE=1, SIM_SPEEDUP=1, SPRAY_ENABLE=1,
        SERVO1_FUNCTION=33, SERVO9_FUNCTION=22,
    )  # fmt: skip
    assert pick_simulation_profile(sprayer) == "firmware/ardupilot-offboard"
    assert "sprayer pump SERVO9_FUNCTION = 22" in sprayer.describe()


def test_the_sprayer_plant_through_px4_sitl_flies_the_firmware_profile():
    # vehicle-mock --autopilot px4 --firmware: none_iris (10016), the pump on MAIN 5
    sprayer = identity(
        "px4", 0x1234, SYS_AUTOSTART=10016, SIM_BAT_DRAIN=60, PWM_MAIN_FUNC1=101,
        PWM_MAIN_FUNC5=301,
    )  # fmt: skip
    assert pick_simulation_profile(sprayer) == "firmware/px4-offboard"
    described = sprayer.describe()
    assert "SITL, external physics, SYS_AUTOSTART 10016" in described
    assert "sprayer pump PWM_MAIN_FUNC5 = 301" in described and "SIH_MASS" not in described


def test_the_sih_quadrotor_is_described_as_such():
    sih = identity("px4", 0x1234, SYS_AUTOSTART=10040, SIH_MASS=1.0)
    assert "SITL, SIH quadrotor, SIH_MASS 1 kg" in sih.describe()


@pytest.mark.parametrize(
    "vehicle",
    [
        identity("px4", 0x1234, SYS_AUTOSTART=4001),  # a real X quad airframe
        identity("px4", 0x1234),  # parameters unreadable
        identity("ardupilot", 0, FRAME_CLASS=1),  # no SIM_*: real hardware
        identity("ardupilot", 0, FRAME_CLASS=2, SIM_SPEEDUP=1),  # SITL hexa
        identity("px4", 0x1234, SYS_AUTOSTART=10016),  # none_iris: not known to be SITL
        # SITL on an external plant that has no sprayer output: not ours
        identity("px4", 0x1234, SYS_AUTOSTART=10016, SIM_BAT_DRAIN=60, PWM_MAIN_FUNC1=101),
        identity("ardupilot", 0, FRAME_CLASS=1, SPRAY_ENABLE=1, SERVO9_FUNCTION=22),  # real
        identity("px4", 0x1234, SYS_AUTOSTART=10040),  # SIH, mass unreadable
        identity("px4", 0x1234, SYS_AUTOSTART=10040, SIH_MASS=2.5),  # SIH, heavier
    ],
)
def test_a_field_vehicle_is_never_given_a_profile_implicitly(vehicle):
    with pytest.raises(NoProfileMatch, match="--profile"):
        pick_simulation_profile(vehicle)


def test_every_pick_is_a_shipped_valid_profile():
    for name in ("sim-px4", "sim-ardupilot", "sim-px4-sih", "sim-ardupilot-quad"):
        profile = load_profile(REPO / "configs" / name)
        assert profile.name == name
        assert profile.autopilot.expect in name
    for stack, name in FIRMWARE_SPRAYER_PROFILES.items():
        profile = load_profile(REPO / "configs" / name)
        assert not profile.is_field and profile.autopilot.expect == stack
        assert profile.vehicle.dry_mass_kg == 18.0  # the sprayer plant (vehicles/sprayer-30kg)


def test_version_words_as_the_stacks_pack_them():
    assert version_text(0x011000FF) == "1.16.0"  # PX4 v1.16.0 official
    assert version_text(0x04070000) == "4.7.0-dev"  # ArduCopter 4.7-dev


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_identify_the_mock_over_the_link(personality, tmp_path):
    async with running_mock(personality, tmp_path) as (_vehicle, _runner, url):
        endpoint = await MavlinkEndpoint.open(url, source_system=1, source_component=191)
        try:
            found = await identify_autopilot(endpoint, timeout_s=10.0)
        finally:
            await endpoint.close()
    assert found.stack == personality
    assert found.is_mock
    assert found.version == {"px4": "1.16.0", "ardupilot": "4.7.0-dev"}[personality]
    assert pick_simulation_profile(found) == f"sim-{personality}"
    assert "vehicle mock" in found.describe()
