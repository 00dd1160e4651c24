"""The setpoint encoder against physical cases: what the autopilot will do with it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.autopilot.setpoints import attitude_target_message, position_target_message
from offboard.frames import quat_from_euler, quat_to_rotation_matrix
from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink import new_mavlink
from offboard.wire import BODY_RATES_IGNORE, attitude_target

FACING_NORTH = math.pi / 2  # ENU yaw: zero faces east, counter-clockwise positive


def _wire(q_body_to_enu: np.ndarray, thrust: float = 0.5):
    """Pack and parse, as the autopilot receives it."""
    packer = new_mavlink()
    msg = attitude_target_message(attitude_target(q_body_to_enu, thrust), 12.345, 1, 1)
    return packer.parse_char(msg.pack(packer))


def _frd_to_ned(wire_msg) -> np.ndarray:
    return quat_to_rotation_matrix(np.array(wire_msg.q))


def test_level_facing_east_is_yaw_90_in_ned():
    m = _wire(quat_from_euler(0.0, 0.0, 0.0))
    nose_ned = _frd_to_ned(m) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(nose_ned, [0.0, 1.0, 0.0], atol=1e-6)  # NED y is east


def test_level_facing_north_is_identity_in_ned():
    m = _wire(quat_from_euler(0.0, 0.0, FACING_NORTH))
    np.testing.assert_allclose(_frd_to_ned(m), np.eye(3), atol=1e-6)


def test_pitch_forward_tilts_the_nose_down_and_the_thrust_forward():
    pitch = math.radians(15.0)  # FLU: positive pitch is nose down
    m = _wire(quat_from_euler(0.0, pitch, FACING_NORTH))
    r = _frd_to_ned(m)
    nose_ned = r @ np.array([1.0, 0.0, 0.0])
    assert nose_ned[0] == pytest.approx(math.cos(pitch), abs=1e-6)  # still pointing north
    assert nose_ned[2] == pytest.approx(math.sin(pitch), abs=1e-6)  # NED z down: nose below horizon
    # thrust acts along body -z (FRD): up, tilted north, so the vehicle accelerates forward
    thrust_ned = r @ np.array([0.0, 0.0, -1.0])
    assert thrust_ned[2] < 0.0
    assert thrust_ned[0] == pytest.approx(math.sin(pitch), abs=1e-6)


def test_roll_right_tilts_the_thrust_to_the_right():
    m = _wire(quat_from_euler(math.radians(10.0), 0.0, FACING_NORTH))
    thrust_ned = _frd_to_ned(m) @ np.array([0.0, 0.0, -1.0])
    assert thrust_ned[1] > 0.0  # facing north, right is east (NED +y)


def test_thrust_goes_out_as_given_and_rates_are_ignored():
    m = _wire(quat_from_euler(0.0, 0.0, 0.0), thrust=0.62)
    assert m.thrust == pytest.approx(0.62)
    assert m.type_mask == BODY_RATES_IGNORE
    assert m.time_boot_ms == 12345
    assert float(np.linalg.norm(m.q)) == pytest.approx(1.0, abs=1e-6)


def test_position_target_is_ned_with_yaw_from_north():
    msg = position_target_message(
        np.array([1.0, 2.0, 3.0]),  # 1 m east, 2 m north, 3 m up
        np.array([0.5, 0.0, -0.2]),
        np.zeros(3),
        0.0,  # facing east
        1,
        1,
        12.345,  # the state's vehicle time: the lockstep relay reads it as the echo
    )
    assert msg.time_boot_ms == 12345
    assert (msg.x, msg.y, msg.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((0.0, 0.5, 0.2))
    assert msg.yaw == pytest.approx(math.pi / 2)
    assert msg.coordinate_frame == mav.MAV_FRAME_LOCAL_NED


@pytest.mark.parametrize("bad", ["position", "yaw"])
def test_position_target_refuses_non_finite(bad):
    position = np.array([math.nan, 0.0, 1.0]) if bad == "position" else np.zeros(3)
    yaw = math.nan if bad == "yaw" else 0.0
    with pytest.raises(ValueError, match="non-finite"):
        position_target_message(position, np.zeros(3), np.zeros(3), yaw, 1, 1)
