"""The companion's side of one MAVLink link to one autopilot.

Thin asyncio glue over :class:`offboard.mavlink.MavlinkEndpoint`: our own
HEARTBEAT (``MAV_TYPE_ONBOARD_CONTROLLER``) at 1 Hz, telemetry decoded into a
:class:`~offboard.autopilot.telemetry.TelemetryDecoder` as it arrives (a
synchronous handler, no queue in between), commands with COMMAND_ACK and
retries, and parameter read / write.

The link belongs to the vehicle: the first autopilot heartbeat pins its
address on the endpoint, so setpoints and commands go only there and frames
from any other address are counted and ignored. The autopilot's heartbeat from
a *new* address moves the link only when :attr:`VehicleLink.peer_change_allowed`
(the flight clears it once armed) and the old address has gone silent for
``peer_change_silence_s``; otherwise it is refused and reported once per address.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import enum
import logging
import math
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


class LinkQuality:
    """Loss and latency of the link, from counters and round trips (pure; times in seconds).

    Loss: frames missing from the vehicle's sequence numbers over the last
    ``window_s``. Latency: the TIMESYNC round trip; a request left unanswered
    counts as a round trip at least as long as it has been waiting, so a link
    that stops answering reads as ever slower rather than as "no news".
    """

    def __init__(self, window_s: float = 2.0, min_frames: int = 20) -> None:
        self.window_s = window_s
        self.min_frames = min_frames
        self._samples: collections.deque[tuple[float, int, int]] = collections.deque()
        self.last_round_trip_s = math.nan
        self.replies = 0
        self._pending: dict[int, float] = {}  # request stamp -> sent at

    def count(self, now: float, received: int, lost: int) -> None:
        """Cumulative frame counters of the vehicle's address at ``now``."""
        self._samples.append((now, received, lost))
        while len(self._samples) > 2 and now - self._samples[1][0] >= self.window_s:
            self._samples.popleft()

    @property
    def loss_fraction(self) -> float:
        """Lost / expected frames over the window (NaN: too few frames to say)."""
        if len(self._samples) < 2:
            return math.nan
        _, received0, lost0 = self._samples[0]
        _, received1, lost1 = self._samples[-1]
        lost, got = lost1 - lost0, received1 - received0
        if lost + got < self.min_frames:
            return math.nan
        return lost / (lost + got)

    def request_sent(self, stamp: int, now: float) -> None:
        self._pending[stamp] = now
        if len(self._pending) > 16:  # the oldest unanswered ones stay the measure
            self._pending.pop(next(iter(self._pending)))

    def reply(self, stamp: int, now: float) -> bool:
        sent = self._pending.pop(stamp, None)
        if sent is None:
            return False
        for older in [k for k, t in self._pending.items() if t < sent]:
            del self._pending[older]  # answered out of order: lost on the way
        self.last_round_trip_s = now - sent
        self.replies += 1
        return True

    def round_trip_s(self, now: float) -> float:
        """The latest round trip, or how long the oldest request has waited if longer."""
        if self.replies == 0:
            return math.nan  # the autopilot may not speak TIMESYNC: no verdict
        waiting = max((now - t for t in self._pending.values()), default=0.0)
        return max(self.last_round_trip_s, waiting)


class LinkMonitor:
    """Decides when the link is too poor to fly on: beyond a limit for ``persist_s``."""

    def __init__(self, max_loss: float, max_round_trip_s: float, persist_s: float) -> None:
        self.max_loss = max_loss
        self.max_round_trip_s = max_round_trip_s
        self.persist_s = persist_s
        self._bad_since: float | None = None
        self.loss = math.nan
        self.round_trip_s = math.nan
        self.new_problem: str | None = None
        self._warned: str | None = None

    def check(self, now: float, loss: float, round_trip_s: float) -> str | None:
        """The reason the link is degraded (sustained), else None."""
        problems = []
        if loss > self.max_loss:
            problems.append(f"loss {loss * 100:.0f} % > {self.max_loss * 100:.0f} %")
        if round_trip_s > self.max_round_trip_s:
            problems.append(
                f"round trip {round_trip_s * 1e3:.0f} ms > {self.max_round_trip_s * 1e3:.0f} ms"
            )
        if not problems:
            self._bad_since = None
            return None
        if self._bad_since is None:
            self._bad_since = now
        if now - self._bad_since >= self.persist_s:
            return "link degraded: " + ", ".join(problems)
        return None

    def sample(self, link: VehicleLink, now: float) -> str | None:
        """Sample ``link``'s loss and round trip (kept in ``loss`` / ``round_trip_s``)
        and judge them; a new problem is also left in ``new_problem`` (once)."""
        link.sample_quality()
        self.loss = link.quality.loss_fraction
        self.round_trip_s = link.quality.round_trip_s(link.clock())
        problem = self.check(now, self.loss, self.round_trip_s)
        self.new_problem = problem if problem is not None and self._warned is None else None
        self._warned = problem
        return problem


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
        peer_change_silence_s: float = 3.0,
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
        # every parameter the flight asked for (read or set), as the vehicle answered
        self.params_answered: dict[str, float] = {}
        self._heartbeat_task: asyncio.Task[None] | None = None
        # who the vehicle is on the wire, and what else was heard
        self.peer_change_allowed = True
        self.peer_change_silence_s = peer_change_silence_s
        self.foreign_frames = 0  # valid frames from another address
        self.other_system_frames = 0  # from the vehicle's address, but not the autopilot
        self.peer_changes = 0
        self.peer_changes_refused = 0
        self._refused_peers: set[Any] = set()
        self.quality = LinkQuality()
        # our HEARTBEAT period, on the wall clock and on the vehicle's, whichever runs
        # faster (a simulator at --speedup); the ArduPilot companion failsafe shortens it
        self.heartbeat_period_s = 1.0
        # who we are on the wire: COMMAND_LONG addressed to us (the ground station's
        # engage / abort, routed by the autopilot) reaches the listeners as "command"
        mav = getattr(endpoint, "mav", None)
        self.own_system: int | None = None if mav is None else int(mav.srcSystem)
        self.own_component: int | None = None if mav is None else int(mav.srcComponent)
        endpoint.add_handler(self._on_message)
        add_foreign = getattr(endpoint, "add_foreign_handler", None)
        if add_foreign is not None:
            add_foreign(self._on_foreign)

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
                    self._pin(msg)
                    self.decoder.handle(msg, now)
                    self.autopilot_heartbeat.set()
                    self._notify("heartbeat", msg)
                    return
            self.other_system_frames += 1
            return
        if kind == "COMMAND_LONG" and self._addressed_to_us(msg):
            self._notify("command", msg)
            return
        if not self._from_autopilot(msg):
            self.other_system_frames += 1
            return
        if kind == "TIMESYNC":
            self.quality.reply(int(msg.ts1), self.clock())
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
                value = self._param_value(msg)
                self.params_answered[name] = value
                answer.set_result(value)
            return
        if kind == "STATUSTEXT":
            text = StatusText(int(msg.severity), str(msg.text).rstrip("\x00"), now)
            self.status_texts.append(text)
            logger.info("autopilot: %s", text.text)
            self.decoder.handle(msg, now)  # the vehicle-fault monitor reads them too
            self._notify("statustext", msg)
            return
        part = self.decoder.handle(msg, now)
        if part is not None:
            self._notify(part, msg)

    def _addressed_to_us(self, msg: Any) -> bool:
        return (
            self.own_system is not None
            and int(msg.target_system) == self.own_system
            and int(msg.target_component) == self.own_component
        )

    def _pin(self, msg: Any) -> None:
        address = getattr(msg, "_peer", None)
        pinned = getattr(self.endpoint, "pinned_peer", None)
        if address is None or pinned is not None or not hasattr(self.endpoint, "pin_peer"):
            return
        if self.endpoint.pin_peer(address):
            text = f"vehicle identified: system {self.target_system} at {address}"
            self._notify("link_event", text)

    def _is_autopilot_heartbeat(self, msg: Any) -> bool:
        return (
            msg.get_type() == "HEARTBEAT"
            and int(msg.autopilot) in (MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA)
            and msg.get_srcSystem() == self.target_system
            and msg.get_srcComponent() == self.target_component
        )

    def _on_foreign(self, msg: Any) -> None:
        """A valid frame from an address other than the vehicle's: counted, never used."""
        self.foreign_frames += 1
        if not self._is_autopilot_heartbeat(msg):
            return
        address = getattr(msg, "_peer", None)
        old = self.endpoint.pinned_peer
        silent_s = self.endpoint.peer_silence_s(old)
        if self.peer_change_allowed and silent_s >= self.peer_change_silence_s:
            if self.endpoint.pin_peer(address):
                self.peer_changes += 1
                self._refused_peers.discard(address)
                self._notify("link_event", f"vehicle moved from {old} to {address}")
                self._on_message(msg)
            return
        self.peer_changes_refused += 1
        if address not in self._refused_peers:
            self._refused_peers.add(address)
            why = "in the air"
            if self.peer_change_allowed:
                why = f"{old} heard {silent_s:.1f} s ago"
            text = f"refused autopilot heartbeat from {address} ({why})"
            logger.warning("link: %s", text)
            self._notify("link_event", text)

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

    def sample_quality(self) -> None:
        """Feed the endpoint's counters of the vehicle's address to :attr:`quality`."""
        stats = self.endpoint.stats
        self.quality.count(self.clock(), int(stats.received), int(stats.sequence_lost))

    def _send_timesync(self) -> None:
        stamp = time.monotonic_ns()
        self.quality.request_sent(stamp, self.clock())
        self.send(mav.MAVLink_timesync_message(0, stamp))

    async def _heartbeat_loop(self) -> None:
        """Our heartbeat every ``heartbeat_period_s``; TIMESYNC at 2 Hz once the vehicle is known"""
        next_timesync_wall_s = 0.0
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
                now_wall_s = time.monotonic()
                if self.target_system is not None and now_wall_s >= next_timesync_wall_s:
                    self._send_timesync()
                    next_timesync_wall_s = now_wall_s + 0.5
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
