"""The field workflow on the mock: a ground station arms and takes off with the
autopilot's own take-off, then offboard (pilot arming, airborne take-off, hand-back
in Hold) engages, flies a short pass and hands back. Lockstep once we stream."""

from __future__ import annotations

import asyncio

import pytest

from offboard.app.flight import Flight, Outcome
from offboard.missions import SprayPassConfig
from tests.offboard.ground_station import GroundStation
from tests.offboard.mock_harness import (
    free_udp_port,
    running_mock,
    sim_profile,
    vehicle_clock_options,
)
from tests.offboard.takeover_metrics import MAX_EXCURSION_M, MAX_THRUST_STEP, takeover_metrics

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier

TAKEOFF_ALT_M = 2.5  # PX4's MIS_TAKEOFF_ALT default; ArduPilot is told the same
# the pass flies at the pilot's take-off height: any excursion is the take-over's
PASS = SprayPassConfig(
    width_m=5.0, length_m=10.0, line_spacing_m=5.0, speed_mps=3.0, altitude_m=TAKEOFF_ALT_M,
    hold_s=1.0,
)  # fmt: skip
FIELD = {"arming": "pilot", "takeoff": "airborne", "landing": "hold"}


@pytest.mark.slow
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_pilot_takes_off_offboard_takes_over_bumplessly_and_hands_back(personality, tmp_path):
    gcs_port = free_udp_port()
    profile = sim_profile(personality, mission={"spray_pass": PASS}, flight=FIELD)
    async with running_mock(personality, tmp_path, ground_station_port=gcs_port) as (
        vehicle,
        _runner,
        url,
    ):
        gcs = GroundStation(f"udpin:127.0.0.1:{gcs_port}")
        try:
            await asyncio.to_thread(gcs.wait_heartbeat, 20.0)
            await asyncio.to_thread(gcs.take_off, personality, TAKEOFF_ALT_M, 60.0)
            gcs.start_heartbeat()
            result = await Flight(profile, vehicle_clock_options(tmp_path, url)).run()
            await asyncio.to_thread(gcs.listen, 1.0)
            in_hold = gcs.mode_is_hold(personality)
        finally:
            gcs.close()
        hover_param = vehicle.ap.hover_thrust_fraction()
        height_m = vehicle.plant.state.position_enu_m[2] - vehicle.ap.home_enu_m[2]
        armed = vehicle.ap.armed
    assert result.outcome is Outcome.COMPLETED, result.reason
    assert result.exit_code == 0 and result.reason == "mission complete"
    assert in_hold and armed and height_m > 1.5  # handed back in the air, the pilot lands
    checks = {c["name"]: c for c in result.summary["checks"]}
    assert "home (HOME_POSITION)" in checks["heights"]["detail"]
    assert checks["hover thrust"]["ok"], checks["hover thrust"]["detail"]
    metrics = takeover_metrics(result.record_dir)
    assert metrics.engage_z_m - vehicle.ap.home_enu_m[2] == pytest.approx(TAKEOFF_ALT_M, abs=0.4)
    assert metrics.excursion_m <= MAX_EXCURSION_M, metrics
    assert metrics.thrust_step <= MAX_THRUST_STEP, metrics
    # the thrust we stream before the switch is what the autopilot hovers with
    assert metrics.prestream_thrust == pytest.approx(hover_param, abs=MAX_THRUST_STEP)
    print(f"{personality}: {metrics}")
