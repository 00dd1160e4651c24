"""The link belongs to the vehicle: spoofed senders on other ports never steer it.

Real UDP sockets on loopback; every wait is for a message, never for a time.
"""

from __future__ import annotations

import asyncio
import socket

from offboard.autopilot import TelemetryDecoder, VehicleLink
from offboard.mavlink import MavlinkEndpoint, SigningConfig, mavlink_dialect, new_mavlink

mav = mavlink_dialect
KEY = bytes(range(32))


def _autopilot_heartbeat():
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


def _position(x: float):
    return mav.MAVLink_local_position_ned_message(1000, x, 0.0, -2.0, 0.0, 0.0, 0.0)


async def _companion(signing: SigningConfig | None = None):
    endpoint = await MavlinkEndpoint.open(
        "udpin:127.0.0.1:0", source_system=1, source_component=191, signing=signing
    )
    link = VehicleLink(endpoint, TelemetryDecoder(max_speed_mps=20.0))
    return endpoint, link


async def _vehicle(port: int, signing: SigningConfig | None = None):
    return await MavlinkEndpoint.open(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, signing=signing
    )


async def _settle(*endpoints, marker_from=None, marker_to=None) -> None:
    """Round trip one marker so every datagram sent before it has been handled."""
    if marker_from is None:
        await asyncio.sleep(0)
        return
    marker_from.send(mav.MAVLink_system_time_message(0, 4242))
    await marker_to.recv_match(
        "SYSTEM_TIME", timeout_s=5, condition=lambda m: m.time_boot_ms == 4242
    )


async def test_setpoints_and_commands_stay_with_the_vehicle_after_spoofed_heartbeats():
    endpoint, link = await _companion()
    port = endpoint.local_address[1]
    vehicle = await _vehicle(port)
    spoofer = await _vehicle(port)  # the same system and component, another port
    try:
        vehicle.send(_autopilot_heartbeat())
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), 5)
        assert endpoint.pinned_peer[1] == vehicle.local_address[1]
        for _ in range(10):  # in bursts a loopback socket buffer holds
            for _ in range(20):
                spoofer.send(_autopilot_heartbeat())
                spoofer.send(_position(50.0))
            await _settle(marker_from=vehicle, marker_to=endpoint)
        vehicle.send(_position(1.0))
        await endpoint.recv_match("LOCAL_POSITION_NED", timeout_s=5)
        # the spoofer's position never reached the decoder
        assert link.decoder.position.count == 1
        assert link.decoder._position_enu_m[1] == 1.0  # NED x -> ENU y
        assert link.foreign_frames == 400 and endpoint.stats.foreign == 400
        assert link.peer_changes == 0 and link.peer_changes_refused == 200
        # a command (and any setpoint) goes to the vehicle only
        spoofer_got = spoofer.subscribe("COMMAND_LONG")
        vehicle_got = vehicle.subscribe("COMMAND_LONG")
        task = asyncio.create_task(link.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3, retries=1))
        msg = await asyncio.wait_for(vehicle_got.get(), 5)
        vehicle.send(mav.MAVLink_command_ack_message(msg.command, mav.MAV_RESULT_ACCEPTED))
        assert (await task).ok
        # a marker sent explicitly to the spoofer arrives after anything sent before it
        spoofer_address = ("127.0.0.1", spoofer.local_address[1])
        endpoint.send(mav.MAVLink_system_time_message(0, 4242), peer=spoofer_address)
        await spoofer.recv_match("SYSTEM_TIME", timeout_s=5)
        assert spoofer_got.empty()
    finally:
        for ep in (spoofer, vehicle, endpoint):
            await ep.close()


async def test_peer_change_is_refused_in_the_air_and_allowed_on_the_ground_after_silence():
    endpoint, link = await _companion()
    link.peer_change_silence_s = 0.0  # the old address counts as silent at once
    port = endpoint.local_address[1]
    first = await _vehicle(port)
    moved = await _vehicle(port)
    events: list[str] = []
    link.add_listener(lambda part, msg: events.append(msg) if part == "link_event" else None)
    try:
        first.send(_autopilot_heartbeat())
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), 5)
        link.peer_change_allowed = False  # armed
        moved.send(_autopilot_heartbeat())
        await _settle(marker_from=first, marker_to=endpoint)
        assert endpoint.pinned_peer[1] == first.local_address[1]
        assert any("refused" in e and "in the air" in e for e in events)
        link.peer_change_allowed = True  # on the ground again
        moved.send(_autopilot_heartbeat())
        await _settle(marker_from=moved, marker_to=endpoint)
        assert endpoint.pinned_peer[1] == moved.local_address[1]
        assert link.peer_changes == 1
    finally:
        for ep in (moved, first, endpoint):
            await ep.close()


async def test_a_signed_frame_replayed_from_a_new_port_is_rejected():
    endpoint, link = await _companion(SigningConfig(KEY))
    port = endpoint.local_address[1]
    vehicle = await _vehicle(port, SigningConfig(KEY, link_id=1))
    captured: list[bytes] = []
    original_write = vehicle._fixed_peer.write

    def tap(frame: bytes) -> None:
        captured.append(bytes(frame))
        original_write(frame)

    vehicle._fixed_peer.write = tap
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.send(_autopilot_heartbeat())
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), 5)
        vehicle.send(_position(1.0))
        await endpoint.recv_match("LOCAL_POSITION_NED", timeout_s=5)
        received = endpoint.stats.received
        replayed = list(captured)
        for frame in replayed:  # the attacker replays both frames from its own port
            raw.sendto(frame, ("127.0.0.1", port))
        vehicle.send(_position(2.0))
        await endpoint.recv_match("LOCAL_POSITION_NED", timeout_s=5)
        assert endpoint.stats.received == received + 1  # only the fresh frame
        assert endpoint.stats.bad_signature == len(replayed) == 2
        assert endpoint.stats.foreign == 0
    finally:
        raw.close()
        for ep in (vehicle, endpoint):
            await ep.close()


async def test_a_forged_future_timestamp_cannot_lock_out_the_real_stream():
    endpoint, link = await _companion(SigningConfig(KEY))
    port = endpoint.local_address[1]
    vehicle = await _vehicle(port, SigningConfig(KEY, link_id=1))
    forger = new_mavlink(1, 1)
    forger.signing.secret_key = bytes(32)  # the wrong key
    forger.signing.link_id = 1
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = 2**47  # far in the future
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.send(_autopilot_heartbeat())
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), 5)
        raw.sendto(_position(9.0).pack(forger), ("127.0.0.1", port))
        vehicle.send(_position(3.0))
        got = await endpoint.recv_match("LOCAL_POSITION_NED", timeout_s=5)
        assert got.x == 3.0
    finally:
        raw.close()
        for ep in (vehicle, endpoint):
            await ep.close()
