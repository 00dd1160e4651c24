"""The vehicle as it is: waiting for a booting autopilot, a tank that never
reports, a vehicle without a tank, and what the ground station hears."""

from __future__ import annotations

import asyncio
import csv

import pytest
from pymavlink import mavutil

from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.profile import HoverMission
from tests.offboard.mock_harness import SHORT_PASS, free_udp_port, running_mock, sim_profile

HOVER = HoverMission(position_enu_m=(0.0, 0.0, 1.5), duration_s=2.0)
# two 10 m lines: long enough for every phase and a few dozen live values
TWO_LINES = SHORT_PASS.model_copy(update={"width_m": 5.0, "length_m": 10.0})


def options(tmp_path, url, **kw) -> FlightOptions:
    values = {
        "connect_url": url,
        "clock": "vehicle",
        "record_dir": tmp_path / "records",
        "console": False,
        "install_signal_handlers": False,
        # lockstep: a stall of this loaded machine is not lost telemetry
        "vehicle_clock_wall_timeout_s": 5.0,
    }
    values.update(kw)
    return FlightOptions(**values)


def check(result, name):
    return next(c for c in result.summary["checks"] if c["name"] == name)


@pytest.mark.slow
async def test_booting_autopilot_is_waited_for_visibly_then_flown(tmp_path, capsys):
    """ArduPilot started with us: no local position for seconds; the wait says so."""
    profile = sim_profile(
        "ardupilot",
        mission={"kind": "hover", "hover": HOVER},
        failsafe={"telemetry_timeout_s": 2.0, "setpoint_watchdog_s": 0.8},
    )
    booting = {"ardupilot": {"ekf_gps_delay_s": 6.0}}
    async with running_mock("ardupilot", tmp_path, lockstep=False, mock_sections=booting) as (
        vehicle,
        _runner,
        url,
    ):
        result = await Flight(profile, options(tmp_path, url, clock="wall", console=True)).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert not armed
    waited = capsys.readouterr().err
    assert "waiting" in waited and "EKF local position" in waited


async def test_patience_ends_in_a_refusal_naming_what_is_missing(tmp_path):
    profile = sim_profile("ardupilot", autopilot={"ready_timeout_s": 2.0})
    never = {"ardupilot": {"ekf_gps_delay_s": 600.0}}
    async with running_mock("ardupilot", tmp_path, lockstep=False, mock_sections=never) as (
        vehicle,
        _runner,
        url,
    ):
        result = await Flight(profile, options(tmp_path, url, clock="wall")).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.REFUSED
    assert result.exit_code == 3
    assert "EKF local position" in result.reason and "2 s" in result.reason
    assert "LOCAL_POSITION_NED" in result.reason  # what exactly never came
    assert not armed


@pytest.mark.parametrize(
    ("choice", "mass_detail"), [("fixed", "fixed 18.00 kg"), ("model_only", "model only")]
)
async def test_tank_that_never_reports_is_a_finding_and_the_mass_follows_the_choice(
    tmp_path, choice, mass_detail
):
    # the mock's fuel monitor is battery 1; this profile listens for battery 5
    port = free_udp_port()
    gcs = PymavlinkGroundStation(port)
    listener = asyncio.create_task(gcs.listen())
    profile = sim_profile(
        "ardupilot",
        tank={"battery_id": 5, "mass_without_reading": choice, "reading_timeout_s": 1.0},
        connection={"ground_station_url": f"udpout://127.0.0.1:{port}"},
    )
    try:
        async with running_mock("ardupilot", tmp_path) as (_vehicle, _runner, url):
            result = await Flight(profile, options(tmp_path, url, dry_run=True)).run()
        await asyncio.sleep(0.2)
    finally:
        listener.cancel()
        gcs.conn.close()
    assert result.outcome is Outcome.DRY_RUN_OK, result.reason
    tank = check(result, "tank")
    assert not tank["ok"] and not tank["fatal"] and "no battery reading" in tank["detail"]
    assert mass_detail in check(result, "mass")["detail"]
    # the pilot is told too, before anything moves
    assert any(t.startswith("offboard: finding: tank: no battery") for t in gcs.all_texts())


@pytest.mark.slow
async def test_vehicle_without_a_tank_flies_a_fixed_mass(tmp_path):
    profile = sim_profile(
        "px4",
        mission={"kind": "spray_pass", "spray_pass": TWO_LINES},
        tank={"source": "none", "mass_without_reading": "fixed"},
    )
    async with running_mock("px4", tmp_path, liquid_l=0.0) as (vehicle, _runner, url):
        result = await Flight(profile, options(tmp_path, url)).run()
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert not armed
    final = result.summary["tank_final"]
    # the dry mass all along: nothing drained, and no pump run for a tank that isn't there
    assert final["total_mass_kg"] == pytest.approx(18.0)
    assert final["liquid_volume_l"] == 0.0
    assert not any(e["kind"] == "pump" for e in result.summary["events"])
    assert "fixed 18.00 kg" in check(result, "mass")["detail"]
    assert result.summary["tracking"]["max_pos_m"] < 0.6


class PymavlinkGroundStation:
    """A ground station as a user runs one: pymavlink on a UDP port, polled."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        self.texts: list[str] = []
        self._chunks: dict[int, str] = {}
        self.values: dict[str, list[float]] = {}
        self.sources: set[tuple[int, int]] = set()

    async def listen(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                await asyncio.sleep(0.01)
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT" and msg.text.startswith("offboard"):
                self.sources.add((msg.get_srcSystem(), msg.get_srcComponent()))
                if msg.id == 0:
                    self.texts.append(msg.text)
                else:  # MAVLink 2 chunks of one long text, in order on loopback
                    self._chunks[msg.id] = self._chunks.get(msg.id, "") + msg.text
            elif kind == "NAMED_VALUE_FLOAT":
                self.values.setdefault(msg.name, []).append(float(msg.value))

    def all_texts(self) -> list[str]:
        return self.texts + list(self._chunks.values())


@pytest.mark.slow
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_ground_station_hears_engage_phases_and_live_values(personality, tmp_path):
    """Through the autopilot's GCS link (the mock routes as SITL does), and straight to
    the ground station the profile names."""
    routed_port, direct_port = free_udp_port(), free_udp_port()
    routed, direct = PymavlinkGroundStation(routed_port), PymavlinkGroundStation(direct_port)
    listeners = [asyncio.create_task(gcs.listen()) for gcs in (routed, direct)]
    profile = sim_profile(
        personality,
        mission={"kind": "hover", "hover": HOVER.model_copy(update={"duration_s": 4.0})},
        connection={"ground_station_url": f"udpout://127.0.0.1:{direct_port}"},
    )
    try:
        async with running_mock(
            personality, tmp_path, liquid_l=1.0, ground_station_port=routed_port, forward=True
        ) as (vehicle, _r, url):
            result = await Flight(profile, options(tmp_path, url)).run()
            forwarded = vehicle.stats.forwarded
        await asyncio.sleep(0.2)
    finally:
        for task in listeners:
            task.cancel()
        for gcs in (routed, direct):
            gcs.conn.close()
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert forwarded > 0
    texts = routed.all_texts()
    assert any(t.startswith("offboard: engaged:") for t in texts), texts
    for phase in ("mission", "land", "landed"):
        assert f"offboard: phase {phase}" in texts
    assert any(t.startswith("offboard: completed:") for t in texts), texts
    assert routed.sources == {(1, 191)}  # the companion's own identity, kept on the way
    assert set(routed.values) == {"OB_MASS", "OB_TANK", "OB_ERR", "OB_SAT"}
    # a few Hz: 4 by default, over the ticks that fly (not the prestream before the
    # engage nor the touchdown after landing, which send no values)
    with (result.record_dir / "flight.csv").open(newline="") as handle:
        flying = [
            float(row["t_s"])
            for row in csv.DictReader(handle)
            if row["phase"] in ("climb", "mission", "land")
        ]
    flown_s = flying[-1] - flying[0]
    assert 3.5 * flown_s <= len(routed.values["OB_MASS"]) <= 4.0 * flown_s + 1
    assert max(routed.values["OB_MASS"]) <= 18.0 + 1.0 + 1e-3
    assert min(routed.values["OB_MASS"]) >= 18.0 - 1e-3
    assert max(routed.values["OB_ERR"]) < 0.6
    assert set(routed.values["OB_SAT"]) <= {0.0, 1.0}
    # the direct link carries the same story
    assert direct.all_texts() == texts
    assert len(direct.values["OB_MASS"]) == len(routed.values["OB_MASS"])


@pytest.mark.slow
async def test_a_failsafe_and_its_hand_back_reach_the_ground_station(tmp_path):
    """The pilot hears why the companion gave the vehicle back, and to what."""
    port = free_udp_port()
    gcs = PymavlinkGroundStation(port)
    listener = asyncio.create_task(gcs.listen())
    # a geofence smaller than the pass: breached on the first line
    profile = sim_profile(
        "px4",
        mission={"kind": "spray_pass", "spray_pass": SHORT_PASS},
        geofence={"max_radius_m": 6.0},
    )
    try:
        async with running_mock(
            "px4", tmp_path, liquid_l=1.0, ground_station_port=port, forward=True
        ) as (_v, _r, url):
            result = await Flight(profile, options(tmp_path, url)).run()
        await asyncio.sleep(0.2)
    finally:
        listener.cancel()
        gcs.conn.close()
    assert result.outcome is Outcome.HANDED_BACK, result.reason
    texts = gcs.all_texts()
    assert any(t.startswith("offboard: failsafe:") and "geofence" in t for t in texts), texts
    assert any(t.startswith("offboard: hand_back:") for t in texts), texts
