"""The asyncio wire layer: URLs, UDP/TCP transports, peers, malformed input, signing, tlog."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from offboard.mavlink import (
    ConnectionSpec,
    MavlinkEndpoint,
    SigningConfig,
    TlogWriter,
    mavlink_dialect,
    new_mavlink,
    parse_connection_url,
    read_tlog,
)

mav = mavlink_dialect


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udp:0.0.0.0:14550", ConnectionSpec("udpin", "0.0.0.0", 14550)),
        ("udpin:127.0.0.1:14540", ConnectionSpec("udpin", "127.0.0.1", 14540)),
        ("udpout:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcpout", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", ConnectionSpec("tcpin", "0.0.0.0", 5760)),
        ("udpin://0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
        ("udp://0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
        ("udpout://10.0.0.2:14550", ConnectionSpec("udpout", "10.0.0.2", 14550)),
        ("tcpin://0.0.0.0:5760", ConnectionSpec("tcpin", "0.0.0.0", 5760)),
        ("tcpout://127.0.0.1:5760", ConnectionSpec("tcpout", "127.0.0.1", 5760)),
        (
            "serial:///dev/ttyACM0:921600",
            ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600),
        ),
        ("serial:/dev/ttyUSB1:57600", ConnectionSpec("serial", device="/dev/ttyUSB1", baud=57600)),
        # MAVProxy's spelling (--master=/dev/ttyACM0,921600)
        ("/dev/ttyACM0,921600", ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600)),
        (
            "serial:///dev/ttyTHS1:921600?flow=rtscts",
            ConnectionSpec("serial", device="/dev/ttyTHS1", baud=921600, rtscts=True),
        ),
        (
            "/dev/ttyACM0,115200?flow=none",
            ConnectionSpec("serial", device="/dev/ttyACM0", baud=115200, rtscts=False),
        ),
    ],
)
def test_parse_connection_url(url, expected):
    assert parse_connection_url(url) == expected


def test_flow_control_survives_the_canonical_spelling():
    spec = parse_connection_url("/dev/ttyUSB0,921600?flow=rtscts")
    assert spec.url == "serial:///dev/ttyUSB0:921600?flow=rtscts"
    assert parse_connection_url(spec.url) == spec


@pytest.mark.parametrize("url", ["serial:/dev/ttyUSB1", "serial:///dev/ttyTHS1", "/dev/ttyACM0"])
def test_a_serial_url_without_a_baud_rate_says_how_to_give_it(url):
    with pytest.raises(ValueError) as raised:
        parse_connection_url(url)
    message = str(raised.value)
    assert f"serial connection url {url!r} has no baud rate" in message
    device = url.removeprefix("serial:").removeprefix("//")
    assert f"serial://{device}:921600" in message and f"{device},921600" in message


@pytest.mark.parametrize(
    "url",
    [
        "",
        "14540",
        "udpin://:14540",
        "udpin://0.0.0.0",
        "bogus://1.2.3.4:5",
        "udpout:1.2.3.4:x",
        "udpin:0.0.0.0:70000",
        "udpout://127.0.0.1:0",
        "serial:///dev/ttyS0:fast",
        "serial://",
        "serial:///dev/ttyS0:57600?flow=xonxoff",
        "/dev/ttyS0,57600?parity=even",
    ],
)
def test_bad_url_raises_clear_value_error(url):
    with pytest.raises(ValueError, match="connection url"):
        parse_connection_url(url)


def _heartbeat():
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


async def _pair():
    server = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.local_address[1]
    client = await MavlinkEndpoint.open(f"udpout://127.0.0.1:{port}")
    return server, client


async def test_udp_roundtrip_and_reply_to_last_peer():
    server, client = await _pair()
    try:
        assert not server.send(_heartbeat())  # nobody heard yet
        assert server.stats.send_failures == 1
        client.send(_heartbeat())
        got = await server.recv_match("HEARTBEAT", timeout_s=2)
        assert got.get_srcSystem() == 255 and got.type == mav.MAV_TYPE_GCS
        assert server.last_peer[1] == client.local_address[1]
        # the reply reaches the client
        reply = mav.MAVLink_system_time_message(123, 456)
        assert server.send(reply)
        back = await client.recv_match("SYSTEM_TIME", timeout_s=2)
        assert back.time_boot_ms == 456 and back.get_srcSystem() == 1
        assert server.stats.received == 1 and client.stats.received == 1
    finally:
        await client.close()
        await server.close()


async def test_udpin_serves_several_peers():
    server = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.local_address[1]
    clients = [await MavlinkEndpoint.open(f"udpout:127.0.0.1:{port}") for _ in range(3)]
    try:
        for client in clients:
            client.send(_heartbeat())
            await server.recv_match("HEARTBEAT", timeout_s=2)
        assert len(server.peers) == 3
        queues = [client.subscribe("SYSTEM_TIME") for client in clients]
        assert server.send_all(mav.MAVLink_system_time_message(1, 99)) == 3
        for queue in queues:
            msg = await asyncio.wait_for(queue.get(), 2)
            assert msg.time_boot_ms == 99
    finally:
        for client in clients:
            await client.close()
        await server.close()


async def test_malformed_input_is_counted_and_link_survives():
    server, client = await _pair()
    port = server.local_address[1]
    good = _heartbeat().pack(new_mavlink(255, 190))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x55
    unknown = bytearray(mav.MAVLink_system_time_message(1, 2).pack(new_mavlink(9, 9)))
    unknown[7] = 0xEE  # msg id low byte -> an id this dialect does not know
    unknown[8] = 0xEE
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        datagrams = [bytes(bad_crc), good[:7], bytes(unknown), os.urandom(40), b"\xfd", b""]
        for datagram in datagrams:
            raw.sendto(datagram, ("127.0.0.1", port))
        raw.sendto(good, ("127.0.0.1", port))
        await server.recv_match("HEARTBEAT", timeout_s=2)
        stats = server.stats
        assert stats.bad_crc >= 1
        assert stats.truncated >= 1
        assert stats.unknown_id == 1
        assert stats.received == 1  # only the valid heartbeat was delivered
        # the peer that sent only garbage plus one good frame is the reply target now
        assert server.send(mav.MAVLink_system_time_message(1, 2))
    finally:
        raw.close()
        await client.close()
        await server.close()


async def test_frames_of_unknown_ids_are_not_counted_as_lost():
    """PX4 streams ids our dialect lacks (ESC_INFO, ESC_STATUS, ...): they took sequence
    numbers but are not lost; a frame really missing still is."""
    server = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.local_address[1]
    vehicle = new_mavlink(9, 1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    try:

        def frame(seq_skip: int = 0, unknown: bool = False) -> bytes:
            vehicle.seq = (vehicle.seq + 1 + seq_skip) % 256  # pack() leaves seq alone
            data = bytearray(mav.MAVLink_system_time_message(1, 2).pack(vehicle))
            if unknown:
                data[7] = data[8] = 0xEE
            return bytes(data)

        raw.sendto(_heartbeat().pack(vehicle), ("127.0.0.1", port))
        await server.recv_match("HEARTBEAT", timeout_s=2)
        assert server.pin_peer(raw.getsockname())
        queue = server.subscribe("SYSTEM_TIME", maxsize=8)
        for datagram in [frame(), frame(unknown=True), frame(unknown=True), frame()]:
            raw.sendto(datagram, ("127.0.0.1", port))
        raw.sendto(frame(seq_skip=1), ("127.0.0.1", port))  # one frame really lost
        for _ in range(3):
            await asyncio.wait_for(queue.get(), 2)
        assert server.stats.unknown_id == 2
        assert server.stats.sequence_lost == 1
    finally:
        raw.close()
        await server.close()


async def test_queue_subscription_and_async_iterator():
    server, client = await _pair()
    try:
        queue = server.subscribe("SYSTEM_TIME", maxsize=2)
        for i in range(5):
            client.send(mav.MAVLink_system_time_message(i, i))
        received = []

        async def collect():
            async for msg in server.messages("SYSTEM_TIME"):
                received.append(msg.time_boot_ms)
                if len(received) == 5:
                    return

        await asyncio.wait_for(collect(), 2)
        assert received == [0, 1, 2, 3, 4]
        # the bounded queue kept the newest two and counted the drops
        assert [queue.get_nowait().time_boot_ms for _ in range(2)] == [3, 4]
        assert server.stats.dropped == 3
    finally:
        await client.close()
        await server.close()


async def test_tcp_server_and_client():
    server = await MavlinkEndpoint.open("tcpin://127.0.0.1:0", source_system=1, source_component=1)
    port = server.local_address[1]
    client = await MavlinkEndpoint.open(f"tcp:127.0.0.1:{port}")
    try:
        # a stream may split frames anywhere: send one frame in two writes
        frame = _heartbeat().pack(new_mavlink(255, 190))
        client.send_bytes(frame[:5])
        await asyncio.sleep(0.05)
        client.send_bytes(frame[5:])
        await server.recv_match("HEARTBEAT", timeout_s=2)
        server.send(mav.MAVLink_system_time_message(5, 6))
        assert (await client.recv_match("SYSTEM_TIME", timeout_s=2)).time_boot_ms == 6
        # closing the server drops its connections: the client notices
        await server.close()
        for _ in range(100):
            if not client.has_peer:
                break
            await asyncio.sleep(0.01)
        assert not client.has_peer
    finally:
        await client.close()
        await server.close()


async def test_signing_accepts_signed_and_rejects_unsigned_and_wrong_key():
    key = bytes(range(32))
    server = await MavlinkEndpoint.open(
        "udpin:127.0.0.1:0", source_system=1, source_component=1, signing=SigningConfig(key)
    )
    port = server.local_address[1]
    signed = await MavlinkEndpoint.open(
        f"udpout:127.0.0.1:{port}", signing=SigningConfig(key, link_id=3)
    )
    unsigned = await MavlinkEndpoint.open(f"udpout:127.0.0.1:{port}")
    wrong = await MavlinkEndpoint.open(
        f"udpout:127.0.0.1:{port}", signing=SigningConfig(bytes(32), link_id=4)
    )
    try:
        unsigned.send(mav.MAVLink_system_time_message(1, 1))
        wrong.send(mav.MAVLink_system_time_message(2, 2))
        signed.send(mav.MAVLink_system_time_message(3, 3))
        msg = await server.recv_match("SYSTEM_TIME", timeout_s=2)
        assert msg.time_boot_ms == 3 and msg._signed
        await asyncio.sleep(0.05)
        assert server.stats.received == 1
        assert server.stats.bad_signature == 2
        # the server signs its replies and the signed client verifies them
        server.send(mav.MAVLink_system_time_message(4, 4))
        reply = await signed.recv_match("SYSTEM_TIME", timeout_s=2)
        assert reply._signed
    finally:
        for endpoint in (signed, unsigned, wrong, server):
            await endpoint.close()


async def test_tlog_records_both_directions(tmp_path):
    path = tmp_path / "flight.tlog"
    tlog = TlogWriter(path)
    server = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=1)
    client = await MavlinkEndpoint.open(f"udpout:127.0.0.1:{server.local_address[1]}", tlog=tlog)
    try:
        client.send(_heartbeat())
        await server.recv_match("HEARTBEAT", timeout_s=2)
        server.send(mav.MAVLink_system_time_message(7, 8))
        await client.recv_match("SYSTEM_TIME", timeout_s=2)
    finally:
        await client.close()
        await server.close()
        tlog.close()
    records = list(read_tlog(path))
    assert [m.get_type() for _, m in records] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert records[0][0] <= records[1][0]
    # pymavlink's own tlog reader agrees
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    first = log.recv_match(blocking=False)
    assert first is not None and first.get_type() == "HEARTBEAT"


async def test_serial_link_over_a_pty():
    master, slave = os.openpty()
    name = os.ttyname(slave)
    endpoint = await MavlinkEndpoint.open(f"serial://{name}:115200", source_system=1)
    try:
        frame = _heartbeat().pack(new_mavlink(255, 190))
        os.write(master, frame[:4])
        await asyncio.sleep(0.02)
        os.write(master, frame[4:])  # a serial stream splits frames anywhere
        beat = await endpoint.recv_match("HEARTBEAT", timeout_s=2)
        assert beat.get_srcSystem() == 255
        assert endpoint.send(mav.MAVLink_system_time_message(1, 2))
        await asyncio.sleep(0.05)
        (parsed,) = new_mavlink().parse_buffer(os.read(master, 1024))
        assert parsed.get_type() == "SYSTEM_TIME" and parsed.get_srcSystem() == 1
    finally:
        await endpoint.close()
        os.close(master)
        os.close(slave)
