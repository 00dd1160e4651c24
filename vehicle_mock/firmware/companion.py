"""The companion in the lockstep: a MAVLink relay that holds the plant to its setpoints.

Lockstep between plant and firmware alone lets a slow companion (a loaded
machine, a garbage-collection pause) fall behind the vehicle by seconds of
vehicle time, and what it then flies is stale. The relay sits on the
firmware's companion link, forwards every datagram both ways unchanged, and
notes each setpoint (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED) the
companion sends and each position report (LOCAL_POSITION_NED) it is sent.
``CompanionGate.wait`` holds the plant once the companion has been sent
``max_unanswered`` position reports without answering any (and the plant is
at least ``min_lead_s`` past its last setpoint), as the mock's lockstep
advances one period per setpoint, whatever the firmware's stream rates. A setpoint
answers the reports up to the one it was computed from: the companion echoes that
report's ``time_boot_ms`` in its own (both firmwares stamp a setpoint on receipt and
ignore the field), so a companion that has fallen behind, answering reports that
waited in its socket, still owes the newer ones and the plant waits for it to catch
up. Counting answers alone let such a backlog stand (offboard flew on state up to
0.6 s old and its socket overflowed, which read as a slow, lossy link). A setpoint
without a recognisable echo (zero, or no report of that time) answers every report
sent so far. A companion
that stops sending for ``release_wall_s`` of wall time has gone (killed, or
done): the gate opens and the firmware's own failsafes play out. A companion that
sends the firmware a take-off command (MAV_CMD_NAV_TAKEOFF: ArduCopter's GUIDED
take-off for position targets) holds its targets until the vehicle is in the air:
the gate stands aside until its next setpoint.

A relay with ``latency_s`` > 0 holds every datagram that long in *vehicle* time
each way (a radio link's delay, the campaign's latency cell): a datagram
received at plant time t leaves at t + latency_s. While the companion is
active the gate holds the plant at a held datagram's due time until the relay
has sent it, so the delay is exact in lockstep whatever the machine's load.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import itertools
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator

SETPOINT_IDS = frozenset({82, 84, 86})  # attitude, local position, global position targets
POSITION_IDS = frozenset({32})  # LOCAL_POSITION_NED: what the companion's loop ticks on
COMMAND_LONG_ID = 76
MAV_CMD_NAV_TAKEOFF = 22


def mavlink_frames(datagram: bytes) -> Iterator[tuple[int, bytes]]:
    """(message id, payload) of each frame in a datagram (MAVLink 1 and 2, signed or
    not), up to the first byte that starts no frame."""
    at = 0
    while at < len(datagram):
        magic = datagram[at]
        if magic == 0xFD and at + 10 <= len(datagram):
            length, incompat = datagram[at + 1], datagram[at + 2]
            msgid = datagram[at + 7] | (datagram[at + 8] << 8) | (datagram[at + 9] << 16)
            yield msgid, datagram[at + 10 : at + 10 + length]
            at += 10 + length + 2 + (13 if incompat & 0x01 else 0)
        elif magic == 0xFE and at + 6 <= len(datagram):
            length = datagram[at + 1]
            yield datagram[at + 5], datagram[at + 6 : at + 6 + length]
            at += 6 + length + 2
        else:
            return


SET_ATTITUDE_TARGET_ID = 82
_ATTITUDE_TARGET = struct.Struct("<I4f4fBBB")  # time_boot_ms, q, body rates, thrust, ...


def attitude_targets(datagram: bytes) -> list[tuple[float, float, float, float, float]]:
    """(qw, qx, qy, qz, thrust) of each SET_ATTITUDE_TARGET in a datagram, as sent
    (NED / FRD; MAVLink 2 may cut trailing zeros)."""
    out: list[tuple[float, float, float, float, float]] = []
    for msgid, payload in mavlink_frames(datagram):
        if msgid == SET_ATTITUDE_TARGET_ID:
            fields = _ATTITUDE_TARGET.unpack(payload[: _ATTITUDE_TARGET.size].ljust(39, b"\0"))
            out.append((fields[1], fields[2], fields[3], fields[4], fields[8]))
    return out


def time_boot_ms(payload: bytes) -> int:
    """The leading uint32 ``time_boot_ms`` of LOCAL_POSITION_NED, SET_ATTITUDE_TARGET
    and SET_POSITION_TARGET_LOCAL_NED (MAVLink 2 may cut trailing zeros)."""
    return int.from_bytes(payload[:4].ljust(4, b"\0"), "little")


def report_stamps(datagram: bytes) -> list[int]:
    """``time_boot_ms`` of each position report (LOCAL_POSITION_NED) in a datagram."""
    return [time_boot_ms(p) for msgid, p in mavlink_frames(datagram) if msgid in POSITION_IDS]


def setpoint_stamps(datagram: bytes) -> list[int]:
    """``time_boot_ms`` of each setpoint in a datagram (0: none given)."""
    return [time_boot_ms(p) for msgid, p in mavlink_frames(datagram) if msgid in SETPOINT_IDS]


def mavlink_message_ids(datagram: bytes) -> list[int]:
    """Message ids of the frames in a datagram."""
    return [msgid for msgid, _ in mavlink_frames(datagram)]


def mavlink_commands(datagram: bytes) -> list[int]:
    """The MAV_CMD of each COMMAND_LONG in a datagram."""
    commands: list[int] = []
    for msgid, payload in mavlink_frames(datagram):
        if msgid == COMMAND_LONG_ID:
            # seven float params, then the uint16 command (MAVLink 2 may cut trailing zeros)
            raw = payload[28:30].ljust(2, b"\0")
            commands.append(raw[0] | (raw[1] << 8))
    return commands


class CompanionGate:
    """Shared between the relay thread (setpoints) and the bridge loop (plant steps)."""

    def __init__(
        self, max_unanswered: int = 2, min_lead_s: float = 0.01, release_wall_s: float = 3.0
    ) -> None:
        self.max_unanswered = max_unanswered
        self.min_lead_s = min_lead_s
        self.release_wall_s = release_wall_s
        self._unanswered = 0
        self._cond = threading.Condition()
        self._sim_now = 0.0
        self._last_setpoint_sim: float | None = None
        self._last_setpoint_wall = 0.0
        self.setpoints = 0
        self.echoed = 0  # setpoints that named the report they answer
        self.waits = 0
        # stamps of the reports sent and not yet answered, and of the latest ones sent
        self._pending: collections.deque[int] = collections.deque(maxlen=4096)
        self._recent: collections.deque[int] = collections.deque(maxlen=512)
        # the earliest due time (plant s) of a datagram a delaying relay holds
        self._held_due: float | None = None
        self.on_due: Callable[[], None] | None = None  # wakes the relay

    @property
    def sim_now(self) -> float:
        """The plant time the bridge last reported (at its latest ``wait``)."""
        return self._sim_now

    def set_held_due(self, due_s: float | None) -> None:
        """The relay's earliest held datagram (None: holds nothing)."""
        with self._cond:
            self._held_due = due_s
            self._cond.notify_all()

    def setpoint_seen(self, echo_ms: int | None = None) -> None:
        """A setpoint from the companion, computed from the report stamped ``echo_ms``
        (None or unrecognised: from the latest report sent)."""
        with self._cond:
            self._last_setpoint_wall = time.monotonic()
            pending = self._pending
            if echo_ms is not None and echo_ms > 0 and self._echo_known(echo_ms):
                # the echo may be a millisecond short (float seconds back to ms)
                while pending and pending[0] <= echo_ms + 1:
                    pending.popleft()
                self._unanswered = len(pending)
                self.echoed += 1
            else:
                pending.clear()
                self._unanswered = 0
            # the plant's lead over the companion counts from an answer that caught up
            # (a stale one proves the companion alive, not that it has seen the plant)
            if self._last_setpoint_sim is None or self._unanswered < self.max_unanswered:
                self._last_setpoint_sim = self._sim_now
            self.setpoints += 1
            self._cond.notify_all()

    def _echo_known(self, echo_ms: int) -> bool:
        return any(abs(echo_ms - stamp) <= 1 for stamp in self._recent)

    def suspend(self) -> None:
        """The companion has handed the vehicle to the firmware's own take-off: it sends
        no setpoints until that has lifted the vehicle, and the plant does not wait for
        them (the gate closes again at the companion's next setpoint)."""
        with self._cond:
            self._last_setpoint_sim = None
            self._unanswered = 0
            self._pending.clear()
            self._cond.notify_all()

    def position_sent(self, stamp_ms: int | None = None) -> None:
        """A position report has gone to the companion (``stamp_ms``: its time_boot_ms)."""
        with self._cond:
            if stamp_ms is not None:
                self._pending.append(stamp_ms)
                self._recent.append(stamp_ms)
            self._unanswered += 1

    def active(self) -> bool:
        return (
            self._last_setpoint_sim is not None
            and time.monotonic() - self._last_setpoint_wall < self.release_wall_s
        )

    def _owed(self, sim_t_s: float) -> bool:
        return (
            self._unanswered >= self.max_unanswered
            and self._last_setpoint_sim is not None
            and sim_t_s > self._last_setpoint_sim + self.min_lead_s
        )

    def _held(self, sim_t_s: float) -> bool:
        return self._held_due is not None and sim_t_s >= self._held_due

    def wait(self, sim_t_s: float, stop: threading.Event | None = None) -> None:
        """Block while the companion owes answers to its position reports, or a delayed
        datagram is due and not yet sent."""
        with self._cond:
            self._sim_now = sim_t_s
            waited = False
            woke = False
            while (
                self._last_setpoint_sim is not None
                and (self._owed(sim_t_s) or self._held(sim_t_s))
                and time.monotonic() - self._last_setpoint_wall < self.release_wall_s
                and not (stop is not None and stop.is_set())
            ):
                if self._held(sim_t_s) and not woke and self.on_due is not None:
                    woke = True
                    self.on_due()
                waited = True
                self._cond.wait(0.05)
            if waited:
                self.waits += 1


class MavlinkRelay:
    """Forward UDP MAVLink between a firmware link and a companion, noting setpoints.

    ``firmware_side``: the port the firmware sends to (the relay listens there) and the
    firmware's own port (where companion traffic goes). ``companion_port``: where the
    companion listens (``offboard --connect udp:127.0.0.1:PORT``).
    """

    def __init__(
        self,
        listen_port: int,
        companion_port: int,
        gate: CompanionGate,
        firmware_port: int | None = None,
        latency_s: float = 0.0,
    ) -> None:
        if not 0.0 <= latency_s <= 1.0:
            raise ValueError(f"latency_s must be within 0..1 s, got {latency_s!r}")
        self.gate = gate
        self.latency_s = float(latency_s)
        # (due plant time, order, to the companion?, datagram)
        self._held: list[tuple[float, int, bool, bytes]] = []
        self._order = itertools.count()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        if self.latency_s > 0.0:
            gate.on_due = self._wake
        self.companion_addr = ("127.0.0.1", companion_port)
        self.firmware_addr: tuple[str, int] | None = (
            None if firmware_port is None else ("127.0.0.1", firmware_port)
        )
        self._firmware_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._firmware_sock.bind(("127.0.0.1", listen_port))
        self._companion_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._companion_sock.bind(("127.0.0.1", 0))
        for sock in (self._firmware_sock, self._companion_sock):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-relay", daemon=True)
        self.to_companion = 0
        self.to_firmware = 0
        # (plant time, qw, qx, qy, qz NED/FRD, thrust) of each attitude setpoint as it
        # reaches the firmware (None: not kept; the attitude calibration keeps them)
        self.attitude_log: list[tuple[float, ...]] | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        self._thread.join(2.0)
        for sock in (self._firmware_sock, self._companion_sock, self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                sock.close()

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def _forward(self, to_companion: bool, data: bytes) -> None:
        if to_companion:
            # counted as sent when it leaves: a held report is owed no answer yet
            for stamp in report_stamps(data):
                self.gate.position_sent(stamp)
            with contextlib.suppress(OSError):
                self._companion_sock.sendto(data, self.companion_addr)
                self.to_companion += 1
        elif self.firmware_addr is not None:
            if self.attitude_log is not None:
                now = self.gate.sim_now
                self.attitude_log.extend((now, *t) for t in attitude_targets(data))
            with contextlib.suppress(OSError):
                self._firmware_sock.sendto(data, self.firmware_addr)
                self.to_firmware += 1

    def _release_due(self) -> None:
        now = self.gate.sim_now
        released = False
        while self._held and self._held[0][0] <= now:
            _, _, to_companion, data = heapq.heappop(self._held)
            self._forward(to_companion, data)
            released = True
        if released or not self._held:
            self.gate.set_held_due(self._held[0][0] if self._held else None)

    def _run(self) -> None:
        socks = [self._firmware_sock, self._companion_sock, self._wake_r]
        while not self._stop.is_set():
            # holding datagrams: look at the plant clock often (the gate also wakes us)
            timeout = 0.002 if self._held else 0.2
            try:
                readable, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                return
            for sock in readable:
                if sock is self._wake_r:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(4096)
                    continue
                try:
                    data, peer = sock.recvfrom(65535)
                except OSError:
                    continue
                to_companion = sock is self._firmware_sock
                if to_companion:
                    if self.firmware_addr is None or peer != self.companion_addr:
                        self.firmware_addr = peer  # the firmware's link port
                else:
                    ids = mavlink_message_ids(data)
                    if not SETPOINT_IDS.isdisjoint(ids):
                        # the companion has answered (its setpoint travels on, delayed)
                        self.gate.setpoint_seen(max(setpoint_stamps(data)))
                    if COMMAND_LONG_ID in ids and MAV_CMD_NAV_TAKEOFF in mavlink_commands(data):
                        self.gate.suspend()
                if self.latency_s <= 0.0:
                    self._forward(to_companion, data)
                    continue
                due = self.gate.sim_now + self.latency_s
                heapq.heappush(self._held, (due, next(self._order), to_companion, data))
                self.gate.set_held_due(self._held[0][0])
            if self._held:
                self._release_due()
