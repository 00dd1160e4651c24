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
  pick is reliable; any other mass is not picked;
* PX4 SITL (``SIM_BAT_DRAIN``: the battery simulator of the SITL build) on an external
  physics airframe with a sprayer pump output (an output function 301..306, "Peripheral
  via Actuator Set", what the firmware tier gives the pump): the 30 kg sprayer plant
  flown through the real firmware (``vehicle-mock --firmware``), ``firmware/px4-offboard``;
* ArduCopter SITL (``SIM_SPEEDUP`` exists only in SITL) with a sprayer
  (``SPRAY_ENABLE`` 1 and a ``SERVOn_FUNCTION`` 22, SprayerPump): the same plant over
  ArduPilot's JSON physics, ``firmware/ardupilot-offboard``; a quad (``FRAME_CLASS`` 1)
  without one: SITL's own quadrotor (``--model quad``, ``sim_vehicle.py -v ArduCopter``),
  ``sim-ardupilot-quad``. Another plant without a sprayer output over JSON would look
  the same as SITL's quad: name its profile;
* anything else (a real vehicle, another frame, unreadable parameters): no pick; the
  user must name a profile.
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
PX4_SITL_PARAM = "SIM_BAT_DRAIN"  # the SITL build's battery simulator
PX4_OUTPUTS = tuple(f"PWM_MAIN_FUNC{i}" for i in range(1, 9))
PX4_PUMP_FUNCTIONS = range(301, 307)  # Peripheral via Actuator Set 1..6
ARDUPILOT_SERVOS = tuple(f"SERVO{i}_FUNCTION" for i in range(1, 17))
ARDUPILOT_SPRAYER_PUMP = 22  # SERVOn_FUNCTION SprayerPump
QUAD_FRAME_CLASS = 1
# the firmware tier's 30 kg sprayer plant flown through real firmware
FIRMWARE_SPRAYER_PROFILES = {
    "px4": "firmware/px4-offboard",
    "ardupilot": "firmware/ardupilot-offboard",
}

# parameters read for identification, per stack (also kept in the flight record); more
# follow from what these say (:func:`follow_up_params`)
IDENTITY_PARAMS = {
    "px4": ("SYS_AUTOSTART",),
    "ardupilot": ("FRAME_CLASS", "FRAME_TYPE", "SIM_SPEEDUP", "SPRAY_ENABLE"),
}


def follow_up_params(stack: str, params: dict[str, float]) -> tuple[str, ...]:
    """The parameters worth reading after :data:`IDENTITY_PARAMS` answered ``params``."""
    if stack == "px4":
        autostart = params.get("SYS_AUTOSTART")
        if autostart is None:
            return ()
        if int(autostart) == PX4_SIH_QUAD_AUTOSTART:
            return ("SIH_MASS",)
        return (PX4_SITL_PARAM, *PX4_OUTPUTS)
    if stack == "ardupilot" and params.get("SPRAY_ENABLE") == 1:
        return ARDUPILOT_SERVOS
    return ()


def sprayer_output(stack: str, params: dict[str, float]) -> str | None:
    """``PWM_MAIN_FUNC5 = 301``: the output that drives a sprayer pump (None: none)."""
    if stack == "px4":
        for name in PX4_OUTPUTS:
            if int(params.get(name, 0)) in PX4_PUMP_FUNCTIONS:
                return f"{name} = {int(params[name])}"
    if stack == "ardupilot" and params.get("SPRAY_ENABLE") == 1:
        for name in ARDUPILOT_SERVOS:
            if int(params.get(name, 0)) == ARDUPILOT_SPRAYER_PUMP:
                return f"{name} = {ARDUPILOT_SPRAYER_PUMP}"
    return None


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

    @property
    def is_sitl(self) -> bool:
        params = self.params
        if self.stack == "ardupilot":
            return "SIM_SPEEDUP" in params
        sih = int(params.get("SYS_AUTOSTART", -1)) == PX4_SIH_QUAD_AUTOSTART
        return PX4_SITL_PARAM in params or (sih and "SIH_MASS" in params)

    def describe(self) -> str:
        """``PX4 1.16.0 (vehicle mock), system 1``; what the vehicle says it is."""
        stack = {"px4": "PX4", "ardupilot": "ArduPilot"}.get(self.stack, self.stack)
        params = self.params
        details = []
        if self.is_mock:
            details.append("vehicle mock")
        elif self.is_sitl:
            details.append("SITL")
            autostart = params.get("SYS_AUTOSTART")
            if self.stack == "px4" and autostart is not None:
                if int(autostart) == PX4_SIH_QUAD_AUTOSTART:
                    mass = params.get("SIH_MASS")
                    shown = "?" if mass is None else f"{mass:g}"
                    details.append(f"SIH quadrotor, SIH_MASS {shown} kg")
                else:
                    details.append(f"external physics, SYS_AUTOSTART {int(autostart)}")
            if self.stack == "ardupilot" and "FRAME_CLASS" in params:
                details.append(f"FRAME_CLASS {int(params['FRAME_CLASS'])}")
            pump = sprayer_output(self.stack, params)
            if pump is not None:
                details.append(f"sprayer pump {pump}")
            elif self.stack == "ardupilot" or "SIH_MASS" not in params:
                details.append("no sprayer output")
        else:
            details.append("vehicle")
        return f"{stack} {self.version} ({', '.join(details)}), system {self.system_id}"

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
    pump = sprayer_output(identity.stack, params)
    if identity.stack == "px4":
        autostart = params.get("SYS_AUTOSTART")
        if autostart is None:
            raise NoProfileMatch(
                "PX4 airframe SYS_AUTOSTART unreadable; name a profile with --profile"
            )
        if int(autostart) != PX4_SIH_QUAD_AUTOSTART:
            if not identity.is_sitl:
                raise NoProfileMatch(
                    f"PX4 airframe SYS_AUTOSTART={int(autostart)} without {PX4_SITL_PARAM} is "
                    "not SITL; name a profile with --profile"
                )
            if pump is None:
                raise NoProfileMatch(
                    f"PX4 SITL airframe SYS_AUTOSTART={int(autostart)} flies an external "
                    "physics with no sprayer pump output (PWM_MAIN_FUNCn 301..306): it is not "
                    "the sprayer plant; name a profile with --profile"
                )
            return FIRMWARE_SPRAYER_PROFILES["px4"]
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
        frame = params.get("FRAME_CLASS")
        if frame is None or int(frame) != QUAD_FRAME_CLASS:
            raise NoProfileMatch(
                f"ArduCopter SITL with FRAME_CLASS {_int_or_unknown(frame)}, not a quad "
                f"({QUAD_FRAME_CLASS}): no shipped profile; name one with --profile"
            )
        if pump is not None:
            return FIRMWARE_SPRAYER_PROFILES["ardupilot"]
        return "sim-ardupilot-quad"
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

        async def read(name: str) -> None:
            answer: asyncio.Future[Any] = loop.create_future()
            params[name] = answer
            request = mav.MAVLink_param_request_read_message(
                system, component, encode_param_id(name), -1
            )
            msg = await _ask(endpoint, request, answer, reply_timeout_s, attempts)
            if msg is not None:
                values[name] = decode_param_value(
                    float(msg.param_value), int(msg.param_type), encoding
                )

        if not mock:
            for name in IDENTITY_PARAMS[stack]:
                await read(name)
            for name in follow_up_params(stack, values):
                await read(name)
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
