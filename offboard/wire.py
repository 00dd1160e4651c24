"""Each autopilot stack's rules for our setpoints, and the setpoint in the wire's frames.

Pure: the flight tick turns its ENU / FLU command into the SET_ATTITUDE_TARGET
content (FRD -> NED quaternion, FRD body rates, the stack's thrust and type_mask)
here and checks it one last time with :func:`check_setpoint` before anything may
leave the process. :mod:`offboard.autopilot.setpoints` only packs the result into
a pymavlink message. What differs between PX4 and ArduPilot on that path is one
:class:`StackTraits` record per stack, so no rule about a stack is written twice.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from offboard.frames import body_z_up, flu_to_frd, quat_enu_flu_to_ned_frd
from offboard.vec import all_finite, norm

# SET_ATTITUDE_TARGET type_mask bits (MAVLink common.xml ATTITUDE_TARGET_TYPEMASK)
BODY_ROLL_RATE_IGNORE = 1
BODY_PITCH_RATE_IGNORE = 2
BODY_YAW_RATE_IGNORE = 4
BODY_RATES_IGNORE = BODY_ROLL_RATE_IGNORE | BODY_PITCH_RATE_IGNORE | BODY_YAW_RATE_IGNORE


@dataclass(frozen=True)
class StackTraits:
    """What one autopilot stack does with an attitude + thrust setpoint."""

    name: str
    # the rate ignore bits sent with a body-rate feed-forward
    rate_ignore_mask: int
    # the stack's attitude loop adds our roll/pitch rates as feed-forward
    rates_reach_attitude_loop: bool
    # what SET_ATTITUDE_TARGET.thrust means to the stack (docs/frames.md)
    thrust_semantics: str
    # the mode our setpoints fly in, and the modes each hand-back action may end in
    engaged_mode: str
    hand_back_modes: Mapping[str, frozenset[str]]

    def thrust_to_wire(self, thrust_norm: float) -> float:
        """Our normalised collective thrust (0..1) in the stack's meaning: both stacks
        take it as it is (ArduCopter with GUID_OPTIONS bit 3, checked before flight)."""
        return thrust_norm


PX4 = StackTraits(
    name="px4",
    # mavlink_receiver: with an attitude, roll and pitch rates are dropped; the yaw
    # rate is the setpoint's yaw feed-forward. Send only what it uses.
    rate_ignore_mask=BODY_ROLL_RATE_IGNORE | BODY_PITCH_RATE_IGNORE,
    rates_reach_attitude_loop=False,
    thrust_semantics="normalised collective thrust, 0..1 (OFFBOARD)",
    engaged_mode="OFFBOARD",
    hand_back_modes={
        "hold": frozenset({"AUTO.LOITER"}),
        "land": frozenset({"AUTO.LAND"}),
        "return": frozenset({"AUTO.RTL"}),
    },
)

ARDUPILOT = StackTraits(
    name="ardupilot",
    # GCS_Mavlink: body rates all three or none (a partial set re-initialises guided);
    # AC_AttitudeControl::input_quaternion adds them as feed-forward
    rate_ignore_mask=0,
    rates_reach_attitude_loop=True,
    thrust_semantics="normalised collective thrust, 0..1 (GUIDED_NOGPS, GUID_OPTIONS bit 3)",
    engaged_mode="GUIDED_NOGPS",
    hand_back_modes={
        # LOITER needs a position estimate; the driver falls back to ALT_HOLD
        "hold": frozenset({"LOITER", "ALT_HOLD"}),
        "land": frozenset({"LAND"}),
        "return": frozenset({"RTL"}),
    },
)

STACKS: Mapping[str, StackTraits] = {PX4.name: PX4, ARDUPILOT.name: ARDUPILOT}


def stack_traits(name: str) -> StackTraits:
    """The traits of ``px4`` or ``ardupilot``; ``ValueError`` for any other name."""
    try:
        return STACKS[name]
    except KeyError:
        raise ValueError(
            f"unknown autopilot stack {name!r}; choose from {sorted(STACKS)}"
        ) from None


@dataclass(frozen=True)
class AttitudeTarget:
    """One SET_ATTITUDE_TARGET's content, in the wire's frames."""

    q_frd_to_ned: np.ndarray
    thrust: float  # the stack's own thrust meaning (StackTraits.thrust_to_wire)
    body_rate_frd_radps: np.ndarray | None = None  # None: all three rates ignored
    # the rate ignore bits when rates are sent (StackTraits.rate_ignore_mask)
    rate_ignore_mask: int = 0

    @property
    def type_mask(self) -> int:
        if self.body_rate_frd_radps is None:
            return BODY_RATES_IGNORE
        return self.rate_ignore_mask & BODY_RATES_IGNORE


def attitude_target(
    q_body_to_enu: np.ndarray,
    thrust: float,
    body_rate_flu_radps: np.ndarray | None = None,
    rate_ignore_mask: int = 0,
) -> AttitudeTarget:
    """The attitude target for an FLU -> ENU attitude, a wire thrust and, optionally,
    a body-rate feed-forward in FLU (sent in FRD; ``rate_ignore_mask`` marks the rates
    the stack should ignore, ``ValueError`` if a rate is not finite)."""
    rates = None
    if body_rate_flu_radps is not None:
        rates = flu_to_frd(np.asarray(body_rate_flu_radps, dtype=float))
        if rates.shape != (3,) or not all_finite(rates):
            raise ValueError(f"non-finite body-rate setpoint {body_rate_flu_radps!r}")
    return AttitudeTarget(
        quat_enu_flu_to_ned_frd(q_body_to_enu), float(thrust), rates, rate_ignore_mask
    )


def check_setpoint(
    q_ned_frd: np.ndarray, thrust: float, max_tilt_rad: float, max_thrust: float
) -> str | None:
    """The final guard: why this setpoint must not be sent, or None if it may."""
    q = np.asarray(q_ned_frd, dtype=float)
    if q.shape != (4,) or not all_finite(q):
        return "non-finite attitude setpoint"
    if abs(norm(q) - 1.0) > 1e-3:
        return "attitude quaternion not unit length"
    if not math.isfinite(thrust):
        return "non-finite thrust"
    if not 0.0 <= thrust <= max_thrust + 1e-9:
        return f"thrust {thrust:.3f} outside 0..{max_thrust:.3f}"
    # tilt: the angle between body down (FRD z) and world down (NED z)
    tilt_cos = body_z_up(q)
    if tilt_cos < math.cos(max_tilt_rad) - 1e-6:
        return f"tilt {math.degrees(math.acos(max(-1.0, tilt_cos))):.1f} deg above the limit"
    return None
