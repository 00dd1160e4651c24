"""The flight envelope on the vehicle's measured state: a vehicle rolled far past the
tilt limit, an attitude that does not follow the setpoint or a position far off the
reference hands the flight back (``control_fault``, its own exit code).

The defect this guards: AIPI-SMC on real PX4 reached ~91 degrees of roll and 40 m of
cross-track error and still ended "completed": the setpoint guard bounds what we ask
for (clamped to ``limits.max_tilt_deg``, so it never fired), and nothing judged what
the vehicle did.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from offboard.app.supervisor import Do, Outcome, Snapshot
from offboard.app.tick import TickInput
from offboard.frames import quat_from_euler
from offboard.profile import Profile
from offboard.state import VehicleState
from tests.offboard.app.test_supervisor import FLYING, airborne, snap, supervisor
from tests.offboard.app.test_tick import (
    IN_FLIGHT,
    PERIOD_S,
    make_profile,
    make_tick,
    take_off,
    tick_at,
)


def rolled(roll_rad: float, t: float, x: float = 0.0, z: float = 1.0) -> VehicleState:
    return VehicleState(
        t,
        t,
        np.array([x, 0.0, z]),
        np.zeros(3),
        quat_from_euler(roll_rad, 0.0, 0.0),
        np.zeros(3),
        t,
    )


def fly_until_hand_back(tick, t0: float, state_at, seconds: float = 3.0):
    """Tick the flight with ``state_at(t)`` until it hands back; (output, time)."""
    t = t0
    while t < t0 + seconds:
        t += PERIOD_S
        out = tick_at(tick, t, state_at(t), **IN_FLIGHT)
        if out.do is Do.HAND_BACK:
            return out, t
        assert out.target is not None  # flying on: every tick sends a checked setpoint
    return None, t


def test_a_vehicle_rolled_past_the_tilt_limit_is_handed_back_with_its_own_outcome():
    """The firmware campaign's case: the vehicle rolls to 91 degrees while our setpoint
    stays inside the 30 degree limit. Before the envelope this flew on to 'completed'."""
    tick = make_tick()
    _, t0 = take_off(tick)
    t_roll = t0 + 0.5
    out, t = fly_until_hand_back(
        tick, t0, lambda t: rolled(math.radians(91.0) if t >= t_roll else 0.0, t)
    )
    assert out is not None, "a vehicle at 91 degrees of roll flew on"
    assert out.decision.outcome is Outcome.CONTROL_FAULT
    assert out.decision.outcome.exit_code == 7  # its own code
    assert out.decision.action == "hold"  # make_profile: failsafe.on_control_fault
    assert "tilt" in out.decision.reason
    # within the profile's time beyond the limit (0.05 s) and a tick or two
    assert t - t_roll <= tick.profile.failsafe.vehicle_tilt_s + 3 * PERIOD_S
    assert out.target is None and out.command is None  # nothing more is sent
    assert tick.pump_on is False


def test_a_tilt_within_the_limit_flies_on():
    tick = make_tick()
    _, t0 = take_off(tick)
    # the default limit is limits.max_tilt_deg + 15 = 45 degrees
    out, _ = fly_until_hand_back(tick, t0, lambda t: rolled(math.radians(40.0), t), 1.0)
    assert out is None


def test_a_short_tilt_spike_is_not_a_fault():
    tick = make_tick()
    _, t0 = take_off(tick)
    spike = (t0 + 0.3, t0 + 0.3 + 0.03)  # 0.03 s, below failsafe.vehicle_tilt_s
    out, _ = fly_until_hand_back(
        tick, t0, lambda t: rolled(math.radians(70.0) if spike[0] <= t < spike[1] else 0.0, t), 1.0
    )
    assert out is None


def test_a_position_far_off_the_reference_is_handed_back():
    # a step this size is an estimator reset to the jump detector: judged here alone
    tick = make_tick(make_profile("failsafe.position_jump_m=100"))
    _, t0 = take_off(tick)
    # 40 m off the hover reference (the campaign's cross-track error), level
    out, t = fly_until_hand_back(tick, t0, lambda t: rolled(0.0, t, x=40.0 if t > t0 + 0.2 else 0))
    assert out is not None
    assert out.decision.outcome is Outcome.CONTROL_FAULT
    assert "tracking error" in out.decision.reason
    assert t - (t0 + 0.2) <= tick.profile.failsafe.tracking_error_s + 3 * PERIOD_S


@pytest.mark.parametrize(
    ("fields", "word"),
    [
        ({"attitude_error_rad": math.radians(40.0)}, "attitude"),
        ({"tracking_error_m": 8.0}, "tracking"),
        ({"tilt_rad": math.nan}, "tilt"),
    ],
)
def test_the_supervisor_hands_back_a_sustained_envelope_breach(fields, word):
    sup = airborne()
    hold_s = 1.0  # attitude_error_s and tracking_error_s; the tilt's is shorter
    decisions = [sup.step(snap(10.0 + k * 0.1, **FLYING, **fields)) for k in range(12)]
    ended = [k for k, d in enumerate(decisions) if d.do is Do.HAND_BACK]
    assert ended, f"{fields} never handed back"
    first = ended[0]
    assert first * 0.1 <= hold_s + 1e-9
    assert decisions[first].outcome is Outcome.CONTROL_FAULT
    assert word in decisions[first].reason
    assert all(d.do is Do.FLY for d in decisions[:first])


def test_an_attitude_error_that_comes_and_goes_is_not_a_fault():
    sup = airborne()
    for k in range(40):
        error = math.radians(40.0) if k % 8 < 4 else 0.0  # 0.4 s on, 0.4 s off
        assert sup.step(snap(10.0 + k * 0.1, **FLYING, attitude_error_rad=error)).do is Do.FLY


def test_the_envelope_is_not_judged_in_the_touchdown():
    sup = airborne()
    landing = {**FLYING, "plan_phase": "landed", "height_above_ground_m": 0.1}
    assert sup.step(snap(20.0, **landing)).do is Do.TOUCHDOWN
    for k in range(20):
        d = sup.step(snap(20.1 + k * 0.1, **landing, tracking_error_m=9.0, vertical_speed_mps=0.5))
        assert d.do is Do.TOUCHDOWN


def test_a_tilt_limit_below_the_setpoint_limit_is_refused_naming_the_field():
    profile = make_profile()
    data = profile.model_dump()
    data["failsafe"]["max_vehicle_tilt_deg"] = 20.0  # limits.max_tilt_deg is 30
    with pytest.raises(ValidationError, match=r"failsafe\.max_vehicle_tilt_deg"):
        Profile.model_validate(data)


def test_the_tilt_limit_defaults_above_the_setpoint_limit():
    profile = supervisor().profile
    assert profile.max_vehicle_tilt_rad == pytest.approx(
        math.radians(profile.limits.max_tilt_deg + 15.0)
    )


def _tick_with(tick, t, state, **inputs):
    snapshot = Snapshot(now=t, wall_s=t, **IN_FLIGHT)  # type: ignore[arg-type]
    return tick.update(TickInput(snapshot, state, **inputs))


def test_the_attitude_is_judged_against_what_the_autopilot_reports_flying():
    """ATTITUDE_TARGET says level, the vehicle hangs at 40 degrees (inside the tilt
    limit): it does not follow, and the flight is handed back after attitude_error_s."""
    tick = make_tick()
    _, t0 = take_off(tick)
    level = quat_from_euler(0.0, 0.0, 0.0)
    t, out = t0, None
    while t < t0 + 2.0:
        t += PERIOD_S
        out = _tick_with(tick, t, rolled(math.radians(40.0), t), autopilot_attitude_target=level)
        if out.do is Do.HAND_BACK:
            break
    assert out is not None and out.do is Do.HAND_BACK
    assert "attitude not following" in out.decision.reason
    assert t - t0 == pytest.approx(tick.profile.failsafe.attitude_error_s, abs=3 * PERIOD_S)


def test_over_a_slow_link_our_own_setpoint_is_not_the_yardstick():
    """A round trip of a second: the setpoint last sent has not reached the vehicle yet,
    so without the autopilot's report there is no attitude judgement (the tilt and the
    tracking limits still hold)."""
    tick = make_tick()
    _, t0 = take_off(tick)
    t = t0
    while t < t0 + 2.0:
        t += PERIOD_S
        out = _tick_with(tick, t, rolled(math.radians(40.0), t), round_trip_s=1.0)
        assert out.do is Do.FLY
