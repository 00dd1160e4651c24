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
advances one period per setpoint, whatever the firmware's stream rates. A companion
that stops sending for ``release_wall_s`` of wall time has gone (killed, or
done): the gate opens and the firmware's own failsafes play out.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time

SETPOINT_IDS = frozenset({82, 84, 86})  # attitude, local position, global position targets
POSITION_IDS = frozenset({32})  # LOCAL_POSITION_NED: what the companion's loop ticks on


def mavlink_message_ids(datagram: bytes) -> list[int]:
    """Message ids of the frames in a datagram (MAVLink 1 and 2, signed or not)."""
    ids: list[int] = []
    at = 0
    while at < len(datagram):
        magic = datagram[at]
        if magic == 0xFD and at + 10 <= len(datagram):
            length, incompat = datagram[at + 1], datagram[at + 2]
            ids.append(datagram[at + 7] | (datagram[at + 8] << 8) | (datagram[at + 9] << 16))
            at += 10 + length + 2 + (13 if incompat & 0x01 else 0)
        elif magic == 0xFE and at + 6 <= len(datagram):
            ids.append(datagram[at + 5])
            at += 6 + datagram[at + 1] + 2
        else:
            break
    return ids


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
        self.waits = 0

    def setpoint_seen(self) -> None:
        with self._cond:
            self._last_setpoint_sim = self._sim_now
            self._last_setpoint_wall = time.monotonic()
            self._unanswered = 0
            self.setpoints += 1
            self._cond.notify_all()

    def position_sent(self) -> None:
        with self._cond:
            self._unanswered += 1

    def active(self) -> bool:
        return (
            self._last_setpoint_sim is not None
            and time.monotonic() - self._last_setpoint_wall < self.release_wall_s
        )

    def wait(self, sim_t_s: float, stop: threading.Event | None = None) -> None:
        """Block while the companion owes answers to its position reports."""
        with self._cond:
            self._sim_now = sim_t_s
            waited = False
            while (
                self._last_setpoint_sim is not None
                and self._unanswered >= self.max_unanswered
                and sim_t_s > self._last_setpoint_sim + self.min_lead_s
                and time.monotonic() - self._last_setpoint_wall < self.release_wall_s
                and not (stop is not None and stop.is_set())
            ):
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
    ) -> None:
        self.gate = gate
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

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for sock in (self._firmware_sock, self._companion_sock):
            with contextlib.suppress(OSError):
                sock.close()

    def _run(self) -> None:
        socks = [self._firmware_sock, self._companion_sock]
        while not self._stop.is_set():
            try:
                readable, _, _ = select.select(socks, [], [], 0.2)
            except (OSError, ValueError):
                return
            for sock in readable:
                try:
                    data, peer = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self._firmware_sock:
                    if self.firmware_addr is None or peer != self.companion_addr:
                        self.firmware_addr = peer  # the firmware's link port
                    if not POSITION_IDS.isdisjoint(mavlink_message_ids(data)):
                        self.gate.position_sent()
                    with contextlib.suppress(OSError):
                        self._companion_sock.sendto(data, self.companion_addr)
                        self.to_companion += 1
                else:
                    if not SETPOINT_IDS.isdisjoint(mavlink_message_ids(data)):
                        self.gate.setpoint_seen()
                    if self.firmware_addr is not None:
                        with contextlib.suppress(OSError):
                            self._firmware_sock.sendto(data, self.firmware_addr)
                            self.to_firmware += 1
