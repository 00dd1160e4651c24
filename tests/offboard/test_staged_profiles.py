"""The staged first flights' profiles (docs/field-guide.md section 17): each one a field
profile that waits for the pilot, flies less than the next stage, inside a tighter fence."""

from __future__ import annotations

import pytest

from offboard.missions import SprayPass
from offboard.profile import load_profile
from tests.offboard.mock_harness import REPO

STACKS = ("px4", "ardupilot")


def stage(stack: str, name: str = ""):
    return load_profile(REPO / "configs" / (f"field-{stack}-{name}" if name else f"field-{stack}"))


@pytest.mark.parametrize("stack", STACKS)
def test_each_stage_is_a_field_profile_the_pilot_engages(stack):
    for name in ("hover", "line", ""):
        profile = stage(stack, name)
        assert profile.is_field and profile.autopilot.expect == stack
        assert (profile.flight.arming, profile.flight.takeoff) == ("pilot", "airborne")
        assert profile.flight.landing == "hold" and profile.engage.source == "rc_or_gcs"
        assert profile.preflight.waive == ()


@pytest.mark.parametrize("stack", STACKS)
def test_the_stages_grow_tether_then_one_line_then_the_full_pass(stack):
    hover, line, full = stage(stack, "hover"), stage(stack, "line"), stage(stack, "")
    assert hover.mission.kind == "hover" and not hover.mission.hover.pump_on
    assert hover.mission.hover.position_enu_m[2] <= 2.0  # within a tether's reach
    assert hover.geofence.max_altitude_m <= 3.0 and hover.geofence.max_radius_m <= 3.0
    assert SprayPass(line.mission.spray_pass).line_count == 1
    assert SprayPass(full.mission.spray_pass).line_count > 1
    for key in ("max_radius_m", "max_altitude_m"):
        values = [getattr(p.geofence, key) for p in (hover, line, full)]
        assert values == sorted(values) and values[0] < values[-1], key
    for key in ("max_tilt_deg", "max_speed_mps"):
        values = [getattr(p.limits, key) for p in (hover, line, full)]
        assert values == sorted(values) and values[0] < values[-1], key
    # everything else as the full profile: the same link, vehicle, controller and gains
    for section in ("connection", "autopilot", "control", "vehicle", "tank", "failsafe"):
        assert getattr(hover, section) == getattr(full, section), section
        assert getattr(line, section) == getattr(full, section), section
