"""Which autopilot is on the link, and which simulation profile fits the vehicle.

``offboard --connect URL`` without ``--profile`` asks the vehicle who it is
(HEARTBEAT, AUTOPILOT_VERSION, a few parameters) and picks one of the shipped
*simulation* profiles. Field profiles are never picked: a real vehicle is
flown only with a profile someone chose for it.

The rule (:func:`pick_simulation_profile`, pure):

* the vehicle mock says so in AUTOPILOT_VERSION (``uid`` starts with the bytes
  ``MOCK``): it simulates the 30 kg sprayer, so ``sim-px4`` / ``sim-ardupilot``;
* PX4 running its own SIH physics as the quadrotor airframe
  (``SYS_AUTOSTART`` 10040 ``sihsim_quadx``) with the SIH default mass
  (``SIH_MASS`` 1 kg, read back): the 1 kg SIH quadrotor, ``sim-px4-sih``. The
  physics is inside the firmware and its parameters say what it flies, so the
  pick is reliable; any other airframe or mass is not picked;
* ArduCopter SITL (``SIM_SPEEDUP`` exists only in SITL): no pick. Its parameters
  do not say which physics runs (``--model quad`` or an external JSON plant such
  as the 30 kg sprayer of the firmware tier), so ``sim-ardupilot-quad`` is an
  explicit choice and the refusal names it;
* anything else: no pick; the user must name a profile.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from offboard.autopilot.telemetry import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from offboard.mavlink.params import ParamEncoding, decode_param_value, encode_param_id

MOCK_UID_TAG = 0x4D4F434B  # b"MOCK" in the upper 32 bits of AUTOPILOT_VERSION.uid
PX4_SIH_QUAD_AUTOSTART = 10040  # airframe 10040_sihsim_quadx
SIH_QUAD_MASS_KG = 1.0  # SIH_MASS default: the vehicle configs/sim-px4-sih is sized for
SIH_MASS_TOLERANCE_KG = 0.05

# parameters read for identification, per stack (also kept in the flight record)
IDENTITY_PARAMS = {
    "px4": ("SYS_AUTOSTART", "SIH_MASS"),
    "ardupilot": ("FRAME_CLASS", "FRAME_TYPE", "SIM_SPEEDUP"),
}


class NoProfileMatch(RuntimeError):
    """The vehicle is not one a shipped simulation profile is made for."""


@dataclass(frozen=True)
class AutopilotIdentity:
    stack: str  # "px4" | "ardupilot"
    system_id: int
    vehicle_type: int  # HEARTBEAT.type (MAV_TYPE)
    version: str  # "1.16.0", "4.7.0-dev"; "?" without AUTOPILOT_VERSION
    uid: int | None
    params: dict[str, float] = field(default_factory=dict)

    @property
    def is_mock(self) -> bool:
        return self.uid is not None and (self.uid >> 32) == MOCK_UID_TAG

    def describe(self) -> str:
        """``PX4 1.16.0 (vehicle mock), system 1``; what the vehicle says it is."""
        stack = {"px4": "PX4", "ardupilot": "ArduPilot"}.get(self.stack, self.stack)
        if self.is_mock:
            kind = "vehicle mock"
        elif "SIM_SPEEDUP" in self.params or "SIH_MASS" in self.params:
            kind = "SITL"
        else:
            kind = "vehicle"
        extra = ""
        if "SIH_MASS" in self.params:
            extra = f", SIH_MASS {self.params['SIH_MASS']:g} kg"
        return f"{stack} {self.version} ({kind}{extra}), system {self.system_id}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "stack": self.stack,
            "system_id": self.system_id,
            "vehicle_type": self.vehicle_type,
            "version": self.version,
            "uid": None if self.uid is None else f"{self.uid:#018x}",
            "mock": self.is_mock,
            "params": dict(self.params),
        }


def stack_of(autopilot: int) -> str | None:
    return {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(autopilot)


def version_text(flight_sw_version: int) -> str:
    """PX4 / ArduPilot pack ``major.minor.patch`` and a release type into 4 bytes."""
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    kind = flight_sw_version & 0xFF
    release = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}.get(kind, f"-{kind}")
    return f"{major}.{minor}.{patch}{release}"


def pick_simulation_profile(identity: AutopilotIdentity) -> str:
    """The shipped simulation profile for this vehicle (``NoProfileMatch`` if none)."""
    params = identity.params
    if identity.is_mock:
        return f"sim-{identity.stack}"
    if identity.stack == "px4":
        autostart = params.get("SYS_AUTOSTART")
        if autostart is None or int(autostart) != PX4_SIH_QUAD_AUTOSTART:
            raise NoProfileMatch(
                f"PX4 airframe SYS_AUTOSTART={_int_or_unknown(autostart)} is not the SIH "
                f"quadrotor ({PX4_SIH_QUAD_AUTOSTART}); name a profile with --profile"
            )
        mass = params.get("SIH_MASS")
        if mass is None or abs(mass - SIH_QUAD_MASS_KG) > SIH_MASS_TOLERANCE_KG:
            shown = "unreadable" if mass is None else f"{mass:g} kg"
            raise NoProfileMatch(
                f"PX4 SIH quadrotor with SIH_MASS {shown}, not the {SIH_QUAD_MASS_KG:g} kg "
                "configs/sim-px4-sih is sized for; name a profile with --profile"
            )
        return "sim-px4-sih"
    if identity.stack == "ardupilot":
        if "SIM_SPEEDUP" not in params:
            raise NoProfileMatch(
                "ArduPilot without SIM_* parameters is not SITL; name a profile with --profile"
            )
        raise NoProfileMatch(
            "ArduCopter SITL does not say which physics it flies: name it, e.g. "
            "--profile configs/sim-ardupilot-quad (--model quad)"
        )
    raise NoProfileMatch(f"autopilot stack {identity.stack!r} has no simulation profile")


def sizing_text(dry_mass_kg: float, tank: Any) -> str:
    """The vehicle the profile flies: dry mass, tank and what the mass does without it."""
    liquid = "no tank" if tank.source == "none" else f"{tank.capacity_l:g} L tank ({tank.source})"
    return f"{dry_mass_kg:g} kg dry, {liquid}, mass {tank.mass_without_reading} without reading"


def _int_or_unknown(value: float | None) -> str:
    return "?" if value is None else str(int(value))


async def identify_vehicle(
    url: str, timeout_s: float, status: Callable[[str], None] | None = None
) -> AutopilotIdentity:
    """Open ``url`` as a companion would, identify the autopilot, close the link.

    While no autopilot is heard, ``status`` gets ``waiting N s / T s for: heartbeat``
    a few times a second (the caller shows it); ``TimeoutError`` after ``timeout_s``."""
    from offboard.mavlink import MavlinkEndpoint

    endpoint = await MavlinkEndpoint.open(
        url, source_system=1, source_component=191, connect_timeout_s=timeout_s
    )
    try:
        asking = asyncio.ensure_future(identify_autopilot(endpoint, timeout_s=timeout_s))
        started = time.monotonic()
        while not asking.done():
            if status is not None:
                waited = time.monotonic() - started
                status(f"waiting {waited:.0f} s / {timeout_s:.0f} s for: heartbeat (none on {url})")
            await asyncio.wait({asking}, timeout=0.25)
        return asking.result()
    finally:
        await endpoint.close()


async def identify_autopilot(
    endpoint: Any,
    *,
    timeout_s: float,
    heard: tuple[int, int, int, int] | None = None,
    reply_timeout_s: float = 1.0,
    attempts: int = 3,
) -> AutopilotIdentity:
    """Wait for an autopilot HEARTBEAT on ``endpoint``, then ask for its version and
    the identifying parameters. ``TimeoutError`` if no autopilot is heard.

    ``heard``: ``(system, component, MAV_AUTOPILOT, MAV_TYPE)`` of a heartbeat the
    caller already has (no waiting for the next one)."""
    loop = asyncio.get_running_loop()
    heartbeat: asyncio.Future[Any] = loop.create_future()
    version: asyncio.Future[Any] = loop.create_future()
    params: dict[str, asyncio.Future[Any]] = {}
    source: list[tuple[int, int]] = []

    def on_message(msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and not heartbeat.done():
            if stack_of(int(msg.autopilot)) is not None:
                source.append((msg.get_srcSystem(), msg.get_srcComponent()))
                heartbeat.set_result(msg)
            return
        if not source or msg.get_srcSystem() != source[0][0]:
            return
        if kind == "AUTOPILOT_VERSION" and not version.done():
            version.set_result(msg)
        elif kind == "PARAM_VALUE":
            name = str(msg.param_id).rstrip("\x00")
            answer = params.get(name)
            if answer is not None and not answer.done():
                answer.set_result(msg)

    if heard is not None:
        source.append((heard[0], heard[1]))
    endpoint.add_handler(on_message)
    beat = asyncio.create_task(_beat(endpoint)) if heard is None else None
    try:
        if heard is None:
            hb = await asyncio.wait_for(heartbeat, timeout_s)
            autopilot, vehicle_type = int(hb.autopilot), int(hb.type)
        else:
            autopilot, vehicle_type = heard[2], heard[3]
        stack = stack_of(autopilot)
        if stack is None:
            raise NoProfileMatch(f"autopilot {autopilot} is neither PX4 nor ArduPilot")
        system, component = source[0]
        request = mav.MAVLink_command_long_message(
            system,
            component,
            mav.MAV_CMD_REQUEST_MESSAGE,
            0,
            float(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            0,
            0,
            0,
            0,
            0,
            0,
        )
        av = await _ask(endpoint, request, version, reply_timeout_s, attempts)
        encoding = ParamEncoding.BYTEWISE if stack == "px4" else ParamEncoding.C_CAST
        values: dict[str, float] = {}
        mock = av is not None and (int(av.uid) >> 32) == MOCK_UID_TAG
        for name in () if mock else IDENTITY_PARAMS[stack]:
            answer: asyncio.Future[Any] = loop.create_future()
            params[name] = answer
            read = mav.MAVLink_param_request_read_message(
                system, component, encode_param_id(name), -1
            )
            msg = await _ask(endpoint, read, answer, reply_timeout_s, attempts)
            if msg is not None:
                values[name] = decode_param_value(
                    float(msg.param_value), int(msg.param_type), encoding
                )
        return AutopilotIdentity(
            stack=stack,
            system_id=system,
            vehicle_type=vehicle_type,
            version="?" if av is None else version_text(int(av.flight_sw_version)),
            uid=None if av is None else int(av.uid),
            params=values,
        )
    finally:
        if beat is not None:
            beat.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await beat
        endpoint.remove_handler(on_message)


async def _ask(
    endpoint: Any, request: Any, answer: asyncio.Future[Any], timeout_s: float, attempts: int
) -> Any:
    for _ in range(attempts):
        endpoint.send(request)
        try:
            return await asyncio.wait_for(asyncio.shield(answer), timeout_s)
        except TimeoutError:
            continue
    return None


async def _beat(endpoint: Any) -> None:
    """Our companion heartbeat: some links only start sending once they hear one."""
    while True:
        endpoint.send(
            mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
            )
        )
        await asyncio.sleep(1.0)
