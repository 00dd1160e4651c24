"""MAVLink 2 signing on pymavlink's state: outgoing timestamps, the shared check, the policy."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from offboard.mavlink import SigningConfig, mavlink_dialect, new_mavlink, signing_timestamp_now
from offboard.mavlink.signing import share_receive_state

mav = mavlink_dialect
KEY = bytes(range(32))


def _signed_packer(key: bytes = KEY, link_id: int = 1) -> Any:
    packer = new_mavlink(1, 1)
    SigningConfig(key, link_id=link_id).configure_packer(packer)
    return packer


def _parser(config: SigningConfig, state: Any = None) -> Any:
    parser = new_mavlink()
    share_receive_state(parser, state if state is not None else config.new_receive_state())
    return parser


def _frame(packer: Any, value: int = 1) -> bytes:
    frame: bytes = mav.MAVLink_system_time_message(value, value).pack(packer)
    return frame


def _parse(parser, frame: bytes):
    messages = parser.parse_buffer(frame) or []
    assert len(messages) == 1
    return messages[0]


def test_a_bad_key_or_link_id_is_refused():
    with pytest.raises(ValueError, match="32 bytes"):
        SigningConfig(bytes(31))
    with pytest.raises(ValueError, match=r"0\.\.255"):
        SigningConfig(KEY, link_id=256)


def test_outgoing_timestamps_start_now_and_grow_with_every_frame():
    before = signing_timestamp_now()
    packer = _signed_packer()
    first = packer.signing.timestamp
    _frame(packer)
    _frame(packer)
    assert first >= before
    assert packer.signing.timestamp == first + 2


def test_a_signed_frame_is_accepted_once_and_its_replay_rejected():
    parser = _parser(SigningConfig(KEY))
    frame = _frame(_signed_packer())
    assert _parse(parser, frame)._signed
    replay = _parse(parser, frame)
    assert replay.get_type() == "BAD_DATA" and "signature" in replay.reason


def test_parsers_sharing_one_state_reject_each_others_replays():
    config = SigningConfig(KEY)
    state = config.new_receive_state()
    first, second = _parser(config, state), _parser(config, state)
    frame = _frame(_signed_packer())
    assert _parse(first, frame).get_type() == "SYSTEM_TIME"
    assert _parse(second, frame).get_type() == "BAD_DATA"


def test_a_forged_future_timestamp_leaves_the_stream_timestamp_alone():
    parser = _parser(SigningConfig(KEY))
    forger = _signed_packer(key=bytes(32))
    forger.signing.timestamp = 2**47
    assert _parse(parser, _frame(forger)).get_type() == "BAD_DATA"
    assert parser.signing.stream_timestamps == {}
    assert _parse(parser, _frame(_signed_packer())).get_type() == "SYSTEM_TIME"


def test_a_new_stream_more_than_a_minute_old_is_rejected():
    parser = _parser(SigningConfig(KEY))
    late = _signed_packer()
    late.signing.timestamp -= 61 * 100_000
    assert _parse(parser, _frame(late)).get_type() == "BAD_DATA"


@pytest.mark.parametrize(
    ("accept_unsigned", "accepted"),
    [
        (False, set()),
        (True, {"SYSTEM_TIME", "HEARTBEAT"}),
        (lambda msg_id: msg_id == 0, {"HEARTBEAT"}),
    ],
)
def test_unsigned_frames_follow_the_policy(accept_unsigned, accepted):
    parser = _parser(SigningConfig(KEY, accept_unsigned=accept_unsigned))
    unsigned = new_mavlink(1, 1)
    frames = [
        _frame(unsigned),
        mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(unsigned),
    ]
    types = {_parse(parser, frame).get_type() for frame in frames}
    assert types - {"BAD_DATA"} == accepted


async def test_a_signing_endpoint_counts_the_unsigned_frames_it_drops_by_system():
    """What the refusal at connect time reports: an autopilot heard, but not signing."""
    from offboard.mavlink import MavlinkEndpoint

    listener = await MavlinkEndpoint.open(
        "udpin://127.0.0.1:0", signing=SigningConfig(KEY, accept_unsigned=False)
    )
    port = listener.local_address[1]
    unsigned = await MavlinkEndpoint.open(
        f"udpout://127.0.0.1:{port}", source_system=1, source_component=1
    )
    signed = await MavlinkEndpoint.open(
        f"udpout://127.0.0.1:{port}",
        source_system=7,
        source_component=1,
        signing=SigningConfig(bytes(32), link_id=1),  # signed, with another key
    )
    heartbeat = mav.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    try:
        for _ in range(3):
            unsigned.send(heartbeat)
            signed.send(heartbeat)
        async with asyncio.timeout(5.0):
            while listener.stats.bad_signature < 6:
                await asyncio.sleep(0.01)
        assert listener.stats.unsigned_rejected == {1: 3}  # the badly signed are not unsigned
        assert listener.stats.received == 0
    finally:
        for endpoint in (listener, unsigned, signed):
            await endpoint.close()


async def test_an_endpoint_signs_from_the_newest_timestamp_it_heard():
    """A peer whose signing clock runs ahead (ArduPilot after a reboot with a stored
    timestamp, or with a GPS time) rejects a stream more than a minute behind it: our
    frames must follow its clock, and a peer that signs with it takes them."""
    from offboard.mavlink import MavlinkEndpoint

    ahead_ticks = 120 * 100_000  # two minutes ahead of our clock
    ours = await MavlinkEndpoint.open("udpin://127.0.0.1:0", signing=SigningConfig(KEY))
    port = ours.local_address[1]
    theirs = await MavlinkEndpoint.open(
        f"udpout://127.0.0.1:{port}", source_system=1, source_component=1,
        signing=SigningConfig(KEY, link_id=2),
    )  # fmt: skip
    theirs.mav.signing.timestamp += ahead_ticks
    theirs._rx_signing = None  # its parser is made at the first reply with its own clock
    try:
        theirs.send(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))
        await ours.recv_match("HEARTBEAT", timeout_s=5.0)
        sent = ours.mav.signing.timestamp
        assert sent >= signing_timestamp_now() + ahead_ticks - 100_000
        # their receiving side, at their clock, takes what we sign now
        state = SigningConfig(KEY).new_receive_state()
        state.timestamp = theirs.mav.signing.timestamp
        parser = _parser(SigningConfig(KEY), state)
        frame = mav.MAVLink_system_time_message(1, 1).pack(ours.mav)
        assert _parse(parser, frame).get_type() == "SYSTEM_TIME"
    finally:
        await ours.close()
        await theirs.close()
