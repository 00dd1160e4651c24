"""PX4-style cascade with PX4's default gains, against point-mass / rigid-body physics."""

import math

import numpy as np
import pytest

from offboard.control import Channels, ControlInput, NonFiniteInputError
from offboard.frames import quat_from_euler, quat_multiply, quat_normalize
from vehicle_mock.autopilot.cascade import (
    AttitudeControl,
    CascadeGains,
    PositionCascade,
    Px4CascadeController,
    RateControl,
)

G = CascadeGains()


def test_px4_defaults():
    assert (G.xy_p, G.xy_vel_p, G.xy_vel_i, G.xy_vel_d) == (0.95, 1.8, 0.4, 0.2)
    assert (G.z_p, G.z_vel_p, G.z_vel_i) == (1.0, 4.0, 2.0)
    assert (G.roll_p, G.pitch_p, G.yaw_p) == (6.5, 6.5, 2.8)
    assert (G.roll_rate_p, G.roll_rate_i, G.roll_rate_d) == (0.15, 0.2, 0.003)


def test_hover_equilibrium():
    cascade = PositionCascade()
    for _ in range(100):
        acc = cascade.update(
            0.01, np.array([1.0, 2.0, 3.0]), np.zeros(3), np.array([1.0, 2.0, 3.0])
        )
    np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    np.testing.assert_allclose(cascade.velocity_integral, 0.0, atol=1e-12)


def simulate_point_mass(step_m, duration_s=20.0, dt_s=0.005, disturbance_mps2=None):
    """Double integrator driven by the cascade's acceleration (perfect thrust tracking)."""
    cascade = PositionCascade()
    position, velocity = np.zeros(3), np.zeros(3)
    disturbance = np.zeros(3) if disturbance_mps2 is None else disturbance_mps2
    history = []
    for _ in range(int(duration_s / dt_s)):
        acc = cascade.update(dt_s, position, velocity, step_m)
        velocity = velocity + (acc + disturbance) * dt_s
        position = position + velocity * dt_s
        history.append(position.copy())
    return np.array(history), cascade


@pytest.mark.parametrize("axis", [0, 2])
def test_step_response_stable_and_overshoot_bounded(axis):
    step = np.zeros(3)
    step[axis] = 1.0
    history, _ = simulate_point_mass(step)
    response = history[:, axis]
    assert abs(response[-1] - 1.0) < 5e-3  # settles
    assert response.max() < 1.25  # a damped cascade: bounded overshoot
    others = np.delete(history, axis, axis=1)
    assert np.abs(others).max() < 1e-9  # axes decoupled


@pytest.mark.slow
def test_integrator_rejects_constant_disturbance():
    """The velocity integrator removes a constant unknown acceleration."""
    disturbance = np.array([0.5, -0.3, -1.0])
    history, cascade = simulate_point_mass(
        np.zeros(3), 120.0, dt_s=0.01, disturbance_mps2=disturbance
    )
    assert np.abs(history[-1]).max() < 5e-3
    # PX4 tilts for the horizontal demand against g, so the horizontal acceleration
    # produced is scaled by the vertical thrust: the output, not the integrator alone,
    # cancels the disturbance.
    acc = cascade.update(0.01, history[-1], np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(acc, -disturbance, atol=1e-2)


def test_velocity_and_tilt_limits():
    cascade = PositionCascade()
    acc = cascade.update(0.01, np.zeros(3), np.zeros(3), np.array([1000.0, 0.0, 1000.0]))
    assert np.linalg.norm(cascade.velocity_sp_enu_mps[:2]) == pytest.approx(G.xy_vel_max_mps)
    assert cascade.velocity_sp_enu_mps[2] == pytest.approx(G.z_vel_max_up_mps)
    thrust = acc + np.array([0.0, 0.0, G.gravity_mps2])
    tilt = math.atan2(np.hypot(thrust[0], thrust[1]), thrust[2])
    assert tilt <= G.tilt_max_rad + 1e-9
    assert np.linalg.norm(thrust) <= G.thrust_max * G.gravity_mps2 / G.hover_thrust + 1e-9
    assert cascade.saturated


def test_horizontal_anti_windup_bounds_integral():
    """Saturated for a long time, the tracking anti-windup keeps the integrator small."""
    cascade = PositionCascade()
    for _ in range(3000):
        cascade.update(0.01, np.zeros(3), np.zeros(3), np.array([1000.0, 0.0, 0.0]))
    # Without anti-windup: 0.4 * 12 m/s * 30 s = 144 m/s^2
    assert abs(cascade.velocity_integral[0]) < 15.0


def test_attitude_control_signs():
    control = AttitudeControl()
    level = np.array([1.0, 0.0, 0.0, 0.0])
    yaw_rate = control.update(level, quat_from_euler(0.0, 0.0, 0.3))
    assert yaw_rate[2] > 0.0 and abs(yaw_rate[0]) < 1e-12 and abs(yaw_rate[1]) < 1e-12
    roll_rate = control.update(level, quat_from_euler(0.05, 0.0, 0.0))
    assert roll_rate[0] == pytest.approx(6.5 * 2 * math.sin(0.025), rel=1e-9)
    pitch_rate = control.update(level, quat_from_euler(0.0, -0.05, 0.0))
    assert pitch_rate[1] < 0.0
    # rate limits
    big = control.update(level, quat_from_euler(1.5, 0.0, 0.0))
    assert big[0] == pytest.approx(G.roll_rate_max_radps)
    # yaw rate feed-forward about world up, level -> body z
    ff = control.update(level, level, yaw_rate_ff_radps=0.7)
    np.testing.assert_allclose(ff, [0.0, 0.0, 0.7], atol=1e-12)


@pytest.mark.slow
def test_attitude_and_rate_loops_stabilise_rigid_body():
    """Attitude P -> rate PID -> torque on a rigid body (Euler's equations) converges."""
    inertia = np.array([0.03, 0.03, 0.05])
    torque_scale = np.array([1.0, 1.0, 0.3])  # max torques of a small quad
    attitude, rate = AttitudeControl(), RateControl(torque_scale_nm=torque_scale)
    q = quat_from_euler(0.4, -0.3, 1.0)
    target = quat_from_euler(0.0, 0.1, -0.5)
    omega = np.zeros(3)
    dt = 0.001
    for _ in range(6000):
        rate_sp = attitude.update(q, target)
        torque = rate.update(dt, omega, rate_sp)
        omega_dot = (torque - np.cross(omega, inertia * omega)) / inertia
        omega = omega + omega_dot * dt
        q = quat_normalize(q + 0.5 * dt * quat_multiply(q, np.array([0.0, *omega])))
    error = quat_multiply(np.array([q[0], -q[1], -q[2], -q[3]]), target)
    assert 2 * math.acos(min(1.0, abs(error[0]))) < math.radians(1.0)


def test_rate_control_anti_windup():
    rate = RateControl(torque_scale_nm=np.array([2.0, 2.0, 1.0]))
    rate.set_saturation(np.array([True, False, False]), np.zeros(3, dtype=bool))
    for _ in range(1000):
        torque = rate.update(0.004, np.zeros(3), np.array([0.5, 0.5, 0.5]))
    assert rate.rate_integral[0] == 0.0  # saturated positive: no further growth
    assert rate.rate_integral[1] == pytest.approx(G.pitch_rate_int_lim)  # clamped
    assert np.all(np.abs(torque) <= np.array([2.0, 2.0, 1.0]) + 1e-12)
    # saturated positive still lets the integrator unwind (negative error)
    for _ in range(100):
        rate.update(0.004, np.zeros(3), np.array([-0.5, 0.0, 0.0]))
    assert rate.rate_integral[0] < 0.0


def test_full_cascade_controller_hover_and_bad_input():
    controller = Px4CascadeController(channels=Channels.ALL, torque_scale_nm=np.array([5, 5, 2]))
    xi = np.zeros(12)
    xi[4] = 2.0
    u = controller.step(ControlInput(0.01, xi, xi.copy(), np.zeros(6), 3.0, 0.0))
    np.testing.assert_allclose(u, [0, 0, 3.0 * G.gravity_mps2, 0, 0, 0], atol=1e-9)
    bad = xi.copy()
    bad[1] = math.nan
    with pytest.raises(NonFiniteInputError):
        controller.step(ControlInput(0.01, bad, xi, np.zeros(6), 3.0, 0.0))
    with pytest.raises(NonFiniteInputError):
        controller.step(ControlInput(0.01, xi, xi, np.zeros(6), math.inf, 0.0))


def test_attitude_control_with_full_yaw_weight_is_plain_quaternion_control():
    """With MC_YAW_WEIGHT = 1 the reduced/full attitude mix reproduces the full
    quaternion error exactly: rate = P * 2 sign(qe_w) qe_xyz, qe = q^-1 q_sp."""
    gains = CascadeGains(yaw_weight=1.0, roll_rate_max_radps=100.0,
                         pitch_rate_max_radps=100.0, yaw_rate_max_radps=100.0)  # fmt: skip
    control = AttitudeControl(gains)
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = quat_from_euler(*rng.uniform(-0.8, 0.8, size=3))
        qd = quat_from_euler(*rng.uniform(-0.8, 0.8, size=3))
        qe = quat_multiply(np.array([q[0], -q[1], -q[2], -q[3]]), qd)
        expected = 2.0 * np.sign(qe[0]) * qe[1:] * np.array([6.5, 6.5, 2.8])
        np.testing.assert_allclose(control.update(q, qd), expected, atol=1e-9)
