"""Every transition of the flight supervisor, table-driven, without a vehicle or a clock."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from offboard.app.supervisor import (
    DISARM_CONFIRM_TIMEOUT_S,
    DISARM_DELAY_S,
    Do,
    EngageStatus,
    FlightSupervisor,
    Outcome,
    Phase,
    Snapshot,
)
from offboard.estimation import TankFault
from offboard.profile import Profile, load_profile

REPO = Path(__file__).resolve().parents[3]

PRESTREAM_S = 1.5


def make_profile(**sections) -> Profile:
    profile = load_profile(REPO / "configs" / "sim-px4")  # geofence 120 m radius, 20 m high
    updates = {}
    for section, fields in sections.items():
        updates[section] = getattr(profile, section).model_copy(update=fields)
    return profile.model_copy(update=updates)


def supervisor(vehicle_clock: bool = False, **sections) -> FlightSupervisor:
    sections.setdefault("autopilot", {})
    sections["autopilot"] = {"offboard_prestream_s": PRESTREAM_S, **sections["autopilot"]}
    return FlightSupervisor(make_profile(**sections), vehicle_clock=vehicle_clock)


def snap(now: float, **fields) -> Snapshot:
    fields.setdefault("wall_s", now)
    fields.setdefault("armed", False)
    return Snapshot(now=now, **fields)


FLYING = {"armed": True, "engaged": True, "plan_phase": "mission", "height_above_ground_m": 3.0}


def airborne(sup: FlightSupervisor | None = None, t: float = 10.0) -> FlightSupervisor:
    """A supervisor that has pre-streamed, engaged and taken off at ``t``."""
    sup = sup or supervisor()
    assert sup.step(snap(t - 2.0)).do is Do.PRESTREAM
    assert sup.step(snap(t - 2.0 + PRESTREAM_S)).do is Do.START_ENGAGE
    assert sup.step(snap(t - 0.1, engage=EngageStatus.RUNNING)).do is Do.PRESTREAM
    assert sup.step(snap(t, engage=EngageStatus.DONE, armed=True, engaged=True)).do is Do.TAKE_OFF
    assert sup.phase is Phase.FLYING and sup.armed_once
    return sup


# --- before take-off ------------------------------------------------------------------


def test_prestream_runs_its_time_before_engaging():
    sup = supervisor()
    assert sup.step(snap(0.0)).do is Do.PRESTREAM
    assert sup.step(snap(PRESTREAM_S - 0.01)).do is Do.PRESTREAM
    assert sup.step(snap(PRESTREAM_S)).do is Do.START_ENGAGE
    assert sup.phase is Phase.ENGAGING
    assert sup.step(snap(PRESTREAM_S + 0.01, engage=EngageStatus.RUNNING)).do is Do.PRESTREAM


AIRBORNE = {"arming": "pilot", "takeoff": "airborne", "landing": "hold"}


def test_airborne_take_over_of_a_vehicle_on_the_ground_is_refused_before_engaging():
    sup = supervisor(flight=AIRBORNE)
    assert sup.step(snap(0.0, armed=True, on_ground=True)).do is Do.PRESTREAM
    decision = sup.step(snap(PRESTREAM_S, armed=True, on_ground=True))
    assert (decision.do, decision.outcome, decision.action) == (
        Do.HAND_BACK,
        Outcome.REFUSED,
        None,
    )
    assert "on the ground" in decision.reason and not sup.armed_once


@pytest.mark.parametrize("on_ground", [False, None])  # in the air, or not reported
def test_airborne_take_over_engages_a_vehicle_in_the_air(on_ground):
    sup = supervisor(flight=AIRBORNE)
    sup.step(snap(0.0, armed=True, on_ground=on_ground))
    assert sup.step(snap(PRESTREAM_S, armed=True, on_ground=on_ground)).do is Do.START_ENGAGE


def test_take_off_starts_the_flight_clock():
    sup = airborne(t=10.0)
    assert sup.flight_time_s(10.0) == 0.0
    assert sup.flight_time_s(12.5) == pytest.approx(2.5)


def test_failed_engage_is_a_refusal():
    sup = supervisor()
    sup.step(snap(0.0))
    sup.step(snap(PRESTREAM_S))
    decision = sup.step(
        snap(2.0, engage=EngageStatus.FAILED, engage_error="mode change refused (denied)")
    )
    assert decision.do is Do.HAND_BACK
    assert decision.outcome is Outcome.REFUSED and decision.action is None
    assert decision.reason == "engage failed: mode change refused (denied)"


def test_vehicle_clock_waits_for_the_first_telemetry():
    sup = supervisor(vehicle_clock=True)
    assert sup.step(snap(0.0, telemetry_fresh=False, state_age_s=0.5)).do is Do.SKIP


GROUND_STALLS = [
    # (name, snapshot fields that make the tick a stall)
    ("telemetry stale", {"state_age_s": 0.5}),
    ("vehicle time lags", {"vehicle_age_s": 0.5}),
    ("heartbeat lost", {"heartbeat_age_s": 3.5}),
    ("loop paused", {"loop_gap_s": 0.5}),
]


@pytest.mark.parametrize(("name", "stall"), GROUND_STALLS, ids=[g[0] for g in GROUND_STALLS])
@pytest.mark.parametrize("engage", [EngageStatus.NOT_STARTED, EngageStatus.RUNNING])
def test_a_stall_before_take_off_restarts_the_prestream(name, stall, engage):
    sup = supervisor()
    sup.step(snap(0.0))
    if engage is EngageStatus.RUNNING:
        assert sup.step(snap(PRESTREAM_S)).do is Do.START_ENGAGE
    decision = sup.step(snap(2.0, engage=engage, **stall))
    assert decision.do is Do.RESTART_PRESTREAM
    assert sup.phase is Phase.PRESTREAM
    # the pre-stream counts again from the first good tick after the stall
    assert sup.step(snap(3.0)).do is Do.PRESTREAM
    assert sup.step(snap(3.0 + PRESTREAM_S - 0.01)).do is Do.PRESTREAM
    assert sup.step(snap(3.0 + PRESTREAM_S)).do is Do.START_ENGAGE


def test_lost_telemetry_before_take_off_restarts_the_prestream_in_lockstep():
    sup = supervisor(vehicle_clock=True)
    sup.step(snap(0.0))
    sup.step(snap(PRESTREAM_S))  # engaging
    decision = sup.step(snap(PRESTREAM_S, telemetry_fresh=False, state_age_s=1.2))
    assert decision.do is Do.RESTART_PRESTREAM
    assert "telemetry lost before take-off" in decision.reason


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"state_age_s": 10.5}, "telemetry stale"),
        ({"telemetry_fresh": False, "state_age_s": 10.5}, "telemetry lost before take-off"),
        ({"heartbeat_age_s": 10.5}, "heartbeat lost"),
    ],
)
def test_a_stall_beyond_the_patience_ends_the_attempt(fields, reason):
    sup = supervisor(autopilot={"ground_stall_patience_s": 10.0})
    sup.step(snap(0.0))
    decision = sup.step(snap(2.0, **fields))
    assert decision.do is Do.HAND_BACK
    assert decision.outcome is Outcome.ABORTED and decision.action is None
    assert reason in decision.reason


def test_stop_before_take_off_aborts_without_hand_back():
    sup = supervisor()
    sup.step(snap(0.0))
    decision = sup.step(snap(0.5, stop_reason="signal SIGINT"))
    assert (decision.do, decision.outcome, decision.action) == (Do.HAND_BACK, Outcome.ABORTED, None)


def test_pilot_abort_before_arming_hands_nothing_back():
    sup = supervisor()
    sup.step(snap(0.0))
    decision = sup.step(snap(0.5, abort_reason="pilot abort: the ground station's abort"))
    assert (decision.do, decision.outcome, decision.action) == (Do.HAND_BACK, Outcome.ABORTED, None)


def test_watchdog_before_arming_is_an_abort():
    sup = supervisor()
    sup.step(snap(0.0))
    decision = sup.step(snap(0.5, watchdog_reason="setpoint watchdog: no setpoint for 300 ms"))
    assert (decision.do, decision.outcome) == (Do.HAND_BACK, Outcome.ABORTED)


# --- in the air -----------------------------------------------------------------------

AIR_FAILSAFES = [
    # (snapshot fields, expected action, outcome, reason fragment)
    ({"state_age_s": 0.5}, "land", Outcome.HANDED_BACK, "telemetry stale"),
    ({"vehicle_age_s": 0.5}, "land", Outcome.HANDED_BACK, "telemetry stale"),
    ({"telemetry_fresh": False}, "land", Outcome.HANDED_BACK, "telemetry lost (no position)"),
    ({"heartbeat_age_s": 3.5}, "land", Outcome.HANDED_BACK, "heartbeat lost"),
    ({"stop_reason": "signal SIGTERM"}, "hold", Outcome.HANDED_BACK, "SIGTERM"),
    ({"abort_reason": "pilot abort: RC7 switched off"}, "hold", Outcome.HANDED_BACK, "RC7"),
    ({"watchdog_reason": "setpoint watchdog"}, None, Outcome.HANDED_BACK, "watchdog"),
    ({"distance_from_start_m": 121.0}, "return", Outcome.HANDED_BACK, "geofence: 121.0 m"),
    ({"height_above_ground_m": 21.0}, "return", Outcome.HANDED_BACK, "geofence: height"),
    ({"height_above_ground_m": -1.5}, "return", Outcome.HANDED_BACK, "geofence: height"),
]


def test_geofence_heights_are_above_the_ground_not_the_engage_point():
    # taken over at 2.5 m, the reference climbs: 1.5 m below the engage point is still
    # 1 m above the ground, inside the fence
    sup = airborne()
    fields = {**FLYING, "height_above_ground_m": 1.0, "height_above_start_m": -1.5}
    assert sup.step(snap(11.0, **fields)).do is Do.FLY


@pytest.mark.parametrize("phase", ["land", "landed"])
def test_the_geofence_floor_does_not_fire_on_the_landing(phase):
    # PX4's estimate of the ground drifts by a metre over a flight; the descent to it
    # is the plan, the ceiling still holds
    sup = airborne()
    fields = {**FLYING, "plan_phase": phase, "height_above_ground_m": -1.5}
    assert sup.step(snap(11.0, **fields)).do is not Do.HAND_BACK
    fields["height_above_ground_m"] = 21.0
    assert sup.step(snap(11.1, **fields)).do is Do.HAND_BACK


@pytest.mark.parametrize(("fields", "action", "outcome", "reason"), AIR_FAILSAFES)
def test_failsafes_in_the_air_hand_back_with_the_profile_action(fields, action, outcome, reason):
    sup = airborne()
    decision = sup.step(snap(11.0, **{**FLYING, **fields}))
    assert decision.do is Do.HAND_BACK
    assert (decision.action, decision.outcome) == (action, outcome)
    assert reason in decision.reason


def test_a_loop_pause_in_the_air_is_left_to_the_watchdog():
    sup = airborne()
    assert sup.step(snap(11.0, loop_gap_s=0.5, **FLYING)).do is Do.FLY


def test_geofence_disabled_flies_on():
    sup = airborne(supervisor(geofence={"enabled": False}))
    assert sup.step(snap(11.0, distance_from_start_m=500.0, **FLYING)).do is Do.FLY


@pytest.mark.parametrize(("engaged", "armed"), [(False, True), (True, False)])
def test_pilot_takeover_needs_the_grace_period(engaged, armed):
    sup = airborne()
    fields = {**FLYING, "engaged": engaged, "armed": armed, "mode_name": "POSCTL"}
    assert sup.step(snap(11.0, wall_s=11.0, **fields)).do is Do.FLY
    assert sup.step(snap(11.05, wall_s=11.05, **fields)).do is Do.FLY
    decision = sup.step(snap(11.2, wall_s=11.2, **fields))
    assert decision.do is Do.HAND_BACK
    assert decision.outcome is Outcome.PILOT_TOOK_OVER and decision.action is None
    assert decision.reason == "pilot or autopilot took over (mode POSCTL)"


def test_a_takeover_blip_shorter_than_the_grace_is_forgiven():
    sup = airborne()
    assert sup.step(snap(11.0, wall_s=11.0, **{**FLYING, "engaged": False})).do is Do.FLY
    assert sup.step(snap(11.05, wall_s=11.05, **FLYING)).do is Do.FLY
    assert sup.step(snap(11.3, wall_s=11.3, **{**FLYING, "engaged": False})).do is Do.FLY


def test_mission_end_hands_back_when_the_autopilot_lands():
    sup = airborne(supervisor(flight={"landing": "land"}))
    decision = sup.step(snap(30.0, **{**FLYING, "plan_phase": "hold"}))
    assert (decision.do, decision.action, decision.outcome) == (
        Do.HAND_BACK,
        "land",
        Outcome.COMPLETED,
    )


def test_tank_fault_warns_once_and_flies_on():
    sup = airborne()
    first = sup.step(snap(11.0, tank_fault=TankFault.STUCK, **FLYING))
    assert first.do is Do.FLY
    assert first.events == (("tank_fault", "stuck: mass from the pump model"),)
    assert sup.step(snap(11.1, tank_fault=TankFault.STUCK, **FLYING)).events == ()


def test_tank_fault_hands_back_when_the_profile_says_so():
    sup = airborne(supervisor(failsafe={"on_tank_fault": "land"}))
    decision = sup.step(snap(11.0, tank_fault=TankFault.STUCK, **FLYING))
    assert (decision.do, decision.action) == (Do.HAND_BACK, "land")
    assert decision.events  # the fault is still recorded


# --- touchdown and disarm -------------------------------------------------------------

ON_GROUND = {**FLYING, "plan_phase": "landed", "height_above_ground_m": 0.1}


def landed(t: float = 40.0, hold_s: float = 1.0) -> FlightSupervisor:
    sup = airborne(supervisor(flight={"touchdown_hold_s": hold_s}))
    first = sup.step(snap(t, **ON_GROUND))
    assert first.do is Do.TOUCHDOWN
    assert first.events == (("touchdown", "ground contact (low and still); thrust down"),)
    assert sup.phase is Phase.TOUCHDOWN
    decision = sup.step(snap(t + hold_s, **ON_GROUND))
    assert decision.do is Do.LANDED and decision.events == (("landed", "landed; disarming"),)
    assert sup.phase is Phase.LANDED
    return sup


@pytest.mark.parametrize("moving", [{"vertical_speed_mps": -0.5}, {"height_above_ground_m": 0.4}])
def test_touchdown_needs_low_and_slow_for_the_hold_time(moving):
    sup = airborne()
    assert sup.step(snap(40.0, **ON_GROUND)).do is Do.TOUCHDOWN
    assert sup.step(snap(40.6, **{**ON_GROUND, **moving})).do is Do.TOUCHDOWN  # bounced
    assert sup.step(snap(40.7, **ON_GROUND)).do is Do.TOUCHDOWN  # the hold starts again
    assert sup.step(snap(41.5, **ON_GROUND)).do is Do.TOUCHDOWN
    assert sup.step(snap(41.7, **ON_GROUND)).do is Do.LANDED


def test_high_or_fast_in_the_landing_is_not_ground_contact():
    sup = airborne()
    descending = {**FLYING, "plan_phase": "land", "height_above_ground_m": 0.1}
    assert sup.step(snap(40.0, **{**descending, "vertical_speed_mps": -0.6})).do is Do.FLY
    assert sup.step(snap(40.1, **{**descending, "height_above_ground_m": 0.5})).do is Do.FLY
    # the land detector's "on ground" far above the ground is not believed
    assert sup.step(snap(40.2, **{**FLYING, "plan_phase": "land", "on_ground": True})).do is Do.FLY
    assert sup.phase is Phase.FLYING


def test_the_land_detector_marks_ground_contact_before_the_vehicle_is_still():
    sup = airborne(supervisor(flight={"touchdown_hold_s": 1.0}))
    contact = {
        **FLYING,
        "plan_phase": "land",
        "height_above_ground_m": 0.3,
        "vertical_speed_mps": -0.4,
        "on_ground": True,
    }
    decision = sup.step(snap(40.0, **contact))
    assert decision.do is Do.TOUCHDOWN
    assert decision.events == (("touchdown", "ground contact (land detector); thrust down"),)
    still = {**contact, "vertical_speed_mps": 0.0}
    assert sup.step(snap(40.1, **still)).do is Do.TOUCHDOWN
    assert sup.step(snap(41.1, **still)).do is Do.LANDED


def test_touchdown_does_not_finish_while_the_land_detector_says_airborne():
    sup = airborne(supervisor(flight={"touchdown_hold_s": 1.0}))
    assert sup.step(snap(40.0, **ON_GROUND)).do is Do.TOUCHDOWN
    assert sup.step(snap(41.5, **{**ON_GROUND, "on_ground": False})).do is Do.TOUCHDOWN
    assert sup.step(snap(41.6, **{**ON_GROUND, "on_ground": True})).do is Do.TOUCHDOWN
    assert sup.step(snap(42.6, **{**ON_GROUND, "on_ground": True})).do is Do.LANDED


def test_the_autopilot_disarming_after_contact_completes_the_flight():
    # PX4's land detector may confirm and disarm (COM_DISARM_LAND) before our own hold
    # is over, while its estimate still settles from the touchdown jolt
    sup = airborne(supervisor(flight={"touchdown_hold_s": 1.0}))
    assert sup.step(snap(40.0, **ON_GROUND)).do is Do.TOUCHDOWN
    settling = {**ON_GROUND, "vertical_speed_mps": -0.8, "on_ground": True}
    assert sup.step(snap(40.5, **settling)).do is Do.TOUCHDOWN
    decision = sup.step(snap(40.6, **{**settling, "armed": False}))
    assert (decision.do, decision.outcome) == (Do.COMPLETE, Outcome.COMPLETED)
    assert decision.reason == "landed and disarmed"


def test_a_disarm_in_the_air_is_still_a_take_over():
    sup = airborne()
    fields = {**FLYING, "armed": False, "mode_name": "POSCTL"}
    sup.step(snap(11.0, wall_s=11.0, **fields))
    assert sup.step(snap(11.2, wall_s=11.2, **fields)).outcome is Outcome.PILOT_TOOK_OVER


def test_a_land_detector_that_never_says_landed_is_overruled_by_the_motion():
    sup = airborne(supervisor(flight={"touchdown_hold_s": 1.0}))
    never = {**ON_GROUND, "on_ground": False}
    assert sup.step(snap(40.0, **never)).do is Do.TOUCHDOWN
    assert sup.step(snap(42.9, **never)).do is Do.TOUCHDOWN
    assert sup.step(snap(43.1, **never)).do is Do.TOUCHDOWN  # the hold starts here
    assert sup.step(snap(44.1, **never)).do is Do.LANDED


def test_the_end_of_the_mission_in_hold_is_a_completed_flight():
    sup = airborne(supervisor(flight={"landing": "hold", "takeoff": "airborne"}))
    assert sup.step(snap(20.0, **FLYING)).do is Do.FLY
    decision = sup.step(snap(30.0, **{**FLYING, "plan_phase": "hold"}))
    assert (decision.do, decision.action, decision.outcome) == (
        Do.HAND_BACK,
        "hold",
        Outcome.COMPLETED,
    )
    assert decision.outcome.exit_code == 0


def test_landed_idles_then_asks_to_disarm_once_then_completes():
    sup = landed(t=40.0)  # landed at 41.0
    assert sup.step(snap(41.0 + DISARM_DELAY_S - 0.01, **ON_GROUND)).do is Do.LANDED
    assert sup.step(snap(41.0 + DISARM_DELAY_S + 0.01, **ON_GROUND)).do is Do.DISARM
    assert sup.step(snap(41.6, **ON_GROUND)).do is Do.LANDED
    decision = sup.step(snap(41.7, **{**ON_GROUND, "armed": False, "engaged": False}))
    assert (decision.do, decision.outcome) == (Do.COMPLETE, Outcome.COMPLETED)
    assert decision.reason == "landed and disarmed"
    assert decision.events == (("disarmed", "flight complete"),)


def test_disarm_not_confirmed_completes_after_the_timeout():
    sup = landed(t=40.0)
    sup.step(snap(41.6, **ON_GROUND))
    decision = sup.step(snap(41.0 + DISARM_CONFIRM_TIMEOUT_S + 0.01, **ON_GROUND))
    assert (decision.do, decision.reason) == (Do.COMPLETE, "landed (disarm not confirmed)")


def test_disarm_after_landing_is_not_a_takeover():
    sup = landed(t=40.0)
    fields = {**ON_GROUND, "armed": True, "engaged": False}
    for t in (41.2, 41.4, 41.45):
        assert sup.step(snap(t, wall_s=t, **fields)).do in (Do.LANDED, Do.DISARM)


def test_no_heartbeat_is_not_a_disarm():
    sup = landed(t=40.0)
    assert sup.step(snap(42.0, **{**ON_GROUND, "armed": None})).do is not Do.COMPLETE
    assert math.isfinite(sup.flight_time_s(42.0))


def test_in_lockstep_a_slow_simulator_is_not_a_loop_stall():
    sup = supervisor(vehicle_clock=True)
    sup.step(snap(0.0))
    # a loaded machine: 0.6 s of wall time between two vehicle-clock ticks
    assert sup.step(snap(0.01, loop_gap_s=0.6)).do is Do.PRESTREAM
    assert sup.step(snap(0.02, loop_gap_s=1.5)).do is Do.RESTART_PRESTREAM


def test_a_field_fence_replaces_the_circle_around_the_start():
    sup = airborne()
    # 500 m from the start but inside the field's fence: flies on
    inside = {**FLYING, "distance_from_start_m": 500.0, "fence_outside_m": 0.0}
    assert sup.step(snap(11.0, **inside)).do is Do.FLY
    outside = {**inside, "fence_outside_m": 0.4, "fence_name": "field 'x' fence"}
    decision = sup.step(snap(11.1, **outside))
    assert decision.do is Do.HAND_BACK
    assert decision.action == "return"
    assert "0.4 m outside the field 'x' fence" in decision.reason
