"""The vehicle over real sockets: lockstep protocol, a flood of malformed datagrams,
a setpoint flood, two vehicles side by side, a TCP link."""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import random
import socket

import pytest

from offboard.mavlink import MavlinkEndpoint, new_mavlink
from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import FAST_PROFILE, free_tcp_port
from vehicle_mock.profile import LinkSettings, load_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle


async def _start(autopilot: str, *, speedup=4.0, lockstep=False, sysid=1, links=None):
    """A vehicle whose only link sends to a fresh listening client endpoint."""
    profile, _ = load_profile(FAST_PROFILE)
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    port = client.local_address[1]
    vehicle = MockVehicle(autopilot, profile, sysid=sysid, lockstep=lockstep)
    runner = VehicleRunner(vehicle, speedup=speedup, lockstep=lockstep)
    await runner.open_links(
        links or [LinkSettings(url=f"udpout://127.0.0.1:{port}", mode="onboard")]
    )
    task = asyncio.create_task(runner.run())
    return client, vehicle, runner, task


async def _stop(client, runner, task):
    runner.stop()
    await asyncio.wait_for(task, 5)
    await runner.close()
    await client.close()


def _command(client, command, *params, target=1):
    values = [*params] + [0.0] * (7 - len(params))
    client.send(mav.MAVLink_command_long_message(target, 1, command, 0, *values))


async def _ack(client, command):
    return await client.recv_match(
        "COMMAND_ACK", timeout_s=3, condition=lambda m: m.command == command
    )


async def _takeoff_px4(client, vehicle):
    await client.recv_match("HEARTBEAT", timeout_s=3)
    async with asyncio.timeout(30):
        async with asyncio.timeout(30):
            while not vehicle.ap.prearm_ok():
                await asyncio.sleep(0.05)
    _command(client, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert (await _ack(client, mav.MAV_CMD_COMPONENT_ARM_DISARM)).result == 0
    _command(client, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert (await _ack(client, mav.MAV_CMD_NAV_TAKEOFF)).result == 0
    await client.recv_match(
        "HEARTBEAT", timeout_s=10, condition=lambda m: m.custom_mode == 0x03040000
    )


def _setpoint(thrust=0.4, target=1, q=(1.0, 0.0, 0.0, 0.0)):
    return mav.MAVLink_set_attitude_target_message(0, target, 1, 7, list(q), 0, 0, 0, thrust)


async def test_lockstep_advances_one_period_per_setpoint_then_free_runs():
    client, _vehicle, runner, task = await _start("px4", speedup=1.0, lockstep=True)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=3)
        client.send(_setpoint())  # enter lockstep, then let the free-run output drain
        await asyncio.sleep(0.05)
        stamps = []
        for _ in range(30):
            queue = client.subscribe("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")
            client.send(_setpoint())
            got = {}
            while len(got) < 3:
                msg = await asyncio.wait_for(queue.get(), 2)
                got[msg.get_type()] = msg.time_boot_ms
            client.unsubscribe(queue)
            assert len(set(got.values())) == 1  # one period, one stamp
            stamps.append(got["LOCAL_POSITION_NED"])
        steps = {b - a for a, b in itertools.pairwise(stamps)}
        assert steps == {10}  # exactly one 10 ms period per setpoint
        # a position target steps the lockstep too (an autopilot-cascade client)
        position_target = mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
        )
        client.send(position_target)
        after = await client.recv_match(
            "LOCAL_POSITION_NED", timeout_s=2, condition=lambda m: m.time_boot_ms > stamps[-1]
        )
        assert after.time_boot_ms == stamps[-1] + 10
        stamps.append(after.time_boot_ms)
        # no setpoint: after 200 ms (wall) it free-runs on its own
        later = await client.recv_match(
            "LOCAL_POSITION_NED",
            timeout_s=10,
            condition=lambda m: m.time_boot_ms > stamps[-1] + 300,
        )
        assert later.time_boot_ms > stamps[-1] + 300
        assert runner.lockstep_periods >= 30
    finally:
        await _stop(client, runner, task)


DATAGRAMS = 15_000


@pytest.mark.slow
async def test_fifteen_thousand_malformed_datagrams_do_not_stop_the_vehicle():
    # each of the 320 malformed kinds about fifty times over; the MAVLink parser
    # is property-tested on its own (tests/offboard/faults/test_inputs.py); this is the
    # flying vehicle
    client, vehicle, runner, task = await _start("px4", speedup=4.0)
    try:
        await _takeoff_px4(client, vehicle)
        target = client.last_peer
        good = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(new_mavlink(255, 190))
        frames = [
            mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9),
            mav.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
        ]
        packed = [f.pack(new_mavlink(255, 190)) for f in frames]
        rng = random.Random(1)
        kinds = []
        for _ in range(64):
            kinds.append(os.urandom(rng.randint(1, 280)))  # random bytes
            kinds.append(good[: rng.randint(1, len(good) - 1)])  # truncated
            bad = bytearray(rng.choice(packed))
            bad[rng.randint(10, len(bad) - 3)] ^= 0xFF  # bad CRC (or corrupted payload)
            kinds.append(bytes(bad))
            unknown = bytearray(good)
            unknown[7:10] = bytes([0xAB, 0xCD, 0x00])  # an id nobody knows
            kinds.append(bytes(unknown))
            huge = bytearray(b"\xfd\xff\x00" + os.urandom(20))  # claims 255 bytes
            kinds.append(bytes(huge))
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 0
        heights = []
        link_stats = vehicle.links[0].endpoint.stats
        start = link_stats.datagrams
        while sent < DATAGRAMS:
            # batches, and wait for the vehicle to drain them so the kernel drops none
            # (a socket buffer holds only a few hundred small datagrams)
            for _ in range(100):
                raw.sendto(kinds[sent % len(kinds)], target)
                sent += 1
            for _ in range(100):
                if link_stats.datagrams - start >= sent - 20:
                    break
                await asyncio.sleep(0.0005)
            heights.append(vehicle.plant.state.position_enu_m[2] - vehicle.ap.ground_z_m)
        raw.close()
        await asyncio.sleep(0.3)
        assert sent >= DATAGRAMS
        received = link_stats.datagrams - start
        assert received >= 0.98 * sent
        assert link_stats.malformed >= received - 1000  # heartbeats from the client
        assert link_stats.bad_crc > 0 and link_stats.truncated > 0 and link_stats.unknown_id > 0
        # it kept flying, in Hold, with the same physics
        assert vehicle.ap.custom_mode == 0x03040000 and vehicle.ap.armed
        assert min(heights) > 2.0 and max(heights) < 3.0
        assert vehicle.stats.handler_errors == 0
        beat = await client.recv_match("HEARTBEAT", timeout_s=3)
        assert beat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        await _stop(client, runner, task)


@pytest.mark.slow
async def test_setpoint_flood_with_bad_values_keeps_real_time():
    client, vehicle, runner, task = await _start("px4", speedup=1.0)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=3)
        bad = [
            _setpoint(thrust=math.nan),
            _setpoint(q=(math.nan, 0, 0, 0)),
            _setpoint(q=(0.0, 0.0, 0.0, 0.0)),
            _setpoint(target=42),
            _setpoint(thrust=0.3),
        ]
        for i in range(20_000):
            client.send(bad[i % len(bad)])
            if i % 100 == 99:
                for _ in range(100):
                    handled = vehicle.stats.setpoints_received + vehicle.stats.foreign_target
                    if handled >= i - 20:
                        break
                    await asyncio.sleep(0.0005)
        await asyncio.sleep(0.3)
        rejected = vehicle.ap.counters.rejected
        assert rejected["attitude_target_nan_thrust"] > 1000
        assert rejected["attitude_target_bad_quaternion"] > 2000
        assert vehicle.stats.foreign_target > 1000
        assert not vehicle.ap.armed  # nothing in the flood armed it
        # the physics did not stall: fresh, advancing telemetry keeps coming
        first = await client.recv_match("LOCAL_POSITION_NED", timeout_s=5)
        later = await client.recv_match(
            "LOCAL_POSITION_NED",
            timeout_s=5,
            condition=lambda m: m.time_boot_ms > first.time_boot_ms + 200,
        )
        assert later.time_boot_ms > first.time_boot_ms
    finally:
        await _stop(client, runner, task)


async def test_two_vehicles_side_by_side_on_one_gcs_port():
    gcs = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    port = gcs.local_address[1]
    profile, _ = load_profile(FAST_PROFILE)
    runners, tasks = [], []
    for sysid, kind in ((1, "px4"), (2, "ardupilot")):
        vehicle = MockVehicle(kind, profile, sysid=sysid)
        runner = VehicleRunner(vehicle, speedup=2.0)
        await runner.open_links([LinkSettings(url=f"udpout://127.0.0.1:{port}")])
        runners.append(runner)
        tasks.append(asyncio.create_task(runner.run()))
    try:
        seen = {}
        while len(seen) < 2:
            beat = await gcs.recv_match("HEARTBEAT", timeout_s=3)
            seen[beat.get_srcSystem()] = beat.autopilot
        assert seen == {1: mav.MAV_AUTOPILOT_PX4, 2: mav.MAV_AUTOPILOT_ARDUPILOTMEGA}
        # a command for system 2 reaches only system 2
        for peer in gcs.peers:
            gcs.send(mav.MAVLink_command_long_message(2, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0), peer=peer)
        ack = await gcs.recv_match("COMMAND_ACK", timeout_s=3)
        assert ack.get_srcSystem() == 2 and ack.result == 0
        assert runners[0].vehicle.stats.foreign_target == 1
        assert runners[1].vehicle.ap.mode.name == "GUIDED"
    finally:
        for runner, task in zip(runners, tasks, strict=True):
            runner.stop()
            await task
            await runner.close()
        await gcs.close()


async def test_tcp_server_link_like_ardupilot_serial0():
    port = free_tcp_port()
    client_dummy = None
    profile, _ = load_profile(FAST_PROFILE)
    vehicle = MockVehicle("ardupilot", profile)
    runner = VehicleRunner(vehicle, speedup=2.0)
    await runner.open_links([LinkSettings(url=f"tcpin://127.0.0.1:{port}")])
    task = asyncio.create_task(runner.run())
    try:
        client_dummy = await MavlinkEndpoint.open(f"tcpout://127.0.0.1:{port}")
        beat = await client_dummy.recv_match("HEARTBEAT", timeout_s=3)
        assert beat.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        client_dummy.send(mav.MAVLink_request_data_stream_message(1, 1, 0, 10, 1))
        attitude = await client_dummy.recv_match("ATTITUDE", timeout_s=3)
        assert abs(attitude.roll) < 0.05
    finally:
        runner.stop()
        await task
        await runner.close()
        if client_dummy is not None:
            await client_dummy.close()


async def test_signed_links_reject_unsigned_commands():
    from offboard.mavlink import SigningConfig

    key = bytes(range(1, 33))
    profile, _ = load_profile(FAST_PROFILE)
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0", signing=SigningConfig(key, link_id=1))
    intruder = None
    vehicle = MockVehicle("px4", profile)
    runner = VehicleRunner(vehicle, speedup=2.0, signing=SigningConfig(key))
    await runner.open_links([LinkSettings(url=f"udpout://127.0.0.1:{client.local_address[1]}")])
    task = asyncio.create_task(runner.run())
    try:
        beat = await client.recv_match("HEARTBEAT", timeout_s=3)
        assert beat._signed  # the vehicle signs what it sends
        async with asyncio.timeout(30):
            while not vehicle.ap.prearm_ok():
                await asyncio.sleep(0.05)
        vehicle_port = client.last_peer[1]
        intruder = await MavlinkEndpoint.open(f"udpout://127.0.0.1:{vehicle_port}")
        _command(intruder, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await asyncio.sleep(0.2)
        assert not vehicle.ap.armed
        assert vehicle.links[0].endpoint.stats.bad_signature >= 1
        _command(client, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert (await _ack(client, mav.MAV_CMD_COMPONENT_ARM_DISARM)).result == 0
        assert vehicle.ap.armed
    finally:
        if intruder is not None:
            await intruder.close()
        await _stop(client, runner, task)


async def test_forwarding_links_route_a_companions_messages_to_the_ground_station():
    """SITL routes between its links: what the companion sends reaches the GCS link
    with the companion's identity; what is addressed to the vehicle stays there."""
    gcs = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    gcs_port = gcs.local_address[1]
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0", source_system=1, source_component=191)
    companion_port = client.local_address[1]
    links = [
        LinkSettings(url=f"udpout://127.0.0.1:{companion_port}", mode="onboard", forward=True),
        LinkSettings(url=f"udpout://127.0.0.1:{gcs_port}", forward=True),
    ]
    profile, _ = load_profile(FAST_PROFILE)
    vehicle = MockVehicle("ardupilot", profile, lockstep=False)
    runner = VehicleRunner(vehicle, speedup=4.0)
    await runner.open_links(links)
    task = asyncio.create_task(runner.run())
    texts = gcs.subscribe("STATUSTEXT")
    commands = gcs.subscribe("COMMAND_LONG")
    try:
        await client.recv_match("HEARTBEAT", timeout_s=3)
        client.send(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_INFO, b"offboard: hi", 0, 0))
        _command(client, mav.MAV_CMD_REQUEST_MESSAGE, 148)  # to the vehicle
        routed = await asyncio.wait_for(texts.get(), 3.0)
        while routed.get_srcComponent() != 191:  # the vehicle's own texts come too
            routed = await asyncio.wait_for(texts.get(), 3.0)
        await asyncio.sleep(0.3)
        commands_routed = commands.qsize()
    finally:
        await _stop(client, runner, task)
        await gcs.close()
    assert routed.text == "offboard: hi"
    assert routed.get_srcSystem() == 1
    assert commands_routed == 0  # addressed to the vehicle: answered, not routed
    assert vehicle.stats.forwarded >= 1
