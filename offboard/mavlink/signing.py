"""MAVLink 2 message signing, on pymavlink's own signing state.

pymavlink does most of it: ``MAVLink.signing`` (a ``MAVLinkSigning``) holds the
``secret_key``, ``link_id`` and ``timestamp``; ``msg.pack`` signs outgoing
frames when ``sign_outgoing`` is set (each one a tick later than the last, so
our timestamps are monotonic); the parser applies ``allow_unsigned_callback``
and turns every rejected frame into a BAD_DATA "Invalid signature" message,
which the endpoint counts in ``stats.bad_signature`` (and the unsigned ones, by
source system, in ``stats.unsigned_rejected``: an autopilot that does not sign).

Two parts are ours. Every peer's parser shares one signing state (pymavlink
keeps one per parser), so replay protection holds per link and key: a frame
replayed from a new source port meets the same stream timestamps. And the
check itself, see :func:`check_signature`.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.mavlink.dialect import mavlink_dialect

# MAVLink signing timestamps count 10 us ticks since 2015-01-01 00:00:00 UTC.
_SIGNING_EPOCH_UNIX_S = 1420070400
# MAVLink 2 signing spec: a new stream is accepted up to one minute behind our clock
_NEW_STREAM_WINDOW_TICKS = 60 * 100_000
# link id (1) + timestamp (6) + signature (6)
_SIGNATURE_BLOCK_BYTES = 13


def signing_timestamp_now() -> int:
    # pymavlink computes this only inside ``mavutil.mavfile.setup_signing``, a method of
    # its own connection classes, which our links do not use
    return int((time.time() - _SIGNING_EPOCH_UNIX_S) * 100_000)


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 message signing.

    ``secret_key`` 32 bytes shared with the other side; ``link_id`` tags our
    outgoing stream; ``accept_unsigned`` decides about unsigned (or badly
    signed) incoming messages: False rejects all, True accepts all, or a
    callable ``(msg_id) -> bool`` (e.g. accept only RADIO_STATUS, as
    ArduPilot does).
    """

    secret_key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    accept_unsigned: bool | Callable[[int], bool] = False

    def __post_init__(self) -> None:
        if len(self.secret_key) != 32:
            raise ValueError(f"signing secret_key must be 32 bytes, got {len(self.secret_key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {self.link_id}")

    def configure_packer(self, packer: Any) -> None:
        """Sign what ``packer`` (a pymavlink ``MAVLink``) packs, from the current time on."""
        self._configure(packer.signing, outgoing=True)

    def new_receive_state(self) -> Any:
        """A pymavlink signing state for the parsers of one link (:func:`share_receive_state`)."""
        state = mavlink_dialect.MAVLinkSigning()
        self._configure(state, outgoing=False)
        return state

    def _configure(self, state: Any, outgoing: bool) -> None:
        state.secret_key = self.secret_key
        state.link_id = self.link_id
        state.timestamp = max(state.timestamp, signing_timestamp_now())
        state.sign_outgoing = self.sign_outgoing and outgoing
        policy = self.accept_unsigned
        if policy is True:
            state.allow_unsigned_callback = lambda _mav, _msg_id: True
        elif policy is False:
            state.allow_unsigned_callback = None
        else:
            state.allow_unsigned_callback = lambda _mav, msg_id: bool(policy(msg_id))


def share_receive_state(parser: Any, state: Any) -> None:
    """Let ``parser`` verify incoming frames against ``state``, shared with the link's others."""
    parser.signing = state
    parser.check_signature = lambda buf, sys_id, comp_id: check_signature(
        parser, buf, sys_id, comp_id
    )


def unsigned_frame_source(frame: bytes | bytearray) -> int | None:
    """The source system of an unsigned frame (MAVLink 1, or 2 without the signed flag);
    None for a signed (or too short) one."""
    if len(frame) >= 6 and frame[0] == mavlink_dialect.PROTOCOL_MARKER_V1:
        return int(frame[3])
    v2 = len(frame) >= 10 and frame[0] == mavlink_dialect.PROTOCOL_MARKER_V2
    if v2 and not frame[2] & mavlink_dialect.MAVLINK_IFLAG_SIGNED:
        return int(frame[5])
    return None


def check_signature(parser: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's check, with the stream timestamp moved only by a valid signature.

    pymavlink's ``MAVLink.check_signature`` records a frame's timestamp for its
    stream before it compares the signature, so one forged frame with a future
    timestamp would lock the real stream out; this one records it only once
    the signature checked out, and compares the digests in constant time.
    """
    signing = parser.signing
    if signing.secret_key is None or len(msgbuf) < _SIGNATURE_BLOCK_BYTES:
        return False
    link_id = msgbuf[-_SIGNATURE_BLOCK_BYTES]
    tlow, thigh = parser.mav_sign_unpacker.unpack(bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    stream_key = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream_key)
    if last is not None:
        if timestamp <= last:
            return False  # a replay, or an old frame
    elif timestamp + _NEW_STREAM_WINDOW_TICKS < signing.timestamp:
        return False  # a new stream more than a minute behind our clock
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    signing.stream_timestamps[stream_key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True
