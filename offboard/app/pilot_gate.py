"""Engage and abort from the pilot's hands: the RC switch and the ground station's command.

Pure: each poll the flight hands a :class:`PilotInput` (the switch channel's PWM and
the age of the latest RC_CHANNELS, the ground station's latest request) to
:meth:`PilotGate.update` and gets a :class:`GateDecision` back. No asyncio, no
MAVLink, no clock of its own.

The rules (``[engage]`` in the profile)::

    WAITING  --(switch seen off, then on; or the GCS engage)--> ENGAGED
    ENGAGED  --(switch moved to off; GCS abort; switch silent)--> ABORTED

* A switch must be seen in the off position (``<= rc_abort_pwm``) before the on
  position (``>= rc_engage_pwm``) engages: a switch that is already on when the
  process starts (a restart after a crash, a pilot who forgot it) never engages on
  its own; the pilot has to cycle it. Between the two thresholds nothing changes.
* Engaged, the switch aborts when it moves into the off position (an edge, so a
  ground-station engage with the switch lying off is not aborted at once), and,
  when it was the switch that engaged, when RC_CHANNELS has been silent for
  ``rc_timeout_s`` (the switch can no longer be read).
* ``source = "none"``: engaged at once, never aborted from here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from offboard.profile import EngageConfig

GCS_ENGAGE = 1
GCS_ABORT = 0


class Verdict(enum.Enum):
    WAIT = "wait"  # idle: the pilot has not engaged
    ENGAGE = "engage"  # this poll: start the take-over
    ENGAGED = "engaged"  # keep flying
    ABORT = "abort"  # stop setpoints, pump off, hand back
    GIVE_UP = "give_up"  # waited engage.wait_s without an engage


class Switch(enum.Enum):
    OFF = "off"
    MIDDLE = "middle"
    ON = "on"
    UNKNOWN = "unknown"  # no fresh RC_CHANNELS that carries the channel


@dataclass(frozen=True)
class PilotInput:
    now_s: float
    rc_pwm: int | None = None  # the switch channel's PWM (None: not reported)
    rc_age_s: float = math.inf  # age of the latest RC_CHANNELS
    gcs_request: int | None = None  # GCS_ENGAGE / GCS_ABORT received since the last poll


@dataclass(frozen=True)
class GateDecision:
    verdict: Verdict
    reason: str = ""  # why (ENGAGE / ABORT / GIVE_UP), or what is awaited (WAIT)


class PilotGate:
    """See the module docstring."""

    def __init__(self, config: EngageConfig) -> None:
        self.config = config
        self._engaged = False
        self._aborted = False
        self._engaged_by_rc = False
        self._seen_off = False
        self._last = Switch.UNKNOWN
        self._wait_t0: float | None = None

    @property
    def engaged(self) -> bool:
        return self._engaged and not self._aborted

    def switch(self, inp: PilotInput) -> Switch:
        c = self.config
        if inp.rc_pwm is None or not inp.rc_age_s <= c.rc_timeout_s or inp.rc_pwm <= 0:
            return Switch.UNKNOWN
        if inp.rc_pwm >= c.rc_engage_pwm:
            return Switch.ON
        if inp.rc_pwm <= c.rc_abort_pwm:
            return Switch.OFF
        return Switch.MIDDLE

    def describe(self, inp: PilotInput) -> str:
        """What the gate is waiting for, for the status line."""
        c = self.config
        parts = []
        if c.uses_rc:
            position = self.switch(inp)
            now = "no RC_CHANNELS" if position is Switch.UNKNOWN else f"{inp.rc_pwm} us"
            step = "on" if self._seen_off else "off, then on"
            parts.append(
                f"RC{c.rc_channel} {step} (off <= {c.rc_abort_pwm}, on >= {c.rc_engage_pwm};"
                f" now {now})"
            )
        if c.uses_gcs:
            parts.append("the ground station's MAV_CMD_USER_1 param1 = 1")
        return "the pilot's engage: " + " or ".join(parts)

    def update(self, inp: PilotInput) -> GateDecision:
        c = self.config
        position = self.switch(inp) if c.uses_rc else Switch.UNKNOWN
        previous, self._last = self._last, position
        if self._aborted:
            return GateDecision(Verdict.ABORT, "aborted")
        if c.source == "none":
            if self._engaged:
                return GateDecision(Verdict.ENGAGED)
            self._engaged = True
            return GateDecision(Verdict.ENGAGE, "no engage switch in the profile")
        if not self._engaged:
            return self._waiting(inp, position)
        request = inp.gcs_request if c.uses_gcs else None
        if request == GCS_ABORT:
            return self._abort("the ground station's abort (MAV_CMD_USER_1 param1 = 0)")
        if position is Switch.OFF and previous in (Switch.ON, Switch.MIDDLE):
            return self._abort(f"RC{c.rc_channel} switched off ({inp.rc_pwm} us)")
        if self._engaged_by_rc and position is Switch.UNKNOWN:
            age = "never" if not math.isfinite(inp.rc_age_s) else f"{inp.rc_age_s:.1f} s ago"
            return self._abort(
                f"RC{c.rc_channel} cannot be read (last RC_CHANNELS {age}, limit "
                f"{c.rc_timeout_s:.1f} s)"
            )
        return GateDecision(Verdict.ENGAGED)

    def _waiting(self, inp: PilotInput, position: Switch) -> GateDecision:
        c = self.config
        if self._wait_t0 is None:
            self._wait_t0 = inp.now_s
        if position is Switch.OFF:
            self._seen_off = True
        if c.uses_rc and position is Switch.ON and self._seen_off:
            self._engaged = self._engaged_by_rc = True
            return GateDecision(Verdict.ENGAGE, f"RC{c.rc_channel} switched on ({inp.rc_pwm} us)")
        if c.uses_gcs and inp.gcs_request == GCS_ENGAGE:
            self._engaged = True
            return GateDecision(Verdict.ENGAGE, "the ground station's engage (MAV_CMD_USER_1)")
        if c.wait_s is not None and inp.now_s - self._wait_t0 > c.wait_s:
            return GateDecision(
                Verdict.GIVE_UP, f"the pilot did not engage within {c.wait_s:.0f} s"
            )
        return GateDecision(Verdict.WAIT, self.describe(inp))

    def _abort(self, why: str) -> GateDecision:
        self._aborted = True
        return GateDecision(Verdict.ABORT, f"pilot abort: {why}")


__all__ = [
    "GCS_ABORT",
    "GCS_ENGAGE",
    "GateDecision",
    "PilotGate",
    "PilotInput",
    "Switch",
    "Verdict",
]
