"""MAVSDK-Python 4.x (native API) flies the PX4 personality as it would PX4 SITL."""

from __future__ import annotations

import asyncio

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from tests.vehicle_mock.conftest import FAST_PROFILE, free_udp_port  # noqa: E402
from vehicle_mock.profile import LinkSettings, load_profile  # noqa: E402
from vehicle_mock.runner import VehicleRunner  # noqa: E402
from vehicle_mock.vehicle import MockVehicle  # noqa: E402

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier


async def _first(stream, condition=lambda _: True, timeout_s: float = 5.0):
    async def pick():
        async for item in stream:
            if condition(item):
                return item
        return None

    return await asyncio.wait_for(pick(), timeout_s)


async def test_mavsdk_connects_reads_telemetry_arms_and_flies_offboard_attitude():
    port = free_udp_port()
    profile, _ = load_profile(FAST_PROFILE)
    vehicle = MockVehicle("px4", profile)
    runner = VehicleRunner(vehicle, speedup=2.0)
    # PX4 SITL's API link: the vehicle sends to the port MAVSDK listens on
    await runner.open_links([LinkSettings(url=f"udpout://127.0.0.1:{port}", mode="onboard")])
    task = asyncio.create_task(runner.run())
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await drone.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await drone.first_autopilot(5.0)
        assert system is not None
        telemetry, action, offboard = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
        )

        position = await _first(telemetry.subscribe_position())
        assert position.latitude_deg == pytest.approx(47.397742, abs=1e-5)
        assert position.relative_altitude_m == pytest.approx(0.0, abs=0.1)
        attitude = await _first(telemetry.subscribe_attitude_euler())
        assert abs(attitude.roll_deg) < 1.0 and abs(attitude.yaw_deg) < 2.0  # north
        battery = await _first(telemetry.subscribe_battery())
        assert battery.remaining_percent == pytest.approx(100.0, abs=1.0)
        assert 40.0 < battery.voltage_v < 52.0  # 12S
        health = await _first(telemetry.subscribe_health(), lambda h: h.is_armable)
        assert health.is_global_position_ok and health.is_home_position_ok

        await action.arm()
        assert await _first(telemetry.subscribe_armed(), lambda armed: armed)
        # the stream must run before start(); thrust 0.5 is above this vehicle's hover
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        # PX4 refuses OFFBOARD until the stream has run ~1 s (sim); retry like a client
        for _ in range(20):
            await asyncio.sleep(0.3)
            try:
                await offboard.start()
                break
            except OffboardError:
                continue
        mode = await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
        assert mode == FlightMode.OFFBOARD
        climbing = await _first(
            telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 3.0, 10.0
        )
        assert climbing.relative_altitude_m > 3.0
        await offboard.stop()
        held = await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
        assert held == FlightMode.HOLD
        # the climb is braked, then held
        velocity = await _first(
            telemetry.subscribe_position_velocity_ned(),
            lambda pv: abs(pv.velocity.down_m_s) < 0.3,
            20.0,
        )
        assert abs(velocity.velocity.down_m_s) < 0.3
        assert vehicle.ap.mode.name == "AUTO.LOITER" and vehicle.ap.armed
    finally:
        drone.destroy()
        runner.stop()
        await asyncio.wait_for(task, 5)
        await runner.close()
