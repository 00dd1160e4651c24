"""ArduPilot's own reaction when this process dies: its GCS failsafe, keyed to us.

In GUIDED_NOGPS ArduCopter has no failsafe of its own for a companion that
stops: after ``GUID_TIMEOUT`` it levels and holds altitude, nothing holds the
position, and it coasts on (measured on ArduCopter 4.7-dev SITL: 18-28 m from
where the companion died, still creeping 30 s later, mode unchanged). What it
does have is the ground-station failsafe: ``FS_GCS_ENABLE`` fires when no
HEARTBEAT from system ``MAV_GCS_SYSID`` (``SYSID_MYGCS`` before 4.7) has come
for ``FS_GCS_TIMEOUT`` seconds. Keyed to *our* HEARTBEAT, it is a
companion-loss failsafe decided by the autopilot itself:

* ``MAV_GCS_SYSID`` = our system id (``connection.source_system``);
* ``FS_GCS_ENABLE`` = 7 (Brake, or Land without a position estimate) for
  ``hold``, 5 Land, 1 RTL;
* ``FS_GCS_TIMEOUT`` = ``autopilot.companion_loss_timeout_s`` (1 s: Brake
  0.9 - 1.4 s after the last HEARTBEAT; ArduCopter checks it at about 3 Hz),
  and we send HEARTBEAT five times per timeout;
* ``FS_OPTIONS`` bits 3 and 4 set (``24``): a Land we handed back to goes on
  landing, and a pilot-flown mode (Loiter after our hand-back) is left alone,
  when this process then exits.

What it costs: a real ground station's heartbeat no longer keys the GCS
failsafe (nor are its RC overrides / MANUAL_CONTROL accepted, both follow
``MAV_GCS_SYSID``); any other component of our system that sends HEARTBEAT
to the autopilot keeps the failsafe quiet; once we have been heard, the
vehicle will not arm again without us (``PreArm: GCS failsafe on``); an RTL
we hand back to becomes Brake once we exit (no ``FS_OPTIONS`` bit continues
an RTL).

The evaluation is pure (:func:`companion_failsafe_verdicts`); the parameter
exchange is :func:`check_companion_failsafe`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from offboard.autopilot.checks import PrepareReport
    from offboard.autopilot.link import VehicleLink

CompanionLossAction = Literal["hold", "land", "return"]

# FS_GCS_ENABLE per action: 7 Brake (Land without a position), 5 Land, 1 RTL
FS_GCS_ENABLE_FOR = {"hold": 7, "land": 5, "return": 1}
FS_GCS_ENABLE_NAMES = {
    0: "disabled",
    1: "RTL",
    2: "RTL or continue the mission",
    3: "SmartRTL or RTL",
    4: "SmartRTL or Land",
    5: "Land",
    6: "Auto DO_LAND_START or RTL",
    7: "Brake or Land",
}
FS_OPTION_CONTINUE_LANDING = 8  # bit 3: any failsafe lets a landing go on
FS_OPTION_CONTINUE_PILOT_CONTROL = 16  # bit 4: the GCS failsafe leaves pilot-flown modes alone
FS_OPTIONS_WANTED = FS_OPTION_CONTINUE_LANDING | FS_OPTION_CONTINUE_PILOT_CONTROL
GROUND_STATION_DEFAULT_SYSID = 255
# our HEARTBEAT comes this many times per FS_GCS_TIMEOUT; fewer than MIN would let a
# single late HEARTBEAT fire the failsafe in flight
HEARTBEATS_PER_TIMEOUT = 5
MIN_HEARTBEATS_PER_TIMEOUT = 3
# the GCS system id parameter: ArduPilot 4.7 renamed SYSID_MYGCS
GCS_SYSID_PARAMS = ("MAV_GCS_SYSID", "SYSID_MYGCS")
INTEGER_PARAMS = frozenset({*GCS_SYSID_PARAMS, "FS_GCS_ENABLE", "FS_OPTIONS"})


@dataclass(frozen=True)
class CompanionLossPolicy:
    """What the profile asks of the autopilot when this process stops."""

    system_id: int  # the system id of our HEARTBEAT
    action: CompanionLossAction = "hold"
    timeout_s: float = 1.0
    may_set: bool = False  # set the parameters (simulators) instead of refusing

    @property
    def heartbeat_period_s(self) -> float:
        return min(1.0, self.timeout_s / HEARTBEATS_PER_TIMEOUT)


@dataclass(frozen=True)
class ParamVerdict:
    name: str
    value: float | None  # None: not readable
    wanted: float
    ok: bool
    why: str

    def describe(self) -> str:
        shown = "not readable" if self.value is None else _number(self.value)
        if self.ok:
            return f"{shown} ({self.why})"
        return f"{shown}, want {_number(self.wanted)}: {self.why}"


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def companion_failsafe_verdicts(
    values: Mapping[str, float | None], policy: CompanionLossPolicy, sysid_param: str
) -> list[ParamVerdict]:
    """Judge the autopilot's parameters against ``policy`` (pure)."""
    verdicts = []
    sysid = values.get(sysid_param)
    ours = policy.system_id
    if ours == GROUND_STATION_DEFAULT_SYSID:
        verdicts.append(
            ParamVerdict(
                sysid_param,
                sysid,
                ours,
                False,
                f"offboard sends HEARTBEAT as system {ours}, the ground-station default: "
                "a ground station's HEARTBEAT would hide offboard's loss; give "
                "connection.source_system another id",
            )
        )
    else:
        verdicts.append(
            ParamVerdict(
                sysid_param,
                sysid,
                ours,
                sysid is not None and int(sysid) == ours,
                f"the GCS failsafe counts HEARTBEATs of this system only; offboard's is {ours}",
            )
        )
    enable = values.get("FS_GCS_ENABLE")
    want_enable = FS_GCS_ENABLE_FOR[policy.action]
    enable_name = "?" if enable is None else FS_GCS_ENABLE_NAMES.get(int(enable), "unknown")
    verdicts.append(
        ParamVerdict(
            "FS_GCS_ENABLE",
            enable,
            want_enable,
            enable is not None and int(enable) == want_enable,
            f"{enable_name}; the profile's companion_loss_action = {policy.action!r} is "
            f"{want_enable} ({FS_GCS_ENABLE_NAMES[want_enable]}); with 0 the vehicle levels "
            "after GUID_TIMEOUT and drifts",
        )
    )
    timeout = values.get("FS_GCS_TIMEOUT")
    shortest = MIN_HEARTBEATS_PER_TIMEOUT * policy.heartbeat_period_s
    fits = timeout is not None and shortest - 1e-6 <= timeout <= policy.timeout_s + 1e-6
    if timeout is not None and timeout < shortest:
        period = policy.heartbeat_period_s
        why = f"below {shortest:g} s our HEARTBEAT every {period:g} s could trip it"
    else:
        why = (
            f"the vehicle flies on our last setpoint this long; the profile allows "
            f"{policy.timeout_s:g} s (companion_loss_timeout_s)"
        )
    verdicts.append(ParamVerdict("FS_GCS_TIMEOUT", timeout, policy.timeout_s, fits, why))
    options = values.get("FS_OPTIONS")
    have = 0 if options is None else int(options)
    verdicts.append(
        ParamVerdict(
            "FS_OPTIONS",
            options,
            have | FS_OPTIONS_WANTED,
            options is not None and have & FS_OPTIONS_WANTED == FS_OPTIONS_WANTED,
            "bits 3 and 4 (24): a Land or Loiter we hand back to goes on when offboard exits",
        )
    )
    return verdicts


async def check_companion_failsafe(
    link: VehicleLink, policy: CompanionLossPolicy, report: PrepareReport
) -> None:
    """Read (and, if the policy allows, set) the parameters; one check per parameter."""
    # fast HEARTBEATs first: the failsafe may be keyed to us as soon as MAV_GCS_SYSID is
    link.heartbeat_period_s = policy.heartbeat_period_s
    values: dict[str, float | None] = {}
    sysid_param = GCS_SYSID_PARAMS[0]
    for name in GCS_SYSID_PARAMS:
        values[name] = await link.read_param(name, retries=2)
        if values[name] is not None:
            sysid_param = name
            break
    for name in ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS"):
        values[name] = await link.read_param(name)
    # the timeout before the switch, so the failsafe never starts with a long one
    order = {"FS_GCS_TIMEOUT": 0, "FS_OPTIONS": 1, sysid_param: 2, "FS_GCS_ENABLE": 3}
    verdicts = companion_failsafe_verdicts(values, policy, sysid_param)
    for verdict in sorted(verdicts, key=lambda v: order.get(v.name, 9)):
        if verdict.ok or not policy.may_set or verdict.value is None:
            detail = verdict.describe()
            if not verdict.ok and not policy.may_set:
                detail += " (or allow autopilot.set_companion_failsafe)"
            report.add(verdict.name, verdict.ok, detail)
            continue
        if verdict.name == sysid_param and policy.system_id == GROUND_STATION_DEFAULT_SYSID:
            report.add(verdict.name, False, verdict.describe())
            continue
        new = await link.set_param(
            verdict.name, verdict.wanted, integer=verdict.name in INTEGER_PARAMS
        )
        ok = new is not None and math.isclose(new, verdict.wanted, abs_tol=1e-3)
        report.add(
            verdict.name,
            ok,
            f"{_number(verdict.value)} -> {'no answer' if new is None else _number(new)}: "
            f"set (autopilot.set_companion_failsafe); {verdict.why}",
        )
