"""The mode maps: PX4's main/sub encoding and ArduCopter's numbers, both directions."""

from __future__ import annotations

import pytest

from offboard.mavlink.modes import (
    ArduCopterMode,
    Px4AutoSubMode,
    Px4MainMode,
    ardupilot_custom_mode_from_name,
    ardupilot_mode_name,
    px4_custom_mode,
    px4_custom_mode_from_name,
    px4_decode_custom_mode,
    px4_is_main_mode,
    px4_mode_name,
)


def test_px4_main_mode_sits_in_bits_16_to_23_and_sub_mode_in_24_to_31():
    assert px4_custom_mode(Px4MainMode.OFFBOARD) == 0x00060000
    assert px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER) == 0x03040000
    assert px4_decode_custom_mode(0x06040000) == (4, 6)


@pytest.mark.parametrize(
    "name", ["MANUAL", "ALTCTL", "POSCTL", "OFFBOARD", "STABILIZED", "AUTO.LOITER", "AUTO.RTL"]
)
def test_px4_names_round_trip(name):
    assert px4_mode_name(px4_custom_mode_from_name(name)) == name


def test_px4_unknown_modes_are_shown_not_invented():
    assert px4_mode_name(px4_custom_mode(99)) == "0x630000"
    assert px4_mode_name(px4_custom_mode(Px4MainMode.AUTO, 42)) == "AUTO.42"
    with pytest.raises(KeyError, match="AUTO"):
        px4_custom_mode_from_name("AUTO")
    with pytest.raises(KeyError, match="BOGUS"):
        px4_custom_mode_from_name("BOGUS")


def test_px4_main_mode_test_ignores_the_sub_mode():
    word = px4_custom_mode(Px4MainMode.OFFBOARD, 3)
    assert px4_is_main_mode(word, Px4MainMode.OFFBOARD)
    assert not px4_is_main_mode(px4_custom_mode(Px4MainMode.POSCTL), Px4MainMode.OFFBOARD)


@pytest.mark.parametrize("mode", list(ArduCopterMode))
def test_ardupilot_names_round_trip(mode):
    assert ardupilot_custom_mode_from_name(ardupilot_mode_name(mode)) == mode


def test_ardupilot_numbers_are_arducopters():
    assert ArduCopterMode.GUIDED_NOGPS == 20
    assert ArduCopterMode.LAND == 9
    assert ardupilot_mode_name(8) == "8"  # no mode 8 in ArduCopter
    with pytest.raises(KeyError):
        ardupilot_custom_mode_from_name("OFFBOARD")
