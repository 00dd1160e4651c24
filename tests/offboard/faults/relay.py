"""A UDP relay between the vehicle and the companion that loses, delays, duplicates
and reorders datagrams (seeded: the same faults every run).

    relay = await UdpRelay.open(vehicle_port)   # the vehicle sends to relay.vehicle_side
    ... offboard connects to relay.companion_url
    relay.impair(drop=0.3, delay_s=0.1)
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass
from typing import Any


@dataclass
class Impairment:
    drop: float = 0.0  # probability a datagram is lost
    delay_s: float = 0.0  # one way
    duplicate: float = 0.0  # probability a datagram arrives twice
    reorder: float = 0.0  # probability a datagram is held back behind the next one


class _Side(asyncio.DatagramProtocol):
    def __init__(self, relay: UdpRelay, name: str) -> None:
        self.relay = relay
        self.name = name
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.relay._received(self.name, data, addr)


class UdpRelay:
    """``vehicle`` side: where the vehicle's udpout goes; ``companion`` side: talks to us."""

    def __init__(self, companion_port: int, seed: int = 12) -> None:
        self.companion_address = ("127.0.0.1", companion_port)
        self.vehicle_address: Any = None
        self.impairment = Impairment()
        self.rng = random.Random(seed)
        self.forwarded = 0
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0
        self._held: dict[str, tuple[bytes, Any] | None] = {"vehicle": None, "companion": None}
        self._vehicle_side: _Side | None = None
        self._companion_side: _Side | None = None

    @classmethod
    async def open(cls, companion_port: int, seed: int = 12) -> UdpRelay:
        """The companion listens on ``companion_port``; point the vehicle at ``vehicle_port``."""
        relay = cls(companion_port, seed)
        loop = asyncio.get_running_loop()
        _, relay._vehicle_side = await loop.create_datagram_endpoint(
            lambda: _Side(relay, "vehicle"), local_addr=("127.0.0.1", 0)
        )
        _, relay._companion_side = await loop.create_datagram_endpoint(
            lambda: _Side(relay, "companion"), local_addr=("127.0.0.1", 0)
        )
        return relay

    @property
    def vehicle_port(self) -> int:
        assert self._vehicle_side is not None and self._vehicle_side.transport is not None
        return self._vehicle_side.transport.get_extra_info("sockname")[1]

    def impair(self, **fields: float) -> None:
        self.impairment = Impairment(**fields)

    def _received(self, side: str, data: bytes, addr: Any) -> None:
        if side == "vehicle":
            self.vehicle_address = addr
            out, target = self._companion_side, self.companion_address
        else:
            out, target = self._vehicle_side, self.vehicle_address
        if target is None or out is None or out.transport is None:
            return
        imp = self.impairment
        if self.rng.random() < imp.drop:
            self.dropped += 1
            return
        copies = 2 if self.rng.random() < imp.duplicate else 1
        self.duplicated += copies - 1
        if self.rng.random() < imp.reorder and self._held[side] is None:
            self._held[side] = (data, target)  # goes out after the next one
            self.reordered += 1
            return
        held, self._held[side] = self._held[side], None
        batch = [(data, target)] * copies + ([held] if held is not None else [])
        for payload, to in batch:
            self._send(out, payload, to, imp.delay_s)

    def _send(self, side: _Side, data: bytes, target: Any, delay_s: float) -> None:
        def go() -> None:
            if side.transport is not None and not side.transport.is_closing():
                side.transport.sendto(data, target)
                self.forwarded += 1

        if delay_s > 0.0:
            asyncio.get_running_loop().call_later(delay_s, go)
        else:
            go()

    def close(self) -> None:
        for side in (self._vehicle_side, self._companion_side):
            if side is not None and side.transport is not None:
                side.transport.close()
