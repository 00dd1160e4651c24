"""Frame conversions at the MAVLink boundary, checked with physical cases."""

import math

import numpy as np
import pytest

from offboard import frames

GRAVITY = 9.80665


def thrust_direction_world(q_body_to_world: np.ndarray) -> np.ndarray:
    """Unit thrust direction in ENU for a thrust along +z body (FLU)."""
    return frames.quat_to_rotation_matrix(q_body_to_world) @ np.array([0.0, 0.0, 1.0])


def test_pitching_forward_accelerates_forward_in_both_conventions():
    yaw_enu = 0.0  # facing east
    q = frames.quat_from_euler(0.0, math.radians(10), yaw_enu)  # nose down in FLU
    thrust = thrust_direction_world(q)
    assert thrust[0] > 0.1  # pushes east, i.e. forward
    _roll_ned, pitch_ned, yaw_ned = frames.euler_enu_flu_to_ned_frd(0.0, math.radians(10), yaw_enu)
    assert pitch_ned < 0  # nose down is negative pitch in FRD
    assert yaw_ned == pytest.approx(math.pi / 2)  # east is 90 deg in NED
    # The same physical attitude expressed in NED/FRD pushes towards NED +y (east).
    q_ned = frames.quat_enu_flu_to_ned_frd(q)
    thrust_ned = frames.quat_to_rotation_matrix(q_ned) @ np.array([0.0, 0.0, -1.0])
    assert thrust_ned[1] > 0.1
    np.testing.assert_allclose(frames.enu_to_ned(thrust), thrust_ned, atol=1e-12)


def test_rolling_right_wing_down_accelerates_right():
    q = frames.quat_from_euler(math.radians(10), 0.0, math.pi / 2)  # facing north
    thrust = thrust_direction_world(q)
    assert thrust[0] > 0.1  # right of north is east


def test_altitude_and_climb_flip_sign():
    position_enu = np.array([3.0, 4.0, 10.0])  # 3 m east, 4 m north, 10 m up
    np.testing.assert_allclose(frames.enu_to_ned(position_enu), [4.0, 3.0, -10.0])
    np.testing.assert_allclose(frames.ned_to_enu(frames.enu_to_ned(position_enu)), position_enu)


def test_yaw_rate_counter_clockwise_is_negative_in_frd():
    rate_flu = np.array([0.0, 0.0, 0.5])  # turning left seen from above
    np.testing.assert_allclose(frames.flu_to_frd(rate_flu), [0.0, 0.0, -0.5])


def test_quaternion_and_euler_conversions_agree():
    rng = np.random.default_rng(7)
    for _ in range(300):
        roll, pitch, yaw = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)
        q_enu = frames.quat_from_euler(roll, pitch, yaw)
        q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
        got = frames.euler_from_quat(q_ned)
        want = frames.euler_enu_flu_to_ned_frd(roll, pitch, yaw)
        assert got[0] == pytest.approx(want[0], abs=1e-9)
        assert got[1] == pytest.approx(want[1], abs=1e-9)
        assert abs(frames.wrap_pi(got[2] - want[2])) < 1e-9
        rotation_ned = frames.quat_to_rotation_matrix(q_ned)
        rotation_enu = frames.quat_to_rotation_matrix(q_enu)
        np.testing.assert_allclose(
            rotation_ned, frames.ENU_TO_NED @ rotation_enu @ frames.FLU_TO_FRD, atol=1e-12
        )
        back = frames.quat_ned_frd_to_enu_flu(q_ned)
        np.testing.assert_allclose(back, q_enu * np.sign(q_enu[0]), atol=1e-12)


def test_level_hover_has_identity_attitude_facing_east():
    q = frames.quat_from_euler(0.0, 0.0, 0.0)
    np.testing.assert_allclose(q, [1, 0, 0, 0])
    q_ned = frames.quat_enu_flu_to_ned_frd(q)
    assert frames.euler_from_quat(q_ned)[2] == pytest.approx(math.pi / 2)


def test_normalize_rejects_degenerate_quaternion():
    with pytest.raises(ValueError):
        frames.quat_normalize(np.array([0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError):
        frames.quat_normalize(np.array([np.nan, 0.0, 0.0, 1.0]))
