"""The firmware campaign's pure parts: cells on the firmware, the profile, the row,
the field's events on the plant, the relay's delay (cheap: no firmware)."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.profile import load_profile
from vehicle_mock.firmware.companion import (
    CompanionGate,
    MavlinkRelay,
    mavlink_commands,
    mavlink_message_ids,
)
from vehicle_mock.firmware.field_events import FieldEventScript
from vehicle_mock.study.campaign import firmware as fc
from vehicle_mock.study.campaign.firmware import gust_force_world_n, line_events, line_offsets_s
from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.mission import (
    DUMP_INTO_LINE_S,
    GUST_HOLD_S,
    GUST_INTO_LINE_S,
    GUST_STEP_N,
    HEADING_RAD,
    WIND_DIRECTION_RAD,
    field_config,
)
from vehicle_mock.study.campaign.run import METRIC_COLUMNS


def test_attitude_params_scale_the_firmwares_own_gains() -> None:
    assert fc.attitude_params("px4", 1.0) == {}
    soft = fc.attitude_params("px4", 0.5)
    # the sprayer's file sets MC_ROLL_P 5.0 and MC_ROLLRATE_P 0.10
    assert float(soft["MC_ROLL_P"]) == pytest.approx(2.5)
    assert float(soft["MC_PITCH_P"]) == pytest.approx(2.5)
    assert float(soft["MC_ROLLRATE_P"]) == pytest.approx(0.10 * math.sqrt(0.5), rel=1e-4)
    assert float(soft["MC_PITCHRATE_D"]) == pytest.approx(0.002 * math.sqrt(0.5), rel=1e-4)
    stiff = fc.attitude_params("ardupilot", 1.5)
    # ATC_ANG_RLL_P is left at the firmware's 4.5; the rate gains are the sprayer's
    assert float(stiff["ATC_ANG_RLL_P"]) == pytest.approx(6.75)
    assert float(stiff["ATC_RAT_PIT_I"]) == pytest.approx(0.10 * math.sqrt(1.5), rel=1e-4)
    assert not any(name.startswith("MC_") for name in stiff)
    with pytest.raises(ValueError):
        fc.attitude_params("px4", 0.0)
    with pytest.raises(ValueError):
        fc.attitude_params("inav", 1.0)


def test_grids_cover_the_axes() -> None:
    full = fc.full_grid()
    assert len(full) == len(set(full)) == 3**5
    quick = fc.quick_grid()
    # the heat map's corners: full and nearly empty, still air and the strongest wind
    assert {c.fill for c in quick} == {max(fc.FILLS), min(fc.FILLS)}
    assert {c.wind_mps for c in quick} == {min(fc.WINDS_MPS), max(fc.WINDS_MPS)}
    assert Cell() in quick
    assert set(quick) <= set(full)
    assert all(c.inertia_scale == 1.0 for c in full)  # not realised on the firmware
    assert all(Cell.from_key(c.key) == c for c in quick)


@pytest.mark.parametrize("autopilot", fc.AUTOPILOTS)
@pytest.mark.parametrize("controller", fc.CONTROLLERS)
def test_the_generated_profile_loads_and_carries_the_cell(
    tmp_path: Path, autopilot: str, controller: str
) -> None:
    cell = Cell(fill=0.5, mass_bias=-0.2, attitude_gain=1.5, latency_s=0.03, wind_mps=3.0)
    path = tmp_path / "run.toml"
    path.write_text(fc.profile_text(fc.offboard_profile(autopilot, controller, cell)))
    profile = load_profile(path)
    base = load_profile(fc.BASE_PROFILES[autopilot])
    assert profile.control.controller == fc.OFFBOARD_CONTROLLER[controller]
    assert profile.tank.initial_volume_l == pytest.approx(0.5 * base.tank.capacity_l)
    assert profile.vehicle.dry_mass_kg == pytest.approx(0.8 * base.vehicle.dry_mass_kg)
    assert profile.tank.density_kg_per_l == pytest.approx(0.8 * base.tank.density_kg_per_l)
    assert profile.failsafe.max_round_trip_s == pytest.approx(
        max(base.failsafe.max_round_trip_s, fc.CAMPAIGN_MAX_ROUND_TRIP_S) + 0.06
    )
    if controller != "autopilot_own":
        assert profile.control.link_delay_s == pytest.approx(0.06)
    spray = profile.mission.spray_pass
    field = field_config()
    assert spray.heading_rad == pytest.approx(HEADING_RAD)
    assert spray.line_spacing_m == field.line_spacing_m
    assert spray.length_m == field.length_m and spray.speed_mps == field.speed_mps
    assert profile.mission.relative_to_start
    for gains in profile.control.gains.model_dump().values():
        assert gains is None or Path(gains).is_file()


def test_the_profile_tank_is_the_plants() -> None:
    from vehicle_mock.plant import load_vehicle

    plant = load_vehicle("sprayer-30kg")
    for autopilot in fc.AUTOPILOTS:
        assert load_profile(fc.BASE_PROFILES[autopilot]).tank.capacity_l == pytest.approx(
            plant.tank.capacity_l
        )


def test_vehicle_args_put_the_wind_across_the_lines() -> None:
    args = fc.vehicle_args(Cell(fill=0.1, latency_s=0.05, wind_mps=6.0), seed=4)
    at = args.index("--wind")
    wind = np.array([float(v) for v in args[at + 1 : at + 4]])
    assert np.hypot(*wind[:2]) == pytest.approx(6.0, rel=1e-5)
    assert math.atan2(wind[1], wind[0]) == pytest.approx(WIND_DIRECTION_RAD, abs=1e-5)
    assert args[args.index("--fill") + 1] == "0.1"
    assert args[args.index("--latency") + 1] == "0.05"
    assert args[args.index("--seed") + 1] == "4"
    dump = args.index("--dump-at")
    second, third = line_offsets_s()
    assert float(args[dump + 1]) == pytest.approx(second + DUMP_INTO_LINE_S, abs=1e-4)
    gust = args.index("--gust-at")
    assert float(args[gust + 1]) == pytest.approx(third + GUST_INTO_LINE_S, abs=1e-4)
    assert float(args[gust + 2]) == GUST_HOLD_S
    still = fc.vehicle_args(Cell(), seed=0)
    assert float(still[still.index("--gust") + 1]) == 0.0


def _pump_pattern(t: np.ndarray) -> np.ndarray:
    """Three lines starting at 10, 20, 30 s, each 8 s long; a 0.2 s flicker in line 1."""
    on = np.zeros(t.size, dtype=bool)
    for start in (10.0, 20.0, 30.0):
        on |= (t >= start) & (t < start + 8.0)
    on &= ~((t >= 13.0) & (t < 13.2))
    return on


def test_line_events_find_the_dump_and_the_gust_behind_a_flicker() -> None:
    t = np.arange(0.0, 45.0, 0.01)
    events = line_events(t, _pump_pattern(t))
    assert events.mass_s == pytest.approx(20.0 + DUMP_INTO_LINE_S, abs=0.011)
    assert events.gust_s == pytest.approx(30.0 + GUST_INTO_LINE_S, abs=0.011)
    assert len(events.pump_s) == 8  # three lines on and off plus the flicker's off/on
    assert line_events(t[:1500], _pump_pattern(t[:1500])).mass_s is None


def _script() -> FieldEventScript:
    """The script the campaign's firmware options set up (firmware.field_event_args)."""
    args = fc.field_event_args()
    dump, gust = args.index("--dump-at"), args.index("--gust-at")
    d = [float(v) for v in args[dump + 1 : dump + 3]]
    g = [float(v) for v in args[gust + 1 : gust + 6]]
    return FieldEventScript(d[0], d[1], g[0], g[1], (g[2], g[3], g[4]))


def test_field_event_script_plays_the_events_on_the_references_timeline() -> None:
    second, third = line_offsets_s()
    # the field's reference: three lines, each start the turn and line length apart
    assert 0.0 < second < third and third == pytest.approx(2 * second, rel=0.05)
    script = _script()
    t = np.arange(0.0, 60.0, 0.01)
    # the pump runs on the first line only (a 10 % tank runs dry on the second)
    on = (t >= 10.0) & (t < 17.0)
    dumps, forces = [], []
    for time_s, pump in zip(t, on, strict=True):
        dump, force = script.update(float(time_s), 1.0 if pump else 0.0)
        if dump:
            dumps.append((time_s, dump))
        forces.append(force is not None)
    assert len(dumps) == 1
    assert dumps[0][0] == pytest.approx(10.0 + second + DUMP_INTO_LINE_S, abs=0.011)
    held = t[np.array(forces)]
    assert held[0] == pytest.approx(10.0 + third + GUST_INTO_LINE_S, abs=0.011)
    assert held[-1] - held[0] == pytest.approx(GUST_HOLD_S, abs=0.02)
    force = np.array(gust_force_world_n())
    heading = np.array([math.cos(HEADING_RAD), math.sin(HEADING_RAD), 0.0])
    assert np.linalg.norm(force) == pytest.approx(GUST_STEP_N)
    assert force @ heading == pytest.approx(0.0, abs=1e-9)
    assert np.cross(heading, force)[2] > 0  # to the left of the heading


def test_airframe_fill_and_dump_move_the_plants_liquid() -> None:
    from vehicle_mock.firmware.airframe import FirmwareAirframe
    from vehicle_mock.plant import load_vehicle

    params = load_vehicle("sprayer-30kg")
    airframe = FirmwareAirframe(params, fill=0.5, events=_script())
    full_kg = params.tank.capacity_kg
    assert airframe.plant.state.liquid_mass_kg == pytest.approx(0.5 * full_kg)
    script = airframe.events
    assert script is not None
    # the first line's start without the pump really flowing: only the dump takes liquid
    script.update(0.0, 1.0)
    script.update(2.0, 0.0)
    before = airframe.plant.state.liquid_mass_kg
    airframe.plant.reset(t_s=line_offsets_s()[0] + DUMP_INTO_LINE_S, liquid_mass_kg=before)
    airframe.step(0.001)
    assert airframe.plant.state.liquid_mass_kg == pytest.approx(0.6 * before, rel=1e-3)
    assert airframe.event_log and airframe.event_log[0][1].startswith("dump")
    with pytest.raises(ValueError):
        FirmwareAirframe(params, fill=1.5)


def _record(n: int = 2000, offset_m: float = 0.1, dz_m: float = 0.05) -> list[dict[str, str]]:
    """A flight record flying three 20 m lines along x at 4 m/s, offset across them."""
    rows = []
    for i in range(n):
        t = i * 0.01
        line = int(t // 6.0)
        into = t - 6.0 * line
        pump = 0.5 <= into < 5.5 and line < 3
        direction = 1.0 if line % 2 == 0 else -1.0
        x_ref = direction * (4.0 * into - 12.0)
        y_ref = 6.0 * line
        rows.append(
            {
                "t_s": f"{t:.3f}",
                "phase": "mission",
                "x_m": f"{x_ref:.4f}",
                "y_m": f"{y_ref + offset_m:.4f}",
                "z_m": f"{2.5 + dz_m:.4f}",
                "vx_mps": f"{4.0 * direction}",
                "vy_mps": "0",
                "vz_mps": "0",
                "roll_rad": "0.01",
                "pitch_rad": "0.0",
                "x_ref_m": f"{x_ref:.4f}",
                "y_ref_m": f"{y_ref:.4f}",
                "z_ref_m": "2.5",
                "vx_ref_mps": f"{4.0 * direction}",
                "vy_ref_mps": "0",
                "vz_ref_mps": "0",
                "pump_cmd": "1" if pump else "0",
                "pump_ref": "1" if pump else "0",
                "thrust_n": "330",
                "saturated": "False",
            }
        )
    return rows


def test_record_metrics_measure_the_offset_and_the_events() -> None:
    metrics = fc.record_metrics(_record(), completed=True)
    assert set(METRIC_COLUMNS) <= set(metrics)
    assert metrics["xte_p95_m"] == pytest.approx(0.1, abs=1e-3)
    assert metrics["xte_rms_m"] == pytest.approx(0.1, abs=1e-3)
    assert metrics["height_err_p95_m"] == pytest.approx(0.05, abs=1e-3)
    assert metrics["xte_fraction_over_limit"] == 0.0
    assert metrics["diverged"] is False
    # the offset holds everywhere: every event's peak is it
    assert metrics["recovery_mass_peak_m"] == pytest.approx(math.hypot(0.1, 0.05), abs=1e-3)
    assert metrics["saturated_fraction"] == 0.0
    lost = fc.record_metrics(_record()[:10], completed=False)
    assert lost["diverged"] is True and math.isnan(lost["xte_p95_m"])


def test_the_dump_is_timed_until_the_estimate_shows_half_of_it() -> None:
    rows = _record()
    dump_s = line_events(
        [float(r["t_s"]) for r in rows], [r["pump_ref"] == "1" for r in rows]
    ).mass_s
    assert dump_s is not None
    for row in rows:  # 10 kg, 40 % dumped, the estimate taking 1.2 s to drop all of it
        t = float(row["t_s"])
        seen = min(max((t - dump_s) / 1.2, 0.0), 1.0)
        row["liquid_mass_est_kg"] = f"{10.0 - 4.0 * seen:.4f}"
    assert fc.mass_dump_seen_s(rows) == pytest.approx(0.6, abs=0.02)
    for row in rows:  # an estimate that never hears of it
        row["liquid_mass_est_kg"] = "10.0"
    assert fc.mass_dump_seen_s(rows) is None


def test_row_has_the_in_process_columns_first() -> None:
    from vehicle_mock.study.campaign.run import RunConfig, run_row

    spec = RunSpec("pid", Cell(fill=0.5, attitude_gain=1.5, wind_mps=3.0), 0)
    config = fc.FirmwareRunConfig("px4")
    metrics = fc.record_metrics(_record(), completed=True)
    flight = {"completed": True, "outcome": "completed", "reason": "landed, disarmed"}
    row = fc.build_row(spec, config, metrics, {**flight, "wall_s": 60.0, "cpu_s": 30.0})
    short = run_row(RunSpec("pid", Cell(), 0), RunConfig(duration_s=0.05))
    assert list(row)[: len(short)] == list(short)
    assert list(row)[len(short) :] == list(fc.FIRMWARE_COLUMNS)
    assert row["reason"] == "landed; disarmed"  # no commas in a CSV cell
    assert config.gains_hash("pid") != fc.FirmwareRunConfig("ardupilot").gains_hash("pid")
    assert config.gains_hash("pid") != config.gains_hash("aipi_smc")


def test_summary_counts_completed_runs() -> None:
    config = fc.FirmwareRunConfig("ardupilot")
    rows = []
    for seed, done in enumerate((True, True, False)):
        metrics = fc.record_metrics(_record(offset_m=0.1 * (seed + 1)), completed=done)
        flight = {"completed": done, "outcome": "completed" if done else "handed_back"}
        rows.append(fc.build_row(RunSpec("pid", Cell(), seed), config, metrics, flight))
    report = fc.summarise_firmware(rows, ["pid", "aipi_smc"])
    entry = report["controllers"]["pid"]
    assert entry["completed_fraction"] == pytest.approx(2 / 3, abs=1e-3)
    assert entry["xte_p95_m_median"] == pytest.approx(0.2, abs=2e-3)
    assert entry["xte_p95_m_worst"] == pytest.approx(0.2, abs=2e-3)  # one cell: seed mean
    assert entry["failures"] == {"handed_back: -": 1}
    assert "aipi_smc" not in report["controllers"]
    text = fc.format_firmware_table({"ardupilot": report})
    assert "pid" in text and "0.67" in text


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_relay_holds_datagrams_for_the_latency_in_plant_time() -> None:
    gate = CompanionGate()
    listen, companion_port = _free_port(), _free_port()
    companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    companion.bind(("127.0.0.1", companion_port))
    companion.settimeout(0.01)
    firmware = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay = MavlinkRelay(listen, companion_port, gate, latency_s=0.03)
    relay.start()
    try:
        gate.wait(1.0)
        firmware.sendto(b"\xfe\x00\x00\x01\x01\x00\x00\x00", ("127.0.0.1", listen))
        arrived = None
        sim = 1.0
        for _ in range(200):  # the plant advances 5 ms a step, slowly in wall time
            try:
                companion.recv(64)
                arrived = sim
                break
            except TimeoutError:
                pass
            sim += 0.005
            gate.wait(sim)
            time.sleep(0.005)
        assert arrived is not None
        assert 1.03 <= arrived <= 1.03 + 0.02
    finally:
        relay.stop()
        companion.close()
        firmware.close()


def test_gate_waits_for_a_due_datagram_while_the_companion_flies() -> None:
    gate = CompanionGate()
    gate.wait(0.0)
    gate.setpoint_seen()  # the companion is in the loop
    gate.set_held_due(0.02)
    woke = threading.Event()
    gate.on_due = woke.set
    done = threading.Event()

    def bridge() -> None:
        gate.wait(0.03)
        done.set()

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    assert woke.wait(1.0)
    assert not done.wait(0.1)  # held until the relay has sent it
    gate.set_held_due(None)
    assert done.wait(1.0)
    thread.join(1.0)


def test_a_take_off_command_suspends_the_gate() -> None:
    from pymavlink.dialects.v20 import common as mav

    link = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    link.robust_parsing = True
    frame = link.command_long_encode(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 2.5).pack(link)
    target = link.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(link)
    assert mavlink_commands(frame + target) == [22]
    assert mavlink_message_ids(frame + target) == [76, 84]
    gate = CompanionGate()
    gate.wait(0.0)
    gate.setpoint_seen()
    gate.position_sent()
    gate.position_sent()
    gate.suspend()
    started = time.monotonic()
    gate.wait(1.0)  # would wait for an answer (up to release_wall_s) unsuspended
    assert time.monotonic() - started < 0.5
