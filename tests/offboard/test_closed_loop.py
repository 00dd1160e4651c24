"""The whole offboard process against the vehicle mock, both personalities, in
lockstep (sim time is the authority, so these are not timing-dependent)."""

from __future__ import annotations

import asyncio
import csv
import json
import math

import numpy as np
import pytest

from offboard.app.flight import EMPTY_TANK_L, Flight, FlightOptions, Outcome
from offboard.mavlink import read_tlog
from offboard.profile import HoverMission
from tests.offboard.faulty_endpoint import FaultInjector
from tests.offboard.mock_harness import SHORT_PASS, running_mock, sim_profile, wait_for

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

PERSONALITIES = ["px4", "ardupilot"]
# liquid at the start so that the short pass empties the tank half way: PX4 pumps
# 8 L/min; ArduPilot's sprayer 10 %/(m/s) x 4 m/s x 8 L/min = 3.2 L/min
START_LIQUID_L = {"px4": 1.0, "ardupilot": 0.4}


def options(tmp_path, **kw) -> FlightOptions:
    return FlightOptions(
        clock="vehicle",
        record_dir=tmp_path / "records",
        console=False,
        install_signal_handlers=False,
        **kw,
    )


def read_rows(folder):
    with (folder / "flight.csv").open() as handle:
        return list(csv.DictReader(handle))


def column(rows, name, phases=None):
    values = [r[name] for r in rows if phases is None or r["phase"] in phases]
    return np.array([float(v) if v not in ("", None) else math.nan for v in values])


@pytest.mark.slow
@pytest.mark.parametrize("personality", PERSONALITIES)
async def test_spray_pass_drains_the_tank_and_lands(personality, tmp_path):
    profile = sim_profile(personality, mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock(personality, tmp_path, liquid_l=START_LIQUID_L[personality]) as (
        vehicle,
        _runner,
        url,
    ):
        result = await Flight(profile, options(tmp_path, connect_url=url)).run()
        truth_volume_l = vehicle.plant.state.liquid_volume_l
        pump_flow_lpm = vehicle.plant.state.pump_flow_lpm
        armed = vehicle.ap.armed
        if personality == "ardupilot":  # the sim profile may set bit 3 itself
            assert vehicle.ap.params.int("GUID_OPTIONS") & 8
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert not armed
    tracking = result.summary["tracking"]
    assert tracking["max_pos_m"] < 0.6
    assert tracking["rms_pos_m"] < 0.2
    # the tank was emptied (we stop the pump at EMPTY_TANK_L, before it sucks air)
    assert truth_volume_l < EMPTY_TANK_L + 0.02
    assert pump_flow_lpm < 1e-6
    rows = read_rows(result.record_dir)
    est_l = column(rows, "tank_est_l", ("climb", "mission", "land"))
    reported_l = column(rows, "tank_reported_l", ("climb", "mission", "land"))
    pump = column(rows, "pump_cmd")
    # the mass estimate follows the reported level (the mock reports the truth)
    assert np.nanmax(np.abs(est_l - reported_l)) < 0.15
    assert result.summary["tank_final"]["liquid_volume_l"] == pytest.approx(0.0, abs=0.05)
    empty_index = int(np.argmax(column(rows, "tank_est_l") <= EMPTY_TANK_L))
    assert empty_index > 0 and not np.any(pump[empty_index:] > 0)
    assert np.any(pump > 0)
    pump_events = [e for e in result.summary["events"] if e["kind"] == "pump"]
    assert pump_events[0]["text"] == "on"
    # the record is complete: tlog with our setpoints, PNG, JSON
    names = {m.get_type() for _, m in read_tlog(result.record_dir / "flight.tlog")}
    assert {"SET_ATTITUDE_TARGET", "HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_ACK"} <= names
    assert (result.record_dir / "report.png").stat().st_size > 10_000
    summary = json.loads((result.record_dir / "summary.json").read_text())
    assert summary["outcome"] == "completed"
    assert summary["timing"]["ticks"] > 1000


@pytest.mark.parametrize("personality", PERSONALITIES)
async def test_killed_offboard_leaves_the_vehicle_to_the_autopilot_failsafe(personality, tmp_path):
    profile = sim_profile(personality, mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock(personality, tmp_path) as (vehicle, _runner, url):
        flight = Flight(profile, options(tmp_path, connect_url=url))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 8.0, timeout_s=60.0)
        altitude_m = vehicle.plant.state.position_enu_m[2]
        assert altitude_m > 2.0
        task.cancel()  # like kill -9: no hand-back, the stream just stops
        with pytest.raises(asyncio.CancelledError):
            await task
        killed_at_s = vehicle.t_s
        if personality == "px4":
            # COM_OF_LOSS_T later PX4 leaves OFFBOARD for COM_OBL_RC_ACT's mode
            await wait_for(lambda: vehicle.ap.failsafe_active, timeout_s=30.0)
            loss_t = vehicle.ap.params["COM_OF_LOSS_T"]
            assert vehicle.t_s - killed_at_s >= loss_t - 0.05
            assert vehicle.ap.mode.name != "OFFBOARD"
        else:
            # GUID_TIMEOUT later ArduPilot levels out and holds its altitude
            timeout_s = vehicle.ap.params["GUID_TIMEOUT"]
            await wait_for(lambda: vehicle.t_s - killed_at_s > timeout_s + 3.0, timeout_s=30.0)
            state = vehicle.plant.state
            tilt = math.acos(
                min(1.0, 1 - 2 * (state.q_body_to_enu[1] ** 2 + state.q_body_to_enu[2] ** 2))
            )
            assert math.degrees(tilt) < 5.0
            assert abs(state.velocity_enu_mps[2]) < 0.5
        assert vehicle.plant.state.position_enu_m[2] > 0.5  # still flying, not crashed
        assert vehicle.ap.armed


@pytest.mark.parametrize("personality", PERSONALITIES)
async def test_telemetry_cut_hands_the_vehicle_back(personality, tmp_path):
    profile = sim_profile(personality, mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock(personality, tmp_path) as (vehicle, _runner, url):
        faults = FaultInjector()
        flight = Flight(profile, options(tmp_path, connect_url=url), open_endpoint=faults.open)
        faults.drop(
            {"LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION"},
            when=lambda: flight.flight_time_s >= 8.0,
        )
        result = await flight.run()
        await wait_for(lambda: vehicle.ap.mode.name in ("LAND", "AUTO.LAND"), timeout_s=10.0)
        mode = vehicle.ap.mode.name
    assert result.outcome is Outcome.HANDED_BACK
    assert "telemetry" in result.reason
    hand_back = [e for e in result.summary["events"] if e["kind"] == "hand_back"]
    assert hand_back and hand_back[0]["text"] == "land: accepted"
    assert mode in ("LAND", "AUTO.LAND")  # profile: failsafe.on_telemetry_lost = "land"


async def test_frozen_tank_sensor_is_caught_in_flight(tmp_path):
    profile = sim_profile("px4", mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock("px4", tmp_path, liquid_l=3.0) as (vehicle, _runner, url):
        faults = FaultInjector()
        flight = Flight(profile, options(tmp_path, connect_url=url), open_endpoint=faults.open)
        faults.freeze(
            {"FUEL_STATUS"},
            ("remaining_fuel", "consumed_fuel", "percent_remaining"),
            when=lambda: flight.flight_time_s >= 8.0,
        )
        result = await flight.run()
        truth_l = vehicle.plant.state.liquid_volume_l
    assert result.outcome is Outcome.COMPLETED, result.reason
    faults = [e for e in result.summary["events"] if e["kind"] == "tank_fault"]
    assert faults and faults[0]["text"].startswith("stuck")
    final = result.summary["tank_final"]
    assert final["fault"] == "stuck"
    assert truth_l < 2.4  # the tank really drained while the sensor read a constant
    assert final["liquid_volume_l"] == pytest.approx(truth_l, abs=0.2)


async def test_dry_run_checks_everything_and_never_arms(tmp_path):
    profile = sim_profile("px4")
    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        result = await Flight(profile, options(tmp_path, connect_url=url, dry_run=True)).run()
        armed = vehicle.ap.armed
        setpoints = vehicle.stats.setpoints_received
    assert result.outcome is Outcome.DRY_RUN_OK
    assert not armed and setpoints == 0
    checks = {c["name"]: c["ok"] for c in result.summary["checks"]}
    assert checks["COM_OF_LOSS_T"] and checks["COM_OBL_RC_ACT"] and checks["telemetry"]


async def test_ardupilot_without_guid_options_bit3_is_refused(tmp_path):
    profile = sim_profile("ardupilot", autopilot={"guid_options_policy": "refuse"})
    async with running_mock("ardupilot", tmp_path, params={"GUID_OPTIONS": 0}) as (
        vehicle,
        _runner,
        url,
    ):
        result = await Flight(profile, options(tmp_path, connect_url=url)).run()
        armed = vehicle.ap.armed
        options_value = vehicle.ap.params.int("GUID_OPTIONS")
    assert result.outcome is Outcome.REFUSED
    assert "GUID_OPTIONS" in result.reason and "climb rate" in result.reason
    assert not armed and options_value == 0


async def test_px4_with_terminate_on_offboard_loss_is_refused(tmp_path):
    async with running_mock("px4", tmp_path, params={"COM_OBL_RC_ACT": 6}) as (vehicle, _r, url):
        result = await Flight(sim_profile("px4"), options(tmp_path, connect_url=url)).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.REFUSED and "COM_OBL_RC_ACT" in result.reason
    assert not armed


async def test_wall_clock_hover_flight(tmp_path):
    """The fixed-rate scheduler against a real-time mock (short: a 2 s hover)."""
    hover = HoverMission(position_enu_m=(0.0, 0.0, 1.5), duration_s=2.0)
    # mock and offboard share this process: a stall of the whole process (a loaded CI
    # machine) must not read as lost telemetry, so the timeouts are at their maximum
    profile = sim_profile(
        "px4",
        mission={"kind": "hover", "hover": hover},
        failsafe={"telemetry_timeout_s": 2.0, "setpoint_watchdog_s": 0.8},
    )
    async with running_mock("px4", tmp_path, lockstep=False) as (vehicle, _runner, url):
        flight_options = options(tmp_path, connect_url=url)
        flight_options.clock = "wall"
        result = await Flight(profile, flight_options).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert not armed
    assert result.summary["tracking"]["max_pos_m"] < 0.5
    assert result.summary["clock"] == "wall"


async def test_tank_level_over_mqtt_in_flight(tmp_path, mosquitto_broker):
    """A tank sensor publishing to a real broker; offboard reads it (aiomqtt)."""
    import aiomqtt

    from offboard.profile import MqttConfig
    from offboard.tank import format_tank_payload
    from offboard.tank.mqtt import broker_address

    mqtt = MqttConfig(broker_url=mosquitto_broker, topic="sprayer/tank", client_id="offboard")
    profile = sim_profile(
        "px4",
        mission={"kind": "spray_pass", "spray_pass": SHORT_PASS},
        tank={"source": "mqtt", "mqtt": mqtt},
    )
    async with running_mock("px4", tmp_path, liquid_l=3.0) as (vehicle, _runner, url):
        published = 0

        async def sensor() -> None:
            nonlocal published
            host, port, _ = broker_address(mosquitto_broker)
            async with aiomqtt.Client(host, port, identifier="tank-sensor") as client:
                while True:
                    payload = format_tank_payload(vehicle.plant.state.liquid_volume_l, vehicle.t_s)
                    await client.publish(mqtt.topic, payload, qos=1)
                    published += 1
                    await asyncio.sleep(0.1)

        sensor_task = asyncio.create_task(sensor())
        try:
            result = await Flight(profile, options(tmp_path, connect_url=url)).run()
        finally:
            sensor_task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await sensor_task
        truth_l = vehicle.plant.state.liquid_volume_l
    assert result.outcome is Outcome.COMPLETED, result.reason
    checks = {c["name"]: c for c in result.summary["checks"]}
    assert checks["tank"]["ok"] and "mqtt" in checks["tank"]["detail"]
    final = result.summary["tank_final"]
    assert final["readings_accepted"] > 10 and published > 10
    assert truth_l < 2.4  # it sprayed
    assert final["liquid_volume_l"] == pytest.approx(truth_l, abs=0.15)
    rows = read_rows(result.record_dir)
    est_l = column(rows, "tank_est_l", ("mission",))
    reported_l = column(rows, "tank_reported_l", ("mission",))
    assert np.nanmax(np.abs(est_l - reported_l)) < 0.3


async def test_interrupt_hands_back_in_hold(tmp_path):
    """Ctrl-C / SIGTERM (what the signal handler calls): stream stops, PX4 holds."""
    profile = sim_profile("px4", mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        flight = Flight(profile, options(tmp_path, connect_url=url))
        task = asyncio.create_task(flight.run())
        await wait_for(lambda: flight.flight_time_s > 6.0, timeout_s=60.0)
        flight.request_stop("signal SIGINT")
        result = await task
        await wait_for(lambda: vehicle.ap.mode.name == "AUTO.LOITER", timeout_s=10.0)
        airborne = vehicle.plant.state.position_enu_m[2] > 1.0
    assert result.outcome is Outcome.HANDED_BACK and "SIGINT" in result.reason
    assert airborne  # holding in the air, not dropped


async def test_geofence_breach_returns_home(tmp_path):
    profile = sim_profile(
        "px4",
        mission={"kind": "spray_pass", "spray_pass": SHORT_PASS},
        geofence={"max_radius_m": 6.0},
    )
    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        result = await Flight(profile, options(tmp_path, connect_url=url)).run()
        await wait_for(lambda: vehicle.ap.mode.name == "AUTO.RTL", timeout_s=10.0)
    assert result.outcome is Outcome.HANDED_BACK and "geofence" in result.reason
    hand_back = [e for e in result.summary["events"] if e["kind"] == "hand_back"]
    assert hand_back[0]["text"] == "return: accepted"


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_the_autopilots_own_position_controller_takes_off_and_flies_a_hover(
    personality, tmp_path
):
    """The autopilot_cascade baseline: position targets, which ArduPilot's GUIDED flies
    only after a take-off command (a landed vehicle ignores them)."""
    hover = HoverMission(position_enu_m=(0.0, 0.0, 2.0), duration_s=2.0)
    profile = sim_profile(
        personality,
        mission={"kind": "hover", "hover": hover},
        control={"controller": "autopilot_cascade"},
    )
    async with running_mock(personality, tmp_path) as (vehicle, _runner, url):
        flight = Flight(profile, options(tmp_path, connect_url=url))
        task = asyncio.create_task(flight.run())
        peak_m = 0.0
        while not task.done():
            peak_m = max(peak_m, float(vehicle.plant.state.position_enu_m[2]))
            await asyncio.sleep(0.05)
        result = task.result()
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert peak_m > 1.5
    kinds = [e["kind"] for e in result.summary["events"]]
    assert "touchdown" in kinds and "failsafe" not in kinds
