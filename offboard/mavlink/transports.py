"""The byte transports under a MAVLink endpoint: UDP, TCP (server, reconnecting client), serial.

No threads: UDP is a ``DatagramProtocol``, TCP a stream ``Protocol``, a serial
port its file descriptor with ``loop.add_reader``. A transport knows bytes and
addresses only; it reports what arrives through :class:`LinkCallbacks` and
leaves parsing, peers and statistics to the endpoint.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.connection_url import ConnectionSpec
from offboard.mavlink.peers import Peer, Writer

# An autopilot streams a few hundred frames a second; the kernel's default UDP buffer
# (~200 kB) overflows when a busy companion computer deschedules this process for a
# few tens of milliseconds, and every overflow reads as link loss.
UDP_RECEIVE_BUFFER_BYTES = 1 << 21
# a TCP client whose connection dropped tries again this often
RECONNECT_INTERVAL_S = 1.0


@dataclass(frozen=True)
class LinkCallbacks:
    """What a transport reports to the endpoint on top of it."""

    datagram: Callable[[bytes, Any], None]  # (data, source address)
    # a stream opened (TCP connection, serial port): (key, writer) -> the endpoint's peer
    stream_opened: Callable[[Any, Writer], Peer]
    stream_data: Callable[[Peer, bytes], None]
    stream_closed: Callable[[Peer], None]
    transport_error: Callable[[], None]  # e.g. ICMP port unreachable on UDP


class Link(ABC):
    """One transport: made from a :class:`ConnectionSpec` by :func:`link_for`, then opened."""

    local_address: tuple[str, int] | None = None  # bound (host, port); None: serial, tcpout

    @abstractmethod
    async def open(self, callbacks: LinkCallbacks, connect_timeout_s: float) -> None:
        """Start reporting to ``callbacks``; ``connect_timeout_s`` bounds a TCP connect."""

    @abstractmethod
    async def close(self) -> None: ...


def link_for(spec: ConnectionSpec) -> Link:
    """The (not yet opened) transport ``spec`` describes."""
    if spec.kind == "udpin":
        return DatagramLink((spec.host, spec.port))
    if spec.kind == "udpout":
        return DatagramLink(("::" if ":" in spec.host else "0.0.0.0", 0))
    if spec.kind == "tcpin":
        return StreamServerLink(spec.host, spec.port)
    if spec.kind == "tcpout":
        return StreamClientLink(spec.host, spec.port)
    if spec.kind == "serial":
        return SerialLink(spec.device, spec.baud, rtscts=spec.rtscts)
    raise ValueError(f"unsupported link kind {spec.kind}")  # pragma: no cover - a Literal


# --- UDP ------------------------------------------------------------------------------


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, callbacks: LinkCallbacks) -> None:
        self.callbacks = callbacks

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.callbacks.datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.callbacks.transport_error()


class DatagramLink(Link):
    """One UDP socket; every source address is a peer (``udpin``, ``udpout``)."""

    def __init__(self, local_addr: tuple[str, int]) -> None:
        self._local_addr = local_addr
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self, callbacks: LinkCallbacks, connect_timeout_s: float) -> None:
        transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
            lambda: _DatagramProtocol(callbacks), local_addr=self._local_addr
        )
        self._transport = transport
        self.local_address = transport.get_extra_info("sockname")[:2]
        _widen_receive_buffer(transport)

    def writer_to(self, addr: Any) -> Writer:
        def write(data: bytes) -> None:
            transport = self._transport
            if transport is not None and not transport.is_closing():
                transport.sendto(data, addr)

        return write

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


def _widen_receive_buffer(transport: asyncio.BaseTransport) -> None:
    sock = transport.get_extra_info("socket")
    if sock is None:
        return
    with contextlib.suppress(OSError):  # capped by net.core.rmem_max, never refused
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)


# --- TCP ------------------------------------------------------------------------------


class _StreamProtocol(asyncio.Protocol):
    """One TCP connection: one peer, from ``connection_made`` to ``connection_lost``."""

    def __init__(
        self, callbacks: LinkCallbacks, on_lost: Callable[[_StreamProtocol], None]
    ) -> None:
        self.callbacks = callbacks
        self.on_lost = on_lost
        self.transport: asyncio.Transport | None = None
        self.peer: Peer | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

        def write(data: bytes) -> None:
            if not transport.is_closing():
                transport.write(data)

        self.peer = self.callbacks.stream_opened(transport.get_extra_info("peername"), write)

    def data_received(self, data: bytes) -> None:
        if self.peer is not None:
            self.callbacks.stream_data(self.peer, data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.peer is not None:
            self.callbacks.stream_closed(self.peer)
        self.peer = None
        self.on_lost(self)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class StreamServerLink(Link):
    """A TCP server (``tcpin``); every accepted connection is a peer."""

    def __init__(self, host: str, port: int) -> None:
        self._host = host
        self._port = port
        self._server: asyncio.base_events.Server | None = None
        self._connections: set[_StreamProtocol] = set()

    async def open(self, callbacks: LinkCallbacks, connect_timeout_s: float) -> None:
        def accept() -> _StreamProtocol:
            connection = _StreamProtocol(callbacks, self._connections.discard)
            self._connections.add(connection)
            return connection

        self._server = await asyncio.get_running_loop().create_server(
            accept, host=self._host, port=self._port
        )
        self.local_address = self._server.sockets[0].getsockname()[:2]

    async def close(self) -> None:
        for connection in list(self._connections):
            connection.close()
        self._connections.clear()
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)


class StreamClientLink(Link):
    """A TCP client (``tcpout``); when the connection drops it connects again until closed."""

    def __init__(self, host: str, port: int) -> None:
        self._host = host
        self._port = port
        self._callbacks: LinkCallbacks | None = None
        self._connection: _StreamProtocol | None = None
        self._reconnect_task: asyncio.Task[None] | None = None
        self._closed = False

    async def open(self, callbacks: LinkCallbacks, connect_timeout_s: float) -> None:
        self._callbacks = callbacks
        await asyncio.wait_for(self._connect(), connect_timeout_s)

    async def _connect(self) -> None:
        await asyncio.get_running_loop().create_connection(
            self._new_connection, self._host, self._port
        )

    def _new_connection(self) -> _StreamProtocol:
        assert self._callbacks is not None  # connections start in open()
        self._connection = _StreamProtocol(self._callbacks, self._lost)
        return self._connection

    def _lost(self, connection: _StreamProtocol) -> None:
        if connection is not self._connection:
            return
        self._connection = None
        if not self._closed:
            self._reconnect_task = asyncio.get_running_loop().create_task(self._reconnect())

    async def _reconnect(self) -> None:
        while not self._closed and self._connection is None:
            try:
                await self._connect()
                return
            except OSError:
                await asyncio.sleep(RECONNECT_INTERVAL_S)

    async def close(self) -> None:
        self._closed = True
        if self._reconnect_task is not None:
            self._reconnect_task.cancel()
        if self._connection is not None:
            self._connection.close()


# --- serial ---------------------------------------------------------------------------


class SerialLink(Link):
    """A serial port (pyserial) read through its file descriptor; the one remote is a peer."""

    def __init__(self, device: str, baud: int, rtscts: bool = False) -> None:
        self._device = device
        self._baud = baud
        self.rtscts = rtscts  # RTS/CTS hardware flow control
        self._port: Any = None
        self._fd = -1

    async def open(self, callbacks: LinkCallbacks, connect_timeout_s: float) -> None:
        import serial  # pyserial; only needed for serial links

        self._port = serial.Serial(
            self._device, self._baud, timeout=0, write_timeout=0, rtscts=self.rtscts
        )
        self._fd = fd = self._port.fileno()
        peer = callbacks.stream_opened(self._device, self.write)
        loop = asyncio.get_running_loop()

        def readable() -> None:
            try:
                data = os.read(fd, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                callbacks.transport_error()
                loop.remove_reader(fd)
                return
            if data:
                callbacks.stream_data(peer, data)

        loop.add_reader(fd, readable)

    def write(self, data: bytes) -> None:
        """Raises OSError (also BlockingIOError: the port's buffer is full)."""
        os.write(self._fd, data)

    async def close(self) -> None:
        if self._port is None:
            return
        with contextlib.suppress(Exception):
            asyncio.get_running_loop().remove_reader(self._fd)
        self._port.close()
