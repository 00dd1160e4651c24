"""Flight-mode codes of the two autopilot stacks, both directions.

A HEARTBEAT's ``custom_mode`` (and ``MAV_CMD_DO_SET_MODE`` param2/param3) means
something different on each stack:

* PX4 packs a *main mode* into bits 16-23 and, for AUTO, a *sub mode* into bits
  24-31 (``px4_custom_mode_t`` in PX4's ``px4_custom_mode.h``); ``DO_SET_MODE``
  takes them as param2 = main, param3 = sub.
* ArduCopter numbers its modes (``Mode::Number``) and puts the number itself in
  ``custom_mode``; ``DO_SET_MODE`` takes it as param2.

Names are the stacks' own: PX4's ``MAIN`` names and ``AUTO.<SUB>`` for the AUTO
sub modes, ArduCopter's mode enum names.
"""

from __future__ import annotations

import enum


class Px4MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


_PX4_MAIN_SHIFT = 16
_PX4_SUB_SHIFT = 24


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """The ``custom_mode`` word of PX4 ``main`` (and AUTO ``sub``) mode."""
    if not (0 <= main <= 0xFF and 0 <= sub <= 0xFF):
        raise ValueError(f"PX4 main/sub mode out of range: {main}/{sub}")
    return (main << _PX4_MAIN_SHIFT) | (sub << _PX4_SUB_SHIFT)


def px4_decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main, sub)`` of a PX4 ``custom_mode`` word."""
    return (custom_mode >> _PX4_MAIN_SHIFT) & 0xFF, (custom_mode >> _PX4_SUB_SHIFT) & 0xFF


def px4_mode_name(custom_mode: int) -> str:
    """``OFFBOARD``, ``AUTO.LOITER``, ...; the word in hex if PX4 has no such mode."""
    main, sub = px4_decode_custom_mode(custom_mode)
    try:
        main_mode = Px4MainMode(main)
    except ValueError:
        return f"{custom_mode:#x}"
    if main_mode is not Px4MainMode.AUTO:
        return main_mode.name
    try:
        return f"AUTO.{Px4AutoSubMode(sub).name}"
    except ValueError:
        return f"AUTO.{sub}"


def px4_custom_mode_from_name(name: str) -> int:
    """Inverse of :func:`px4_mode_name` (``KeyError`` naming the mode if unknown)."""
    main_name, _, sub_name = name.upper().partition(".")
    try:
        main = Px4MainMode[main_name]
        sub = Px4AutoSubMode[sub_name] if sub_name else 0
    except KeyError:
        raise KeyError(f"no PX4 mode {name!r}") from None
    if (main is Px4MainMode.AUTO) != bool(sub):
        raise KeyError(f"no PX4 mode {name!r} (AUTO needs a sub mode, others have none)")
    return px4_custom_mode(main, sub)


def px4_is_main_mode(custom_mode: int, main: Px4MainMode) -> bool:
    """Whether ``custom_mode`` is in main mode ``main`` (any sub mode)."""
    return px4_decode_custom_mode(custom_mode)[0] == main


class ArduCopterMode(enum.IntEnum):
    """ArduCopter's ``Mode::Number`` (the HEARTBEAT ``custom_mode``)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21


def ardupilot_mode_name(custom_mode: int) -> str:
    """``GUIDED_NOGPS``, ``LOITER``, ...; the number itself if ArduCopter has no such mode."""
    try:
        return ArduCopterMode(custom_mode).name
    except ValueError:
        return str(custom_mode)


def ardupilot_custom_mode_from_name(name: str) -> int:
    """Inverse of :func:`ardupilot_mode_name` (``KeyError`` naming the mode if unknown)."""
    try:
        return int(ArduCopterMode[name.upper()])
    except KeyError:
        raise KeyError(f"no ArduCopter mode {name!r}") from None
