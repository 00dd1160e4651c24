"""The real-time tick ([sim] tick_s) versus the lockstep period ([sim] lockstep_period_s):
validation, a setpoint acting from the next tick, telemetry at the tick rate on request.
Everything is judged on simulated time (time_boot_ms, plant state), never wall time."""

from __future__ import annotations

import asyncio
import itertools

import numpy as np
import pytest

from offboard.configuration import ConfigError, validate_config
from offboard.mavlink import MavlinkEndpoint
from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import FAST_PROFILE, Harness, ready_px4_offboard
from vehicle_mock.profile import LinkSettings, MockProfile, SimSettings, load_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle

RATES_ONLY = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # body rates + thrust


def _profile(**sim) -> MockProfile:
    return validate_config(MockProfile, {"sim": sim}, "test.toml")


def test_defaults_tick_2ms_lockstep_10ms_rate_loop_500hz():
    sim = SimSettings()
    assert (sim.tick_s, sim.lockstep_period_s, sim.rate_loop_hz) == (0.002, 0.01, 500)
    assert sim.ticks_per_lockstep_period == 5


@pytest.mark.parametrize(
    ("sim", "field"),
    [
        ({"tick_s": 0.003}, "tick_s"),  # 1.5 rate-loop ticks at 500 Hz
        ({"tick_s": 0.002, "lockstep_period_s": 0.005}, "lockstep_period_s"),  # 2.5 ticks
        ({"rate_loop_hz": 300}, "rate_loop_hz"),  # 1000 / 300 physics steps
        ({"tick_s": 0.0005, "physics_hz": 4000, "rate_loop_hz": 2000}, "tick_s"),  # < 1 ms
        ({"control_period_s": 0.02, "lockstep_period_s": 0.01}, "control_period_s"),
    ],
)
def test_incommensurate_periods_are_one_config_error_naming_the_field(sim, field):
    with pytest.raises(ConfigError) as error:
        _profile(**sim)
    message = str(error.value)
    assert "test.toml" in message
    assert field in message
    assert len(message.splitlines()) == 1


def test_old_control_period_name_is_the_lockstep_period():
    assert _profile(control_period_s=0.02).sim.lockstep_period_s == 0.02


def _flying_rate_setpoint(roll_rate_frd_radps: float) -> tuple[Harness, np.ndarray, np.ndarray]:
    """A PX4 vehicle in OFFBOARD, airborne; then one body-rate setpoint and one tick.

    Returns the harness, the FLU body rates just before and just after that tick.
    """
    h = Harness("px4", None, lockstep=False)
    hover = h.hover_fraction
    ready_px4_offboard(h, thrust=hover + 0.08)
    h.run(1.0, setpoint=lambda: h.attitude(thrust=hover + 0.08))
    h.run(0.5, setpoint=lambda: h.attitude(thrust=hover))
    assert h.height_m > 0.5
    assert not h.ap.landed
    # ATTITUDE on every tick (the finest period a client can ask for)
    interval_us = h.vehicle.tick_s * 1e6
    assert h.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, interval_us) == mav.MAV_RESULT_ACCEPTED
    h.vehicle.advance()  # one tick, no new setpoint: both runs end this in the same state
    before = h.vehicle.plant.state.omega_body_flu_radps.copy()
    h.link_endpoint.clear()
    h.deliver(
        mav.MAVLink_set_attitude_target_message(
            0, 1, 1, RATES_ONLY, [1.0, 0.0, 0.0, 0.0], roll_rate_frd_radps, 0.0, 0.0, hover
        )
    )
    h.vehicle.advance()  # the next tick (not lockstep: one tick_s)
    after = h.vehicle.plant.state.omega_body_flu_radps.copy()
    return h, before, after


def test_a_setpoint_acts_on_the_vehicle_at_the_next_tick():
    plus, plus_before, plus_after = _flying_rate_setpoint(+1.0)
    minus, minus_before, minus_after = _flying_rate_setpoint(-1.0)
    tick_s = plus.vehicle.tick_s
    # the same seeds: identical up to the setpoint, so any difference is its doing
    np.testing.assert_array_equal(plus_before, minus_before)
    assert plus.vehicle.t_s == pytest.approx(minus.vehicle.t_s)
    # one tick later the roll rate (FRD x = FLU x) has moved towards each command
    roll_split = plus_after[0] - minus_after[0]
    assert roll_split > 0.0
    assert plus_after[0] > plus_before[0]
    assert minus_after[0] < minus_before[0]
    # a body torque of this size is far above what noise or the other axes do
    assert roll_split > 10 * abs(plus_after[1] - minus_after[1])
    # logged: received at the start of that tick, applied by its end
    stats = plus.vehicle.stats
    assert stats.setpoint_applied_ms[-1] - stats.setpoint_received_ms[-1] == round(tick_s * 1e3)
    # the ATTITUDE of that very tick (time_boot_ms = its end) already shows it
    (attitude,) = plus.link_endpoint.of_type("ATTITUDE")
    (attitude_minus,) = minus.link_endpoint.of_type("ATTITUDE")
    assert attitude.time_boot_ms == stats.setpoint_applied_ms[-1]
    assert attitude.rollspeed > attitude_minus.rollspeed


def test_lockstep_period_is_unchanged_by_the_tick():
    h = Harness("px4", None, lockstep=True)
    h.run(0.5)
    start_ms = h.vehicle.time_boot_ms
    h.link_endpoint.clear()
    h.vehicle.advance()  # lockstep: one lockstep period, and one set of lockstep streams
    assert h.vehicle.time_boot_ms - start_ms == 10
    stamps = {m.time_boot_ms for m in h.link_endpoint.of_type("ATTITUDE")}
    assert stamps == {start_ms + 10}


async def test_speedup_runner_applies_setpoints_at_the_next_tick_and_serves_tick_rate():
    profile, _ = load_profile(FAST_PROFILE)
    client = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    vehicle = MockVehicle("px4", profile)
    runner = VehicleRunner(vehicle, speedup=2.0)
    await runner.open_links(
        [LinkSettings(url=f"udpout://127.0.0.1:{client.local_address[1]}", mode="onboard")]
    )
    task = asyncio.create_task(runner.run())
    tick_ms = round(vehicle.tick_s * 1000)
    try:
        await client.recv_match("HEARTBEAT", timeout_s=5)
        # the default onboard ATTITUDE rate stays PX4's 100 Hz (a queue, not recv_match in
        # a loop: on a loaded machine two datagrams arrive in one loop iteration)
        default_queue = client.subscribe("ATTITUDE", maxsize=100)
        default_stamps = [(await asyncio.wait_for(default_queue.get(), 5)).time_boot_ms]
        while len(default_stamps) < 4:
            default_stamps.append((await asyncio.wait_for(default_queue.get(), 5)).time_boot_ms)
        client.unsubscribe(default_queue)
        # (the first one comes at the first tick, the schedule then keeps to 10 ms)
        assert [b - a for a, b in itertools.pairwise(default_stamps[1:])] == [10, 10]
        # a client asks for 1 kHz and gets the tick rate (500 Hz)
        client.send(
            mav.MAVLink_command_long_message(
                1,
                1,
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mav.MAVLINK_MSG_ID_ATTITUDE,
                1000,
                0,
                0,
                0,
                0,
                0,
            )
        )
        ack = await client.recv_match(
            "COMMAND_ACK",
            timeout_s=5,
            condition=lambda m: m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL,
        )
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        queue = client.subscribe("ATTITUDE", maxsize=1000)
        stamps: list[int] = []
        for _ in range(20):
            client.send(
                mav.MAVLink_set_attitude_target_message(
                    0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.3
                )
            )
            stamps.append((await asyncio.wait_for(queue.get(), 5)).time_boot_ms)
        # until the ATTITUDE of the tick that applied the last setpoint is in (under load
        # the vehicle may apply it after more than 40 further stamps have come)
        applied_ms = vehicle.stats.setpoint_applied_ms
        while len(stamps) < 60 or len(applied_ms) < 20 or stamps[-1] < max(applied_ms):
            assert len(stamps) < 2000, f"{len(applied_ms)} of 20 setpoints applied"
            stamps.append((await asyncio.wait_for(queue.get(), 5)).time_boot_ms)
        client.unsubscribe(queue)
        # after the request, one ATTITUDE per tick (drop the stamps queued before it)
        steps = [b - a for a, b in itertools.pairwise(stamps[-30:])]
        assert set(steps) == {tick_ms}
        received = list(vehicle.stats.setpoint_received_ms)
        applied = list(vehicle.stats.setpoint_applied_ms)
        assert len(received) == len(applied) == 20
        # in sim time each setpoint acted within the tick after its arrival
        for got, used in zip(received, applied, strict=True):
            assert 0 < used - got <= 2 * tick_ms
        # and an ATTITUDE stamped exactly at that tick's end reached the client
        assert set(applied) <= set(stamps)
    finally:
        runner.stop()
        await asyncio.wait_for(task, 5)
        await runner.close()
        await client.close()
