"""An asyncio MAVLink endpoint: a transport feeding pymavlink's parser.

No threads and no blocking ``recv_match`` loops: the transports
(:mod:`offboard.mavlink.transports`: UDP, TCP, serial) hand bytes to the
endpoint inside their asyncio callbacks. Every peer has its own parser, so
bytes from two senders never mix. Received messages are delivered to
synchronous handlers (lowest latency, run inside the transport callback) and
to per-subscription ``asyncio.Queue``s (``subscribe`` / ``messages``).

Malformed input — bad CRC, bad signature, truncated frames, random bytes,
unknown message ids, exceptions inside pymavlink — is counted in
:class:`EndpointStats` and never raises out of the transport.

Send semantics follow pymavlink: ``udpout``/``tcpout``/serial send to the one
remote; a listening ``udpin``/``tcpin`` endpoint replies to the last peer that
sent a valid message (``send``) or to every peer heard (``send_all``) -- until a
peer is *pinned* (:meth:`MavlinkEndpoint.pin_peer`, the vehicle once it is
identified). From then on ``send`` goes only to the pinned peer, and valid
frames from any other address are counted (``stats.foreign``) and handed only
to the foreign-frame handlers, never to the telemetry handlers or queues.

Signing (:mod:`offboard.mavlink.signing`): every peer's parser shares one
signing state, so replay protection holds per link and key.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

from offboard.connection_url import ConnectionSpec, parse_connection_url
from offboard.mavlink.dialect import mavlink_dialect, new_mavlink
from offboard.mavlink.peers import Peer, Writer
from offboard.mavlink.signing import SigningConfig, share_receive_state, unsigned_frame_source
from offboard.mavlink.tlog import TlogWriter
from offboard.mavlink.transports import DatagramLink, Link, LinkCallbacks, link_for

logger = logging.getLogger(__name__)

MAX_PEERS = 32
# a listening endpoint forgets a peer that has been silent this long (send_all)
PEER_TIMEOUT_S = 10.0

MessageHandler = Callable[[Any], None]


@dataclass
class EndpointStats:
    """Counters of one endpoint; every malformed input lands in exactly one of them."""

    received: int = 0  # valid messages
    sent: int = 0
    datagrams: int = 0  # UDP datagrams (or stream reads) received
    bytes_received: int = 0
    bytes_sent: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    bad_data: int = 0  # bad prefix / garbage bytes / undecodable payload
    truncated: int = 0  # a datagram ending inside a frame
    unknown_id: int = 0
    parser_errors: int = 0  # exceptions out of pymavlink (parser reset)
    dropped: int = 0  # queue overflow: oldest message dropped
    send_failures: int = 0  # no peer to send to, or the transport refused
    transport_errors: int = 0  # e.g. ICMP port unreachable on UDP
    handler_errors: int = 0
    tlog_errors: int = 0  # frames the tlog writer refused (the frame still went out)
    foreign: int = 0  # valid frames from an address other than the pinned peer
    sequence_lost: int = 0  # frames missing from the pinned peer's sequence numbers
    by_type: dict[str, int] = field(default_factory=dict)
    # of bad_signature: unsigned frames refused (accept_unsigned = false), by source system
    unsigned_rejected: dict[int, int] = field(default_factory=dict)

    @property
    def malformed(self) -> int:
        return (
            self.bad_crc
            + self.bad_signature
            + self.bad_data
            + self.truncated
            + self.unknown_id
            + self.parser_errors
        )

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("by_type", "unsigned_rejected")}
        out["malformed"] = self.malformed
        out["by_type"] = dict(self.by_type)
        out["unsigned_rejected"] = dict(self.unsigned_rejected)
        return out


class _Closed:
    """Sentinel put into subscriber queues on close."""


_CLOSED = _Closed()


class _Subscription:
    __slots__ = ("names", "queue")

    def __init__(self, names: frozenset[str] | None, queue: asyncio.Queue[Any]) -> None:
        self.names = names
        self.queue = queue


class MavlinkEndpoint:
    """One MAVLink link. Create with ``await MavlinkEndpoint.open(url, ...)``."""

    def __init__(
        self,
        spec: ConnectionSpec,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | None = None,
        queue_size: int = 256,
    ) -> None:
        if not 0 <= source_system <= 255 or not 0 <= source_component <= 255:
            raise ValueError("source_system and source_component must be 0..255")
        self.spec = spec
        self.signing = signing
        self.tlog = tlog
        self.queue_size = queue_size
        self.stats = EndpointStats()
        # the packer: its seq, sysid/compid and outgoing signing state
        self.mav = new_mavlink(source_system, source_component)
        if signing is not None:
            signing.configure_packer(self.mav)
        self._peers: dict[Any, Peer] = {}
        self._last_peer: Peer | None = None
        self._pinned: Peer | None = None
        self._foreign_handlers: list[MessageHandler] = []
        self._rx_signing: Any = None  # one signing state for every peer's parser
        self._fixed_peer: Peer | None = None  # udpout / tcpout / serial remote
        self._handlers: list[tuple[frozenset[str] | None, MessageHandler]] = []
        self._subscriptions: list[_Subscription] = []
        self._link: Link | None = None
        self._closed = False
        self._owns_tlog = False  # a tlog opened from a path is closed with the endpoint
        self.opened_monotonic_s = time.monotonic()

    # --- construction -----------------------------------------------------------------

    @classmethod
    async def open(
        cls,
        url: str | ConnectionSpec,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | str | os.PathLike[str] | None = None,
        queue_size: int = 256,
        connect_timeout_s: float = 5.0,
    ) -> MavlinkEndpoint:
        """Open a link. ``url`` as in :mod:`offboard.connection_url`.

        ``source_system``/``source_component`` stamp outgoing frames (a GCS is
        255/190, an onboard computer 1/191, an autopilot 1/1). ``tlog`` is a
        :class:`TlogWriter` or a path: every frame sent and received is logged.
        """
        spec = url if isinstance(url, ConnectionSpec) else parse_connection_url(url)
        owns_tlog = isinstance(tlog, str | os.PathLike)
        writer = TlogWriter(os.fspath(tlog)) if isinstance(tlog, str | os.PathLike) else tlog
        endpoint = cls(
            spec,
            source_system=source_system,
            source_component=source_component,
            signing=signing,
            tlog=writer,
            queue_size=queue_size,
        )
        endpoint._owns_tlog = owns_tlog
        try:
            await endpoint._start(connect_timeout_s)
        except BaseException:
            if owns_tlog and writer is not None:
                writer.close()
            raise
        return endpoint

    async def _start(self, connect_timeout_s: float) -> None:
        callbacks = LinkCallbacks(
            datagram=self._on_datagram,
            stream_opened=self._add_stream_peer,
            stream_data=self._on_stream_data,
            stream_closed=self._remove_peer,
            transport_error=self._count_transport_error,
        )
        # held before it opens, so that every callback of the transport finds it
        self._link = link = link_for(self.spec)
        if isinstance(link, DatagramLink) and self.spec.kind == "udpout":
            target = (_resolve_loopback(self.spec.host), self.spec.port)
            self._fixed_peer = Peer(target, self._new_parser(), link.writer_to(target))
            self._peers[target] = self._fixed_peer
        await link.open(callbacks, connect_timeout_s)

    def set_signing(self, signing: SigningConfig | None) -> None:
        """Sign (and check) from now on with ``signing``; None: neither (an all-zero key
        on the other side). Every peer's parser gets the new receive state."""
        self.signing = signing
        if signing is not None:
            signing.configure_packer(self.mav)
            self._rx_signing = signing.new_receive_state()
        else:
            self.mav.signing.sign_outgoing = False
            self.mav.signing.secret_key = None
            self._rx_signing = None
        for peer in self._peers.values():
            if self._rx_signing is not None:
                share_receive_state(peer.parser, self._rx_signing)
            else:
                fresh = new_mavlink()
                peer.parser.signing = fresh.signing
                peer.parser.check_signature = fresh.check_signature

    def _new_parser(self) -> Any:
        parser = new_mavlink()
        if self.signing is not None:
            if self._rx_signing is None:
                # made with the first parser: a new stream's one-minute window counts from then
                self._rx_signing = self.signing.new_receive_state()
            share_receive_state(parser, self._rx_signing)
        return parser

    # --- receiving --------------------------------------------------------------------

    def _on_datagram(self, data: bytes, addr: Any) -> None:
        addr = addr[:2]
        peer = self._peers.get(addr)
        if peer is None:
            # every address its own parser (and, once a peer is pinned, a foreigner)
            peer = self._admit_udp_peer(addr)
        self.stats.bytes_received += len(data)
        self.stats.datagrams += 1
        got_valid = self._feed(peer, data)
        # A datagram carries whole frames: a frame cut short cannot be completed by the
        # next datagram, so drop the remainder instead of letting it corrupt the next one.
        parser = peer.parser
        if len(parser.buf) - parser.buf_index > 0:
            self.stats.truncated += 1
            _reset_parser(parser)
        if got_valid and self.spec.kind == "udpin":
            self._last_peer = peer

    def _admit_udp_peer(self, addr: Any) -> Peer:
        if len(self._peers) >= MAX_PEERS:
            # forget the peer silent the longest (a flood of new source ports cannot
            # grow memory without bound); never the pinned or the fixed one
            keep = (self._pinned, self._fixed_peer)
            candidates = [p for p in self._peers.values() if p not in keep]
            if candidates:
                self._remove_peer(min(candidates, key=lambda p: p.last_heard_s))
        assert isinstance(self._link, DatagramLink)  # datagrams come from nowhere else
        peer = Peer(addr, self._new_parser(), self._link.writer_to(addr))
        self._peers[addr] = peer
        return peer

    def _add_stream_peer(self, key: Any, write: Writer) -> Peer:
        peer = Peer(key, self._new_parser(), write)
        self._peers[key] = peer
        if self.spec.kind in ("tcpout", "serial"):
            self._fixed_peer = peer
        return peer

    def _remove_peer(self, peer: Peer) -> None:
        self._peers.pop(peer.key, None)
        if self._last_peer is peer:
            self._last_peer = None
        if self._pinned is peer:
            self._pinned = None  # a stream connection that closed: identify it again
        if self._fixed_peer is peer:
            self._fixed_peer = None  # tcpout: the transport connects again

    def _count_transport_error(self) -> None:
        self.stats.transport_errors += 1

    def _on_stream_data(self, peer: Peer, data: bytes) -> None:
        self.stats.bytes_received += len(data)
        self.stats.datagrams += 1
        if self._feed(peer, data):
            self._last_peer = peer

    def _feed(self, peer: Peer, data: bytes) -> bool:
        """Parse ``data``; dispatch valid messages; True if any was valid."""
        try:
            messages = peer.parser.parse_buffer(data) or ()
        except Exception:  # pymavlink raising on hostile input must not kill the link
            self.stats.parser_errors += 1
            _reset_parser(peer.parser)
            return False
        got_valid = False
        for message in messages:
            msg_id = message.get_msgId()
            if msg_id == mavlink_dialect.MAVLINK_MSG_ID_BAD_DATA:
                reason = str(getattr(message, "reason", ""))
                if "CRC" in reason:
                    self.stats.bad_crc += 1
                elif "signature" in reason:
                    # counted here: pymavlink's signing counters skip an unsigned frame
                    # rejected without an allow_unsigned_callback
                    self.stats.bad_signature += 1
                    self._count_unsigned(message)
                else:
                    self.stats.bad_data += 1
                continue
            if msg_id == mavlink_dialect.MAVLINK_MSG_ID_UNKNOWN:
                self.stats.unknown_id += 1
                self._count_unknown_sequence(peer, message)
                continue
            got_valid = True
            peer.last_heard_s = time.monotonic()
            message._peer = peer.key
            if self._pinned is not None and peer is not self._pinned:
                self._dispatch_foreign(message)
                continue
            if self._rx_signing is not None and message.get_signed():
                self._follow_signing_clock()
            self._count_sequence(peer, message)
            self._dispatch(message)
        return got_valid

    def _follow_signing_clock(self) -> None:
        """Sign from the newest timestamp a valid signature brought: a stream more than a
        minute behind the other side's clock is one it rejects (ArduPilot's runs ahead
        of ours once it has a GPS time or a stored timestamp from an earlier boot)."""
        out = self.mav.signing
        newest = int(self._rx_signing.timestamp)
        if out.timestamp < newest:
            out.timestamp = newest

    def _count_unsigned(self, bad_data: Any) -> None:
        source = unsigned_frame_source(bytes(bad_data.get_msgbuf()))
        if source is not None:
            counts = self.stats.unsigned_rejected
            counts[source] = counts.get(source, 0) + 1

    def _count_sequence(self, peer: Peer, message: Any) -> None:
        if self._pinned is not None:
            self.stats.sequence_lost += peer.frames_lost_before(message)

    def _count_unknown_sequence(self, peer: Peer, message: Any) -> None:
        """A frame of a message id our dialect lacks (PX4 streams ESC_INFO / ESC_STATUS
        and others) still took its sequence number: note it, or each one reads as a
        lost frame (9 % of PX4's onboard stream)."""
        if self._pinned is None or peer is not self._pinned:
            return
        frame = bytes(getattr(message, "data", b""))
        if len(frame) >= 10 and frame[0] == 0xFD:
            seq, source = frame[4], (frame[5], frame[6])
        elif len(frame) >= 6 and frame[0] == 0xFE:
            seq, source = frame[2], (frame[3], frame[4])
        else:
            return
        self.stats.sequence_lost += peer.frames_lost_before_seq(source, seq)

    def _dispatch_foreign(self, message: Any) -> None:
        self.stats.foreign += 1
        for handler in tuple(self._foreign_handlers):
            try:
                handler(message)
            except Exception:
                self.stats.handler_errors += 1
                logger.exception("MAVLink foreign-frame handler failed")

    def _dispatch(self, message: Any) -> None:
        stats = self.stats
        stats.received += 1
        name = message.get_type()
        stats.by_type[name] = stats.by_type.get(name, 0) + 1
        if self.tlog is not None:
            self._log_frame(message.get_msgbuf())
        for names, handler in tuple(self._handlers):
            if names is None or name in names:
                try:
                    handler(message)
                except Exception:
                    stats.handler_errors += 1
                    logger.exception("MAVLink handler failed on %s", name)
        for subscription in self._subscriptions:
            if subscription.names is None or name in subscription.names:
                _put_dropping_oldest(subscription.queue, message, stats)

    # --- public API -------------------------------------------------------------------

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) — the port the OS picked when the URL said 0."""
        return None if self._link is None else self._link.local_address

    @property
    def peers(self) -> list[Any]:
        return list(self._peers)

    @property
    def last_peer(self) -> Any:
        return None if self._last_peer is None else self._last_peer.key

    @property
    def has_peer(self) -> bool:
        return self._fixed_peer is not None or self._last_peer is not None

    @property
    def pinned_peer(self) -> Any:
        """The address the link belongs to (None: not identified yet)."""
        return None if self._pinned is None else self._pinned.key

    def pin_peer(self, key: Any) -> bool:
        """From now on ``send`` goes to ``key`` only; frames from elsewhere are foreign.

        The link's user calls this once it has identified the vehicle (its
        heartbeat came from ``key``); calling it again moves the link to a new
        address (the user's policy decides when that is allowed).
        """
        peer = self._peers.get(key)
        if peer is None:
            return False
        if peer is not self._pinned:
            peer.last_seq.clear()
        self._pinned = peer
        return True

    def peer_silence_s(self, key: Any) -> float:
        """Seconds since a valid frame came from ``key`` (inf: never, or forgotten)."""
        peer = self._peers.get(key)
        if peer is None or peer.last_heard_s == 0.0:
            return math.inf
        return time.monotonic() - peer.last_heard_s

    def add_foreign_handler(self, handler: MessageHandler) -> MessageHandler:
        """``handler(msg)`` for each valid frame from an address other than the pinned peer."""
        self._foreign_handlers.append(handler)
        return handler

    @property
    def closed(self) -> bool:
        return self._closed

    def add_handler(self, handler: MessageHandler, *type_names: str) -> MessageHandler:
        """Call ``handler(msg)`` synchronously for each message (of ``type_names``, or all)."""
        self._handlers.append((frozenset(type_names) if type_names else None, handler))
        return handler

    def remove_handler(self, handler: MessageHandler) -> None:
        self._handlers = [(n, h) for n, h in self._handlers if h is not handler]

    def subscribe(self, *type_names: str, maxsize: int | None = None) -> asyncio.Queue[Any]:
        """A queue receiving messages of ``type_names`` (all when none given).

        When full, the oldest message is dropped (counted in ``stats.dropped``):
        a slow consumer sees fresh data rather than stalling the link.
        """
        queue: asyncio.Queue[Any] = asyncio.Queue(maxsize or self.queue_size)
        names = frozenset(type_names) if type_names else None
        self._subscriptions.append(_Subscription(names, queue))
        return queue

    def unsubscribe(self, queue: asyncio.Queue[Any]) -> None:
        self._subscriptions = [s for s in self._subscriptions if s.queue is not queue]

    async def messages(self, *type_names: str) -> AsyncIterator[Any]:
        """``async for msg in ep.messages("HEARTBEAT", ...)``; ends when the endpoint closes."""
        queue = self.subscribe(*type_names)
        try:
            while True:
                item = await queue.get()
                if item is _CLOSED:
                    return
                yield item
        finally:
            self.unsubscribe(queue)

    async def recv_match(
        self,
        *type_names: str,
        timeout_s: float | None = None,
        condition: Callable[[Any], bool] | None = None,
    ) -> Any:
        """The next message of ``type_names`` for which ``condition`` holds.

        Raises ``TimeoutError`` after ``timeout_s``.
        """
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()

        def handler(message: Any) -> None:
            if not future.done() and (condition is None or condition(message)):
                future.set_result(message)

        self.add_handler(handler, *type_names)
        try:
            return await asyncio.wait_for(future, timeout_s)
        finally:
            self.remove_handler(handler)

    def send(self, message: Any, peer: Any = None) -> bool:
        """Pack and send ``message`` (a pymavlink message object).

        To ``peer`` if given, else to the fixed remote, else to the last peer
        heard. Returns False (and counts a send failure) when there is nobody
        to send to yet. Never raises on transport trouble.
        """
        target = self._peers.get(peer) if peer is not None else None
        if target is None:
            target = self._default_target()
        if target is None or self._closed:
            self.stats.send_failures += 1
            return False
        frame = self._pack(message)
        return self._write(target, frame)

    def send_all(self, message: Any) -> int:
        """Send ``message`` to every peer heard within ``PEER_TIMEOUT_S`` (and the fixed remote).

        Returns the number of peers written to.
        """
        if self._closed:
            return 0
        now = time.monotonic()
        stream = self.spec.kind in ("tcpin", "tcpout", "serial")  # a connection is a peer
        targets = [
            p
            for p in self._peers.values()
            if stream or p is self._fixed_peer or now - p.last_heard_s < PEER_TIMEOUT_S
        ]
        if self._pinned is not None:
            targets = [p for p in targets if p is self._pinned or p is self._fixed_peer]
        if not targets:
            self.stats.send_failures += 1
            return 0
        frame = self._pack(message)
        return sum(self._write(target, frame) for target in targets)

    def send_bytes(self, data: bytes, peer: Any = None) -> bool:
        """Send raw bytes (tests: malformed frames; forwarding)."""
        target = self._peers.get(peer) if peer is not None else None
        target = target or self._default_target()
        if target is None or self._closed:
            self.stats.send_failures += 1
            return False
        return self._write(target, data)

    def _default_target(self) -> Peer | None:
        if self._fixed_peer is not None:
            return self._fixed_peer
        if self._pinned is not None:
            return self._pinned  # never the last sender once the vehicle is known
        return self._last_peer

    def _pack(self, message: Any) -> bytes:
        mav = self.mav
        frame: bytes = message.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        self.stats.sent += 1
        if self.tlog is not None:
            self._log_frame(frame)
        return frame

    def _log_frame(self, frame: bytes | bytearray) -> None:
        # the log never stands between a frame and the wire
        try:
            self.tlog.write(frame)  # type: ignore[union-attr]
        except Exception:
            self.stats.tlog_errors += 1

    def _write(self, peer: Peer, frame: bytes) -> bool:
        try:
            peer.write(frame)
        except (OSError, RuntimeError):
            self.stats.send_failures += 1
            return False
        self.stats.bytes_sent += len(frame)
        return True

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._link is not None:
            await self._link.close()
        for subscription in self._subscriptions:
            _put_dropping_oldest(subscription.queue, _CLOSED, None)
        if self.tlog is not None:
            if self._owns_tlog:
                self.tlog.close()
            else:
                self.tlog.flush()
        # let transports finish closing
        await asyncio.sleep(0)

    async def __aenter__(self) -> MavlinkEndpoint:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


def _put_dropping_oldest(queue: asyncio.Queue[Any], item: Any, stats: EndpointStats | None) -> None:
    try:
        queue.put_nowait(item)
    except asyncio.QueueFull:
        with contextlib.suppress(asyncio.QueueEmpty):
            queue.get_nowait()
        if stats is not None:
            stats.dropped += 1
        with contextlib.suppress(asyncio.QueueFull):
            queue.put_nowait(item)


def _reset_parser(parser: Any) -> None:
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink_dialect.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


def _resolve_loopback(host: str) -> str:
    return "127.0.0.1" if host == "localhost" else host
