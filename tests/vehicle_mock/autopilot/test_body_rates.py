"""SET_ATTITUDE_TARGET body rates as each firmware reads them beside an attitude.

PX4 (mavlink_receiver): with an attitude, roll and pitch rates are dropped and the yaw
rate becomes a yaw feed-forward about world up. ArduCopter (GCS_Mavlink): all three
rates or none - a partial set re-initialises guided - and AC_AttitudeControl adds them
to its attitude loop as feed-forward.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.frames import quat_enu_flu_to_ned_frd, quat_from_euler
from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import ready_ardupilot_guided, ready_px4_offboard
from vehicle_mock.autopilot.types import SetpointKind

RATES_FRD = (0.4, -0.3, 0.2)  # roll right, pitch nose down, yaw clockwise


def _send(h, type_mask: int, rates=RATES_FRD, thrust: float = 0.5) -> None:
    q = quat_enu_flu_to_ned_frd(quat_from_euler(0.0, 0.0, h.ap.estimate.yaw_rad))
    h.deliver(
        mav.MAVLink_set_attitude_target_message(
            0, 1, 1, type_mask, [float(v) for v in q], *rates, thrust
        )
    )


def _outer(h):
    return h.ap.attitude_thrust_from_setpoint(0.002, h.ap.estimate, h.ap.setpoint)


def test_px4_keeps_only_the_yaw_rate_beside_an_attitude(px4):
    ready_px4_offboard(px4, thrust=0.3)
    _send(px4, type_mask=0)
    sp = px4.ap.setpoint
    assert sp.kind is SetpointKind.ATTITUDE
    _q, _thrust, rate_sp, yaw_ff = _outer(px4)
    assert rate_sp is None  # the attitude loop runs on the attitude alone
    assert yaw_ff == pytest.approx(-0.2)  # FRD clockwise is FLU negative
    _send(px4, type_mask=0b100)  # yaw rate ignored: no feed-forward at all
    assert _outer(px4)[3] == 0.0


def test_px4_rates_without_attitude_need_roll_and_pitch(px4):
    ready_px4_offboard(px4, thrust=0.3)
    accepted = px4.vehicle.stats.setpoints_accepted
    _send(px4, type_mask=128 | 0b010)  # attitude ignored, pitch rate ignored
    assert px4.vehicle.stats.setpoints_accepted == accepted
    assert px4.ap.counters.rejected["attitude_target_rates_ill_defined"] == 1
    _send(px4, type_mask=128 | 0b100)  # roll and pitch given: a rates setpoint
    assert px4.ap.setpoint.kind is SetpointKind.RATES
    _q, _t, rate_sp, _ = _outer(px4)
    np.testing.assert_allclose(rate_sp, [0.4, 0.3, 0.0])


def test_ardupilot_adds_all_three_rates_as_feed_forward(ardupilot):
    ready_ardupilot_guided(ardupilot)
    ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 20)  # GUIDED_NOGPS
    _send(ardupilot, type_mask=0)
    sp = ardupilot.ap.setpoint
    np.testing.assert_allclose(sp.rates_flu_radps, [0.4, 0.3, -0.2])
    _q, _t, with_ff, _ = _outer(ardupilot)
    _send(ardupilot, type_mask=0b111)
    _q, _t, without, _ = _outer(ardupilot)
    assert without is None
    _send(ardupilot, type_mask=0)
    p_only = ardupilot.ap.attitude_ctrl.update(
        ardupilot.ap.estimate.q_body_to_enu, ardupilot.ap.setpoint.q_body_to_enu, 0.0
    )
    np.testing.assert_allclose(with_ff - p_only, [0.4, 0.3, -0.2], atol=1e-9)


def test_ardupilot_refuses_a_partial_set_of_rates(ardupilot):
    ready_ardupilot_guided(ardupilot)
    ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 20)
    _send(ardupilot, type_mask=0b011)  # yaw rate alone
    assert ardupilot.ap.counters.rejected["attitude_target_rates_ill_defined"] == 1
    assert ardupilot.ap.setpoint.kind is SetpointKind.NONE  # guided re-initialised
    assert not math.isnan(ardupilot.ap.hold_position_enu_m[0])
