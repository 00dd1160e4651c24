"""Force -> attitude + thrust: exact inversion of eq. 14, clamps, never non-finite."""

import math

import numpy as np
import pytest

from offboard.control import (
    TiltThrustLimits,
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    force_to_attitude_thrust,
)
from offboard.frames import euler_from_quat, quat_to_rotation_matrix

WIDE = TiltThrustLimits(tilt_max_rad=math.radians(89.0), thrust_min_n=0.0, thrust_max_n=1e6)


@pytest.mark.parametrize("yaw", [0.0, 0.5, math.pi / 2, -2.5, math.pi - 1e-9])
def test_round_trip_reproduces_force(yaw):
    """R(q) e3 T == u for any u with u_z > 0, including yaw = 0 where the paper's formula
    divides by sin(psi)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        force = rng.normal(size=3) * 50.0
        force[2] = abs(force[2]) + 1.0
        if math.hypot(force[0], force[1]) > force[2] * math.tan(math.radians(88.0)):
            continue
        sp = force_to_attitude_thrust(force, yaw, WIDE)
        produced = quat_to_rotation_matrix(sp.q_body_to_enu) @ np.array([0.0, 0.0, sp.thrust_n])
        np.testing.assert_allclose(produced, force, atol=1e-9 * np.linalg.norm(force))
        np.testing.assert_allclose(sp.force_world_enu_n, force, atol=1e-9 * np.linalg.norm(force))
        assert not sp.saturated
        roll, pitch, yaw_q = euler_from_quat(sp.q_body_to_enu)
        assert roll == pytest.approx(sp.roll_rad, abs=1e-9)
        assert pitch == pytest.approx(sp.pitch_rad, abs=1e-9)
        assert math.cos(yaw_q - yaw) == pytest.approx(1.0, abs=1e-12)


def test_sign_conventions():
    """Forward (+x body at zero yaw) force pitches nose down (positive pitch); a force to
    the right (-y body) rolls right wing down (positive roll)."""
    forward = force_to_attitude_thrust(np.array([5.0, 0.0, 100.0]), 0.0, WIDE)
    assert forward.pitch_rad > 0.0 and forward.roll_rad == pytest.approx(0.0, abs=1e-12)
    right = force_to_attitude_thrust(np.array([0.0, -5.0, 100.0]), 0.0, WIDE)
    assert right.roll_rad > 0.0 and right.pitch_rad == pytest.approx(0.0, abs=1e-12)
    # Facing north (yaw 90 deg), a north force is forward: pitch, not roll.
    north = force_to_attitude_thrust(np.array([0.0, 5.0, 100.0]), math.pi / 2, WIDE)
    assert north.pitch_rad > 0.0 and north.roll_rad == pytest.approx(0.0, abs=1e-12)


def test_tilt_clamp_keeps_vertical_component():
    limits = TiltThrustLimits(tilt_max_rad=math.radians(30.0), thrust_min_n=10.0, thrust_max_n=600)
    sp = force_to_attitude_thrust(np.array([300.0, 200.0, 250.0]), 0.3, limits)
    produced = sp.force_world_enu_n
    assert sp.saturated
    assert produced[2] == pytest.approx(250.0)
    tilt = math.acos(math.cos(sp.roll_rad) * math.cos(sp.pitch_rad))
    assert tilt == pytest.approx(math.radians(30.0))
    # direction of the horizontal demand is kept
    assert math.atan2(produced[1], produced[0]) == pytest.approx(math.atan2(200.0, 300.0))


def test_thrust_clamps():
    limits = TiltThrustLimits(tilt_max_rad=math.radians(45.0), thrust_min_n=20.0, thrust_max_n=500)
    high = force_to_attitude_thrust(np.array([300.0, 0.0, 450.0]), 0.0, limits)
    assert high.saturated and high.thrust_n <= 500.0 + 1e-9
    assert high.force_world_enu_n[2] == pytest.approx(450.0)  # vertical first
    too_high = force_to_attitude_thrust(np.array([0.0, 0.0, 900.0]), 0.0, limits)
    assert too_high.thrust_n == pytest.approx(500.0)
    downward = force_to_attitude_thrust(np.array([10.0, 0.0, -50.0]), 0.0, limits)
    assert downward.saturated
    assert downward.thrust_n >= 20.0 - 1e-9
    assert downward.force_world_enu_n[2] > 0.0


SPECIALS = [0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan]


def test_never_non_finite_on_garbage():
    limits = TiltThrustLimits(tilt_max_rad=math.radians(35.0), thrust_min_n=5.0, thrust_max_n=400)
    rng = np.random.default_rng(7)
    cases = [np.array([a, b, c]) for a in SPECIALS for b in SPECIALS[::2] for c in SPECIALS]
    cases += [rng.normal(size=3) * 10.0 ** rng.uniform(-8, 8) for _ in range(500)]
    yaws = [0.0, 1.0, math.nan, math.inf, -1e12]
    for index, force in enumerate(cases):
        sp = force_to_attitude_thrust(force, yaws[index % len(yaws)], limits)
        values = [*sp.q_body_to_enu, sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust_n]
        assert all(math.isfinite(v) for v in values), (force, sp)
        assert 5.0 - 1e-9 <= sp.thrust_n <= 400.0 + 1e-9
        tilt = math.acos(min(1.0, math.cos(sp.roll_rad) * math.cos(sp.pitch_rad)))
        assert tilt <= math.radians(35.0) + 1e-9
        if not np.all(np.isfinite(force)):
            assert sp.saturated
    assert force_to_attitude_thrust(np.array([1.0, 2.0]), 0.0, limits).saturated


def test_euler_rate_conversion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        roll, pitch = rng.uniform(-1.2, 1.2, size=2)
        rates = rng.normal(size=3)
        body = euler_rates_to_body_rates(roll, pitch, rates)
        np.testing.assert_allclose(body_rates_to_euler_rates(roll, pitch, body), rates, atol=1e-12)
    # level: Euler rates are body rates
    np.testing.assert_allclose(
        euler_rates_to_body_rates(0.0, 0.0, [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]
    )


def test_limits_validation():
    from offboard.configuration import ConfigError, validate_config

    with pytest.raises(ConfigError, match="thrust_max_n"):
        validate_config(TiltThrustLimits, {"thrust_min_n": 10.0, "thrust_max_n": 5.0}, "x")
    with pytest.raises(ConfigError, match="tilt_max_rad"):
        validate_config(TiltThrustLimits, {"tilt_max_rad": 2.0}, "x")
