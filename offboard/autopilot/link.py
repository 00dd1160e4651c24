"""The companion's side of one MAVLink link to one autopilot.

Thin asyncio glue over :class:`offboard.mavlink.MavlinkEndpoint`: our own
HEARTBEAT (``MAV_TYPE_ONBOARD_CONTROLLER``) at 1 Hz, telemetry decoded into a
:class:`~offboard.autopilot.telemetry.TelemetryDecoder` as it arrives (a
synchronous handler, no queue in between), commands with COMMAND_ACK and
retries, and parameter read / write.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.autopilot.telemetry import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    HeartbeatInfo,
    TelemetryDecoder,
)
from offboard.mavlink import MavlinkEndpoint, mavlink_dialect
from offboard.mavlink.params import (
    ParamEncoding,
    decode_param_id,
    decode_param_value,
    encode_param_id,
    encode_param_value,
)

logger = logging.getLogger(__name__)

mav = mavlink_dialect
# common.xml's MAV_RESULT_CANCELLED, which the pymavlink 2.4 dialects do not carry yet
MAV_RESULT_CANCELLED = getattr(mav, "MAV_RESULT_CANCELLED", 6)


class CommandResult(enum.Enum):
    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    IN_PROGRESS = "in_progress"
    CANCELLED = "cancelled"
    TIMEOUT = "timeout"

    @property
    def ok(self) -> bool:
        return self in (CommandResult.ACCEPTED, CommandResult.IN_PROGRESS)


_RESULTS = {
    mav.MAV_RESULT_ACCEPTED: CommandResult.ACCEPTED,
    mav.MAV_RESULT_TEMPORARILY_REJECTED: CommandResult.TEMPORARILY_REJECTED,
    mav.MAV_RESULT_DENIED: CommandResult.DENIED,
    mav.MAV_RESULT_UNSUPPORTED: CommandResult.UNSUPPORTED,
    mav.MAV_RESULT_FAILED: CommandResult.FAILED,
    mav.MAV_RESULT_IN_PROGRESS: CommandResult.IN_PROGRESS,
    MAV_RESULT_CANCELLED: CommandResult.CANCELLED,
}


@dataclass
class StatusText:
    severity: int
    text: str
    received_s: float


class VehicleLink:
    """Telemetry, commands and parameters of the autopilot on ``endpoint``."""

    def __init__(
        self,
        endpoint: MavlinkEndpoint,
        decoder: TelemetryDecoder,
        *,
        target_system: int | None = None,
        command_timeout_s: float = 1.0,
        command_retries: int = 3,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.endpoint = endpoint
        self.decoder = decoder
        self.target_system = target_system
        self.target_component = 1
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        self.clock = clock
        self.status_texts: list[StatusText] = []
        self.autopilot_heartbeat = asyncio.Event()
        self._listeners: list[Callable[[str, Any], None]] = []
        self._acks: dict[int, asyncio.Future[CommandResult]] = {}
        self._params: dict[str, asyncio.Future[float]] = {}
        self._heartbeat_task: asyncio.Task[None] | None = None
        # our HEARTBEAT period, on the wall clock and on the vehicle's, whichever runs
        # faster (a simulator at --speedup); the ArduPilot companion failsafe shortens it
        self.heartbeat_period_s = 1.0
        endpoint.add_handler(self._on_message)

    # --- receive ----------------------------------------------------------------------

    def add_listener(self, listener: Callable[[str, Any], None]) -> None:
        """``listener(part, msg)`` after each decoded update ('position', 'tank', ...)."""
        self._listeners.append(listener)

    def _from_autopilot(self, msg: Any) -> bool:
        if self.target_system is None:
            return True
        return msg.get_srcSystem() == self.target_system and msg.get_srcComponent() in (
            self.target_component,
            0,
        )

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        now = self.clock()
        if kind == "HEARTBEAT":
            if int(msg.autopilot) in (MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA) and (
                self.target_system is None or msg.get_srcSystem() == self.target_system
            ):
                if self.target_system is None:
                    self.target_system = msg.get_srcSystem()
                    self.target_component = msg.get_srcComponent()
                if msg.get_srcComponent() == self.target_component:
                    self.decoder.handle(msg, now)
                    self.autopilot_heartbeat.set()
                    self._notify("heartbeat", msg)
            return
        if not self._from_autopilot(msg):
            return
        if kind == "COMMAND_ACK":
            ack = self._acks.get(int(msg.command))
            if ack is not None and not ack.done():
                result = _RESULTS.get(int(msg.result), CommandResult.FAILED)
                if result is not CommandResult.IN_PROGRESS:
                    ack.set_result(result)
            return
        if kind == "PARAM_VALUE":
            name = decode_param_id(msg.param_id)
            answer = self._params.get(name)
            if answer is not None and not answer.done():
                answer.set_result(self._param_value(msg))
            return
        if kind == "STATUSTEXT":
            text = StatusText(int(msg.severity), str(msg.text).rstrip("\x00"), now)
            self.status_texts.append(text)
            logger.info("autopilot: %s", text.text)
            self._notify("statustext", msg)
            return
        part = self.decoder.handle(msg, now)
        if part is not None:
            self._notify(part, msg)

    def _notify(self, part: str, msg: Any) -> None:
        for listener in self._listeners:
            listener(part, msg)

    @property
    def heartbeat(self) -> HeartbeatInfo | None:
        return self.decoder.heartbeat

    @property
    def autopilot(self) -> int | None:
        hb = self.decoder.heartbeat
        return None if hb is None else hb.autopilot

    # --- send -------------------------------------------------------------------------

    def send(self, msg: Any) -> bool:
        return self.endpoint.send(msg)

    def start_heartbeat(self) -> None:
        if self._heartbeat_task is None:
            self._heartbeat_task = asyncio.create_task(self._heartbeat_loop())

    async def _heartbeat_loop(self) -> None:
        while True:
            sent_wall_s = time.monotonic()
            sent_vehicle_s = self.decoder.latest_vehicle_time_s
            self.send(
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    mav.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mav.MAV_STATE_ACTIVE,
                    3,
                )
            )
            while True:
                period_s = self.heartbeat_period_s
                await asyncio.sleep(min(period_s / 4.0, 0.05))
                vehicle_s = self.decoder.latest_vehicle_time_s - sent_vehicle_s
                if time.monotonic() - sent_wall_s >= period_s or vehicle_s >= period_s:
                    break

    async def stop(self) -> None:
        if self._heartbeat_task is not None:
            self._heartbeat_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._heartbeat_task
            self._heartbeat_task = None
        self.endpoint.remove_handler(self._on_message)

    async def command(
        self, command: int, *params: float, retries: int | None = None
    ) -> CommandResult:
        """COMMAND_LONG with retries (confirmation counts up) until a final ACK."""
        loop = asyncio.get_running_loop()
        attempts = self.command_retries if retries is None else retries
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        for confirmation in range(attempts):
            future: asyncio.Future[CommandResult] = loop.create_future()
            self._acks[command] = future
            self.send(
                mav.MAVLink_command_long_message(
                    self.target_system or 1,
                    self.target_component,
                    command,
                    confirmation,
                    *values,
                )
            )
            try:
                async with asyncio.timeout(self.command_timeout_s):
                    return await future
            except TimeoutError:
                continue
            finally:
                if self._acks.get(command) is future:
                    del self._acks[command]
        return CommandResult.TIMEOUT

    async def read_param(self, name: str, retries: int | None = None) -> float | None:
        request = mav.MAVLink_param_request_read_message(
            self.target_system or 1, self.target_component, encode_param_id(name), -1
        )
        return await self._param_exchange(name, request, retries)

    async def set_param(self, name: str, value: float, integer: bool = True) -> float | None:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value it reports."""
        param_type = mav.MAV_PARAM_TYPE_INT32 if integer else mav.MAV_PARAM_TYPE_REAL32
        wire_value = encode_param_value(value, param_type, self.param_encoding)
        request = mav.MAVLink_param_set_message(
            self.target_system or 1,
            self.target_component,
            encode_param_id(name),
            wire_value,
            param_type,
        )
        return await self._param_exchange(name, request, None)

    async def _param_exchange(self, name: str, request: Any, retries: int | None) -> float | None:
        """Send ``request`` until the PARAM_VALUE for ``name`` answers it (None: no answer)."""
        loop = asyncio.get_running_loop()
        for _ in range(self.command_retries if retries is None else retries):
            future: asyncio.Future[float] = loop.create_future()
            self._params[name] = future
            self.send(request)
            try:
                async with asyncio.timeout(self.command_timeout_s):
                    return await future
            except TimeoutError:
                continue
            finally:
                if self._params.get(name) is future:
                    del self._params[name]
        return None

    @property
    def param_encoding(self) -> ParamEncoding:
        """How this autopilot carries integer parameters in the float field."""
        if self.autopilot == MAV_AUTOPILOT_PX4:
            return ParamEncoding.BYTEWISE
        return ParamEncoding.C_CAST

    def _param_value(self, msg: Any) -> float:
        return decode_param_value(float(msg.param_value), int(msg.param_type), self.param_encoding)

    async def set_message_interval(self, message_id: int, rate_hz: float) -> CommandResult:
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1
        return await self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us)
