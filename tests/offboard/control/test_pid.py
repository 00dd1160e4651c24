"""PID baseline: hover feed-forward, integral action against a constant load, anti-windup."""

import numpy as np
import pytest

from offboard.control import GRAVITY_MPS2, Channels, ControlInput, PidController, PidGains

MASS = 12.0
E3 = np.array([0.0, 0.0, 1.0])


def fly(controller, duration_s, disturbance, target, dt=0.01):
    """A point mass under the controller's force plus a constant disturbance."""
    position, velocity = np.zeros(3), np.zeros(3)
    xi_ref = np.zeros(6)
    xi_ref[0::2] = target
    trace = []
    for _ in range(int(duration_s / dt)):
        xi = np.zeros(6)
        xi[0::2], xi[1::2] = position, velocity
        u = controller.step(ControlInput(dt, xi, xi_ref, np.zeros(3), MASS, 0.0))
        accel = (u + disturbance) / MASS - GRAVITY_MPS2 * E3
        velocity = velocity + accel * dt
        position = position + velocity * dt
        trace.append(position.copy())
    return np.array(trace)


def test_pid_hover_feedforward_and_disturbance_rejection():
    pid = PidController(PidGains(), Channels.TRANSLATIONAL)
    u = pid.step(ControlInput(0.01, np.zeros(6), np.zeros(6), np.zeros(3), MASS, 0.0))
    np.testing.assert_allclose(u, [0.0, 0.0, MASS * GRAVITY_MPS2])
    trace = fly(PidController(PidGains(), Channels.TRANSLATIONAL), 30.0, np.array([5.0, -3.0, 8.0]),
                np.array([1.0, 1.0, 1.0]))  # fmt: skip
    np.testing.assert_allclose(trace[-1], [1.0, 1.0, 1.0], atol=5e-3)  # integral action


def test_pid_anti_windup_holds_integrator_when_pinned():
    gains = PidGains(feedback_limit=(0.5, 0.5, 0.5, 1.0, 1.0, 1.0))
    pid = PidController(gains, Channels.TRANSLATIONAL)
    xi_ref = np.array([100.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(500):
        pid.step(ControlInput(0.01, np.zeros(6), xi_ref, np.zeros(3), MASS, 0.0))
    assert pid.integral[0] == 0.0  # pinned at the limit: no windup
    u = pid.step(ControlInput(0.01, np.zeros(6), xi_ref, np.zeros(3), MASS, 0.0))
    assert u[0] == pytest.approx(MASS * 0.5)
