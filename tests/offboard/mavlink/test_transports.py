"""The transports under the endpoint: a TCP client that connects again, a serial port."""

from __future__ import annotations

import asyncio
import os
import termios
import tty
from typing import Any

from offboard.mavlink import MavlinkEndpoint, mavlink_dialect, new_mavlink

mav = mavlink_dialect


def _heartbeat() -> object:
    return mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)


async def _until(condition, timeout_s: float = 5.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not condition():
            await asyncio.sleep(0.01)


async def test_a_tcp_client_connects_again_when_its_server_comes_back():
    server = await MavlinkEndpoint.open("tcpin://127.0.0.1:0", source_system=1, source_component=1)
    port = server.local_address[1]
    client = await MavlinkEndpoint.open(f"tcp:127.0.0.1:{port}")
    back = None
    try:
        await _until(lambda: server.peers)
        await server.close()
        await _until(lambda: not client.has_peer)
        assert not client.send(_heartbeat())
        back = await MavlinkEndpoint.open(f"tcpin://127.0.0.1:{port}")
        await _until(lambda: client.has_peer)
        assert client.send(_heartbeat())
        await back.recv_match("HEARTBEAT", timeout_s=5)
    finally:
        await client.close()
        await server.close()
        if back is not None:
            await back.close()


async def test_a_serial_port_carries_frames_both_ways():
    controller, device = os.openpty()
    tty.setraw(controller)
    os.set_blocking(controller, False)
    endpoint = await MavlinkEndpoint.open(f"serial:{os.ttyname(device)}:57600")
    loop = asyncio.get_running_loop()
    parser = new_mavlink()
    written: list[Any] = []  # what the endpoint wrote to the port, parsed

    def readable() -> None:
        written.extend(parser.parse_buffer(os.read(controller, 4096)) or [])

    loop.add_reader(controller, readable)
    try:
        os.write(controller, _heartbeat().pack(new_mavlink(1, 1)))
        got = await endpoint.recv_match("HEARTBEAT", timeout_s=5)
        assert got.get_srcSystem() == 1
        assert endpoint.send(mav.MAVLink_system_time_message(5, 6))
        await _until(lambda: written)
        assert [m.get_type() for m in written] == ["SYSTEM_TIME"]
        assert written[0].time_boot_ms == 6
    finally:
        loop.remove_reader(controller)
        await endpoint.close()
        os.close(controller)
        os.close(device)


async def test_flow_control_in_the_url_reaches_the_serial_port():
    """``?flow=rtscts`` sets RTS/CTS on the port itself (the terminal's CRTSCTS flag)."""
    for url_tail, wanted in (("", False), ("?flow=rtscts", True)):
        controller, device = os.openpty()
        endpoint = await MavlinkEndpoint.open(f"serial:{os.ttyname(device)}:921600{url_tail}")
        try:
            port_flags = termios.tcgetattr(endpoint._link._port.fileno())[2]
            assert bool(port_flags & termios.CRTSCTS) is wanted
        finally:
            await endpoint.close()
            os.close(controller)
            os.close(device)
