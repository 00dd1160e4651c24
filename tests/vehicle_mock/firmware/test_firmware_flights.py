"""Real PX4 v1.16 and ArduCopter 4.7 SITL fly the slosh plant with ``offboard``.

Both run as a user runs them (``vehicle-mock --firmware``, then ``offboard
--connect``), in lockstep with the plant and at most ``SPEEDUP`` x real time.
Margins are wide: these prove the loop is closed through real firmware
(boot, pre-arm, parameter checks, engage, spray, land, disarm), not tuning.
"""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from vehicle_mock.firmware.harness import REPO_ROOT, fly_once

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

# at most 3x real time; the companion relay holds the plant to offboard's setpoints, so a
# loaded machine slows the run down instead of letting offboard fall behind
SPEEDUP = 3.0
PROFILES = {
    "px4": REPO_ROOT / "configs/firmware/px4-offboard-short.toml",
    "ardupilot": REPO_ROOT / "configs/firmware/ardupilot-offboard-short.toml",
}
INSTANCES = {"px4": 11, "ardupilot": 12}
# PX4's attitude loop on the 34 kg plant lags its setpoints by ~0.2 s and the 6 kg slosh
# mode sits near its bandwidth; AIPI-SMC's gains (tuned on the mock) leave that loop
# marginal there, which benchmarks/firmware_loop.py measures. The tier proves the loop
# through each firmware with a controller that closes it on both.
CONTROLLERS = {"px4": "pid", "ardupilot": "aipi_smc"}
FULL_TANK_L = 16.0


def _flight_rows(run) -> list[dict]:
    assert run.record_dir is not None, run.describe()
    with open(run.record_dir / "flight.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def _fly(autopilot: str, tmp_path):
    """One flight. (It used to fly a second time when the first did not complete: PX4
    over the plant diverged once in about six runs, when the lockstep relay let
    offboard fly on state that had waited up to 0.6 s in its socket; the relay now
    holds the plant until the latest report is answered, docs/firmware.md.)"""
    return fly_once(
        autopilot,
        PROFILES[autopilot],
        tmp_path,
        controller=CONTROLLERS[autopilot],
        instance=INSTANCES[autopilot],
        speedup=SPEEDUP,
    )


def _assert_boot_references_agree(run) -> None:
    """Home, GPS and the estimator's local height agree on where the ground is: the
    geofence and the landing take their heights from there."""
    match = re.search(
        r"home alt ([-\d.]+) m, GPS alt ([-\d.]+) m, local height ([-\d.]+) m", run.vehicle_log
    )
    assert match, run.describe()
    home, gps, local = (float(v) for v in match.groups())
    assert abs(home - 488.0) < 1.0, run.describe()  # the plant's ground at the default home
    assert abs(gps - home) < 1.0, run.describe()
    assert abs(local) < 0.8, run.describe()  # seen within 0.3 m


def _assert_spray_pass(run, engage_mode: str) -> None:
    detail = run.describe()
    _assert_boot_references_agree(run)
    assert run.offboard_exit == 0, detail
    assert run.outcome == "completed", detail
    kinds = [(e["kind"], e["text"]) for e in run.summary["events"]]
    assert any(k == "engaged" and engage_mode in text for k, text in kinds), detail
    assert ("pump", "on") in kinds, detail
    assert any(k == "touchdown" for k, _ in kinds), detail
    # within a metre of the plan on real firmware (the mock gives ~0.04 m)
    assert run.summary["tracking"]["rms_pos_m"] < 1.0, detail
    # the firmware's own pump output drained the plant's tank
    stats = run.vehicle_stats
    assert stats["liquid_volume_l"] < FULL_TANK_L - 0.1, detail
    # the plant, not just the estimate, ended on the ground
    assert stats["position_enu_m"][2] < 0.3, detail
    # the tank level sensor's readings came (over MQTT on PX4, through ArduCopter's Lua
    # tank monitor as BATTERY_STATUS there) and the estimate followed the plant
    mqtt_readings = (stats.get("tank_sensor") or {}).get("published", 0)
    assert mqtt_readings + (stats.get("tank_battery_sets") or 0) > 100, detail
    flight_rows = _flight_rows(run)
    reported = np.array([float(r["tank_reported_l"] or "nan") for r in flight_rows])
    assert np.isfinite(reported).sum() > 100, detail
    final_estimate_l = float(flight_rows[-1]["tank_est_l"])
    assert abs(final_estimate_l - stats["liquid_volume_l"]) < 0.5, detail
    # no geofence margin was used up: the estimate's height never sank a
    # decimetre-scale below the start point the fence is taken from
    rows = [r for r in _flight_rows(run) if r["phase"] != "prestream"]
    z = np.array([float(r["z_m"]) for r in rows])
    start_z = run.summary["start_enu_m"][2]
    assert float(np.min(z - start_z)) > -0.5, detail


def test_px4_flies_a_spray_pass_over_the_plant_and_disarms(px4_available, tmp_path):
    run = _fly("px4", tmp_path)
    _assert_spray_pass(run, "OFFBOARD")
    checks = {c["name"]: c for c in run.summary["checks"]}
    # read back through PX4's own parameter protocol: Hold after stream loss
    assert checks["COM_OBL_RC_ACT"]["ok"] and checks["COM_OBL_RC_ACT"]["detail"].startswith("5")
    assert checks["COM_OF_LOSS_T"]["ok"], run.describe()
    assert run.vehicle_stats["actuator_timeouts"] == 0, run.describe()


def test_ardupilot_flies_a_spray_pass_over_the_plant_and_disarms(ardupilot_available, tmp_path):
    run = _fly("ardupilot", tmp_path)
    _assert_spray_pass(run, "GUIDED_NOGPS")
    checks = {c["name"]: c for c in run.summary["checks"]}
    # GUID_OPTIONS bit 3 (thrust, not climb rate) set through the parameter protocol
    assert checks["GUID_OPTIONS"]["ok"] and "8" in checks["GUID_OPTIONS"]["detail"]
    assert checks["SPRAY"]["ok"], run.describe()
