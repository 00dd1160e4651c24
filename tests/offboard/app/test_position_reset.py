"""An estimator reset mid-line (EKF reset, GPS switch: LOCAL_POSITION_NED steps by
metres between two samples while the velocity says the vehicle barely moved) is
recognised as a reset, not as a tracking error: the flight re-anchors (the step is
taken out of the position, the reference stays over the same ground) and the
command is what it would have been without the reset; no lunge. Pure: two ticks
side by side, one fed the step."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.app.supervisor import Do, Outcome
from offboard.state import VehicleState
from tests.offboard.app.test_tick import (
    IN_FLIGHT,
    PERIOD_S,
    make_profile,
    make_tick,
    take_off,
    tick_at,
)

STEP = np.array([4.0, -3.0, 0.5])  # 5.02 m: a GPS switch with a height reset


def hovering(t: float, x: float = 0.0, vx: float = 0.0) -> VehicleState:
    return VehicleState(
        t, t, np.array([x, 0.0, 1.0]), np.array([vx, 0.0, 0.0]),
        np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), t,
    )  # fmt: skip


def fly(tick, t0: float, seconds: float, state_at):
    outs = []
    t = t0
    for _ in range(round(seconds / PERIOD_S)):
        t += PERIOD_S
        outs.append(tick_at(tick, t, state_at(t), **IN_FLIGHT))
    return outs


def test_a_position_step_mid_flight_is_reanchored_and_the_command_does_not_lunge():
    plain, reset = make_tick(), make_tick()
    _, t0 = take_off(plain, hovering(0.0))
    take_off(reset, hovering(0.0))
    t_step = t0 + 0.5
    before = fly(plain, t0, 2.0, hovering)
    after = fly(reset, t0, 2.0, lambda t: hovering(t) if t < t_step else _moved(hovering(t)))
    assert all(o.do is Do.FLY for o in after)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_allclose(b.command.force_world_n, a.command.force_world_n, atol=1e-9)
        np.testing.assert_allclose(b.target.q_frd_to_ned, a.target.q_frd_to_ned, atol=1e-12)
    events = [text for o in after for _, kind, text in o.events if kind == "position_reset"]
    assert len(events) == 1 and "re-anchored" in events[0] and "5.02 m" in events[0]
    np.testing.assert_allclose(reset.position_shift_enu_m, STEP)


def _moved(state: VehicleState) -> VehicleState:
    return VehicleState(
        state.vehicle_time_s, state.received_s, state.position_enu_m + STEP,
        state.velocity_enu_mps, state.q_body_to_enu, state.omega_body_flu_radps,
        state.attitude_vehicle_time_s,
    )  # fmt: skip


def test_without_the_detector_the_step_would_be_a_tracking_error():
    """The step is what the tracking limit would judge (a control fault after 1 s)."""
    tick = make_tick(make_profile("failsafe.position_jump_m=100"))
    _, t0 = take_off(tick, hovering(0.0))
    t_step = t0 + 0.5
    outs = fly(tick, t0, 2.0, lambda t: hovering(t) if t < t_step else _moved(hovering(t)))
    assert outs[-1].do is Do.HAND_BACK
    assert outs[-1].decision.outcome is Outcome.CONTROL_FAULT


def test_a_fast_but_physical_motion_is_not_a_reset():
    tick = make_tick()
    _, t0 = take_off(tick, hovering(0.0))
    # 9 m/s along x, positions consistent with the velocity
    outs = fly(tick, t0, 0.3, lambda t: hovering(t, x=9.0 * (t - t0), vx=9.0))
    assert not [e for o in outs for e in o.events if e[1] == "position_reset"]
    assert tick.position_shift_enu_m is None


@pytest.mark.parametrize("action", ["land", "hold"])
def test_a_reset_hands_back_when_the_profile_says_so(action):
    tick = make_tick(make_profile(f"failsafe.on_position_reset={action}"))
    _, t0 = take_off(tick, hovering(0.0))
    t_step = t0 + 0.3
    outs = fly(tick, t0, 0.5, lambda t: hovering(t) if t < t_step else _moved(hovering(t)))
    ended = [o for o in outs if o.do is Do.HAND_BACK]
    assert ended and ended[0].decision.action == action
    assert ended[0].decision.outcome is Outcome.VEHICLE_NAVIGATION
    assert ended[0].target is None
