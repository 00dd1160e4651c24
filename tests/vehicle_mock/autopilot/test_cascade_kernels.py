"""The compiled inner loops (cascade) against their plain-numpy originals (cascade_reference).

Same inputs, same sequence of calls: the outputs and the loops' states agree to
floating-point noise, across ordinary flight, saturation, the integrators' limits,
large errors and the degenerate attitude cases (thrust axes opposite).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.frames import quat_from_euler
from vehicle_mock.autopilot.cascade import (
    AttitudeControl,
    CascadeGains,
    PositionCascade,
    RateControl,
)
from vehicle_mock.autopilot.cascade_reference import (
    ReferenceAttitudeControl,
    ReferencePositionCascade,
    ReferenceRateControl,
)


def _close(actual: object, desired: object) -> None:
    np.testing.assert_allclose(actual, desired, rtol=1e-9, atol=1e-12)  # type: ignore[call-overload]


SCALE = np.array([40.0, 40.0, 8.0])


def _random_quat(rng: np.random.Generator, spread: float) -> np.ndarray:
    roll, pitch = rng.normal(0.0, spread, 2)
    q: np.ndarray = quat_from_euler(roll, pitch, rng.uniform(-math.pi, math.pi))
    scaled: np.ndarray = q * float(rng.uniform(0.5, 2.0))
    return scaled  # not unit: both normalise


@pytest.mark.parametrize("spread", [0.05, 0.6, 2.5])
def test_attitude_matches_reference(spread: float) -> None:
    rng = np.random.default_rng(1)
    gains = CascadeGains(yaw_weight=0.4, roll_p=7.0)
    fast, slow = AttitudeControl(gains), ReferenceAttitudeControl(gains)
    for _ in range(400):
        q, q_sp = _random_quat(rng, spread), _random_quat(rng, spread)
        ff = float(rng.choice([0.0, rng.normal(0.0, 1.0), math.nan]))
        np.testing.assert_allclose(fast.update(q, q_sp, ff), slow.update(q, q_sp, ff))


def test_attitude_degenerate_cases_match_reference() -> None:
    """Thrust axes exactly opposite (the shortest arc is any 180 degree turn) and equal."""
    fast, slow = AttitudeControl(), ReferenceAttitudeControl()
    level = np.array([1.0, 0.0, 0.0, 0.0])
    for q_sp in (
        np.array([0.0, 1.0, 0.0, 0.0]),  # upside down about x
        np.array([0.0, 0.0, 1.0, 0.0]),  # upside down about y
        np.array([0.0, 0.6, 0.8, 0.0]),
        level,
        np.array([math.cos(0.5), 0.0, 0.0, math.sin(0.5)]),  # yaw only
    ):
        for q in (level, q_sp, np.array([0.0, 0.0, 0.0, 1.0])):
            _close(fast.update(q, q_sp), slow.update(q, q_sp))


def test_attitude_rejects_bad_quaternions() -> None:
    fast = AttitudeControl()
    with pytest.raises(ValueError, match="q_sp_body_to_enu"):
        fast.update(np.array([1.0, 0.0, 0.0, 0.0]), np.array([math.nan, 0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="zero norm"):
        fast.update(np.zeros(4), np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError):
        fast.update(np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))


@pytest.mark.parametrize("amplitude", [0.1, 3.0, 12.0])
def test_rate_pid_matches_reference(amplitude: float) -> None:
    """Small errors, output saturation and the integrator's fade and clamp (12 rad/s)."""
    rng = np.random.default_rng(2)
    gains = CascadeGains(roll_rate_d=0.01, yaw_rate_d=0.002)
    fast, slow = RateControl(gains, SCALE), ReferenceRateControl(gains, SCALE)
    omega = np.zeros(3)
    for k in range(1500):
        omega = omega + rng.normal(0.0, 0.05 * amplitude, 3)
        rate_sp = rng.normal(0.0, amplitude, 3)
        landed = k % 97 == 0
        if k % 50 == 0:
            sat_pos, sat_neg = rng.random(3) < 0.3, rng.random(3) < 0.3
            fast.set_saturation(sat_pos, sat_neg)
            slow.set_saturation(sat_pos, sat_neg)
        out_fast = fast.update(0.002, omega, rate_sp, landed)
        out_slow = slow.update(0.002, omega, rate_sp, landed)
        _close(out_fast, out_slow)
    _close(fast.rate_integral, slow.rate_integral)
    _close(fast.torque_normalised, slow.torque_normalised)
    fast.reset()
    assert not fast.rate_integral.any()


def test_rate_pid_rejects_non_finite_rates() -> None:
    fast = RateControl(torque_scale_nm=SCALE)
    with pytest.raises(ValueError, match="rate_sp_flu_radps"):
        fast.update(0.002, np.zeros(3), np.array([0.0, math.inf, 0.0]))
    with pytest.raises(ValueError, match="omega_flu_radps"):
        fast.update(0.002, np.array([math.nan, 0.0, 0.0]), np.zeros(3))


@pytest.mark.parametrize("distance", [0.3, 5.0, 80.0])
@pytest.mark.parametrize("measured_acceleration", [False, True])
def test_position_cascade_matches_reference(distance: float, measured_acceleration: bool) -> None:
    """Near the setpoint, at the tilt / thrust limits and at the velocity limit (80 m)."""
    rng = np.random.default_rng(3)
    gains = CascadeGains(xy_vel_d=0.3, z_vel_d=0.1, thrust_max=0.9)
    fast, slow = PositionCascade(gains), ReferencePositionCascade(gains)
    position, velocity = np.zeros(3), np.zeros(3)
    for k in range(800):
        position = position + rng.normal(0.0, 0.02 * distance, 3)
        velocity = velocity + rng.normal(0.0, 0.05 * distance, 3)
        position_sp = rng.normal(0.0, distance, 3)
        velocity_ff = rng.normal(0.0, 3.0, 3) if k % 3 else None
        accel_ff = rng.normal(0.0, 2.0, 3) if k % 5 else None
        accel = rng.normal(0.0, 3.0, 3) if measured_acceleration else None
        args = (0.002, position, velocity, position_sp, velocity_ff, accel_ff, accel)
        _close(fast.update(*args), slow.update(*args))
        _close(fast.velocity_integral, slow.velocity_integral)
        _close(fast.velocity_sp_enu_mps, slow.velocity_sp_enu_mps)
        _close(fast.thrust_specific_enu_mps2, slow.thrust_specific_enu_mps2)
        assert fast.saturated == slow.saturated


def test_position_cascade_names_a_bad_input() -> None:
    fast = PositionCascade()
    with pytest.raises(ValueError, match="velocity_ff_enu_mps"):
        fast.update(0.002, np.zeros(3), np.zeros(3), np.zeros(3), np.array([0.0, math.nan, 0.0]))
    with pytest.raises(ValueError, match="position_sp_enu_m"):
        fast.update(0.002, np.zeros(3), np.zeros(3), [0.0, 1.0])  # type: ignore[arg-type]


def test_odd_array_layouts_reuse_the_warm_up_specialisation():
    """Strided, read-only or integer inputs reach the kernels as the contiguous float64
    arrays the warm-up compiled for: a new specialisation met in flight would stall the
    vehicle for the seconds numba takes to compile it."""
    from vehicle_mock.autopilot import cascade_kernels

    cascade_kernels.compile_kernels()
    kernels = (
        cascade_kernels.position_step,
        cascade_kernels.attitude_step,
        cascade_kernels.rate_step,
    )
    before = [set(k.signatures) for k in kernels]
    wide = np.arange(12.0)
    strided = wide[::4]  # non-contiguous
    frozen = np.array([0.1, 0.2, 0.3])
    frozen.flags.writeable = False
    integers = np.array([1, 0, 0])
    q_strided = np.array([1.0, 9.0, 0.0, 9.0, 0.0, 9.0, 0.0, 9.0])[::2]
    q_frozen = np.array([1.0, 0.0, 0.0, 0.0])
    q_frozen.flags.writeable = False
    out = PositionCascade().update(0.01, strided, frozen, integers, frozen, strided, integers)
    AttitudeControl().update(q_strided, q_frozen, 0.0)
    RateControl(torque_scale_nm=SCALE).update(0.002, strided, frozen, landed=False)
    assert np.all(np.isfinite(out))
    assert [set(k.signatures) for k in kernels] == before
