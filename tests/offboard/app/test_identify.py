"""Which simulation profile the bare command picks, from what the vehicle says."""

from __future__ import annotations

import pytest

from offboard.app.identify import (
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


def test_ardupilot_sitl_is_an_explicit_choice_named_in_the_refusal():
    # --model quad and a JSON plant (the 30 kg sprayer) have the same parameters
    sitl = identity("ardupilot", 0, FRAME_CLASS=1, FRAME_TYPE=1, SIM_SPEEDUP=1)
    with pytest.raises(NoProfileMatch, match="--profile configs/sim-ardupilot-quad"):
        pick_simulation_profile(sitl)


@pytest.mark.parametrize(
    "vehicle",
    [
        identity("px4", 0x1234, SYS_AUTOSTART=4001),  # a real X quad airframe
        identity("px4", 0x1234),  # parameters unreadable
        identity("ardupilot", 0, FRAME_CLASS=1),  # no SIM_*: real hardware
        identity("ardupilot", 0, FRAME_CLASS=2, SIM_SPEEDUP=1),  # SITL hexa
        identity("px4", 0x1234, SYS_AUTOSTART=10016),  # none_iris: an external plant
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
