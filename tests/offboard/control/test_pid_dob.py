"""PID + disturbance observer: reduces to the PID, estimates an unknown force with the
observer's time constant, removes the steady error faster than the PID's integrator,
freezes under saturation, refuses garbage."""

import math

import numpy as np
import pytest

from offboard.control import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    NonFiniteInputError,
    PidController,
    PidDobController,
    PidDobGains,
    PidGains,
)
from offboard.profile import load_profile

MASS = 12.0
DT = 0.01
E3 = np.array([0.0, 0.0, 1.0])


def fly(controller, duration_s, force, target=(0.0, 0.0, 0.0), applied=True):
    """A point mass under the controller's force plus an unknown constant ``force``.

    The controller is handed the force it actually applied (as ControlStep does).
    Returns positions and the observer's estimates (if any) per step.
    """
    position, velocity = np.zeros(3), np.zeros(3)
    xi_ref = np.zeros(6)
    xi_ref[0::2] = target
    u_prev = None
    positions, estimates = [], []
    for _ in range(round(duration_s / DT)):
        xi = np.zeros(6)
        xi[0::2], xi[1::2] = position, velocity
        u = controller.step(
            ControlInput(DT, xi, xi_ref, np.zeros(3), MASS, 0.0,
                         applied_input_prev=u_prev if applied else None)
        )  # fmt: skip
        velocity = velocity + ((u + force) / MASS - GRAVITY_MPS2 * E3) * DT
        position = position + velocity * DT
        u_prev = u
        positions.append(position.copy())
        estimates.append(controller.diagnostics.get("disturbance_estimate", np.zeros(3)))
    return np.array(positions), np.array(estimates)


def settling_time(positions, tolerance_m):
    """First time after which the position error stays within ``tolerance_m``."""
    error = np.linalg.norm(positions, axis=1)
    outside = np.nonzero(error > tolerance_m)[0]
    return (outside[-1] + 1) * DT if outside.size else 0.0


def test_zero_observer_gain_is_the_pid():
    gains = PidDobGains(observer_gain=(0.0,) * 6)
    dob = PidDobController(gains, Channels.TRANSLATIONAL)
    pid = PidController(PidGains(**gains.model_dump(include=set(PidGains.model_fields))),
                        Channels.TRANSLATIONAL)  # fmt: skip
    force = np.array([6.0, -4.0, 9.0])
    p_dob, estimates = fly(dob, 5.0, force, target=np.array([1.0, 0.5, 2.0]))
    p_pid, _ = fly(pid, 5.0, force, target=np.array([1.0, 0.5, 2.0]))
    np.testing.assert_array_equal(p_dob, p_pid)
    assert not np.any(estimates)


@pytest.mark.parametrize("channels", [Channels.TRANSLATIONAL, Channels.ALL])
def test_output_is_the_held_pid_minus_the_estimated_force(channels):
    """The observer sits on top of a PID stepped on the same input: the output is that
    PID's output less the estimated disturbance force, and the PID's integrator is
    the one a PID alone would have."""
    gains = PidDobGains(inertia_diag_kgm2=(1.5, 1.5, 3.0))
    dob = PidDobController(gains, channels)
    alone = PidController(PidGains(**gains.model_dump(include=set(PidGains.model_fields))),
                          channels)  # fmt: skip
    n, p = channels.state_size, channels.count
    xi_ref = np.zeros(n)
    xi_ref[0:6:2] = [1.0, -0.5, 2.0]
    for k in range(60):
        xi = 0.2 * np.sin(0.1 * k + np.arange(n))
        inertia = np.array([1.5, 1.5, 3.0]) if channels is Channels.ALL else None
        inp = ControlInput(DT, xi, xi_ref, np.zeros(p), MASS, -0.01, inertia_diag_kgm2=inertia)
        u = dob.step(inp)
        np.testing.assert_array_equal(
            u, alone.step(inp) - dob.diagnostics["disturbance_force_estimate"]
        )
        np.testing.assert_array_equal(dob.integral, alone.integral)
    assert np.any(dob.diagnostics["disturbance_force_estimate"] != 0.0)


def test_estimate_converges_to_force_over_mass_with_the_observer_time_constant():
    lam = 4.0
    gains = PidDobGains(observer_gain=(lam,) * 6)
    force = np.array([6.0, -4.0, 9.0])
    _, estimates = fly(PidDobController(gains, Channels.TRANSLATIONAL), 3.0, force)
    truth = force / MASS
    t = (np.arange(estimates.shape[0]) + 1) * DT
    # first order: the estimate's error decays as exp(-L t) (one step of delay: the
    # observer sees an interval's force at the end of it)
    expected_error = np.exp(-lam * (t - DT))[:, None] * truth
    np.testing.assert_allclose(truth - estimates, expected_error, atol=0.03 * np.abs(truth).max())
    one_tau = round(1.0 / lam / DT)  # 63 % after one time constant
    np.testing.assert_allclose(estimates[one_tau], (1 - math.exp(-1)) * truth, rtol=0.05)
    np.testing.assert_allclose(estimates[-1], truth, rtol=1e-3)


def test_steady_error_vanishes_faster_than_with_the_pid_integrator():
    """The PID alone removes a constant force through its integrator (its slowest
    closed-loop pole); the observer cancels it within a few 1/L, so the error it leaves
    is the PID's step response seen through the high-pass ``s / (s + L)``."""
    force = np.array([8.0, -6.0, 10.0])
    p_dob, _ = fly(PidDobController(PidDobGains(), Channels.TRANSLATIONAL), 30.0, force)
    p_pid, _ = fly(PidController(PidGains(), Channels.TRANSLATIONAL), 30.0, force)
    assert np.max(np.abs(p_dob[-1])) < 1e-3 and np.max(np.abs(p_pid[-1])) < 5e-3
    peak_pid, peak_dob = np.max(np.abs(p_pid)), np.max(np.abs(p_dob))
    assert peak_dob < 0.4 * peak_pid
    iae_pid, iae_dob = np.sum(np.abs(p_pid)) * DT, np.sum(np.abs(p_dob)) * DT
    assert iae_dob < 0.4 * iae_pid
    tolerance = peak_pid / 3.0
    t_dob, t_pid = settling_time(p_dob, tolerance), settling_time(p_pid, tolerance)
    assert t_dob < 0.5 * t_pid, (t_dob, t_pid)


def test_saturation_freezes_the_estimate():
    dob = PidDobController(PidDobGains(), Channels.TRANSLATIONAL)
    xi = np.zeros(6)
    hover = np.array([0.0, 0.0, MASS * GRAVITY_MPS2])
    u = dob.step(ControlInput(DT, xi, np.zeros(6), np.zeros(3), MASS, 0.0))
    # delivered as asked while the vehicle accelerates: the estimate moves
    xi_moving = xi.copy()
    xi_moving[1] = 0.05  # vx grew by 0.05 m/s with no force asking for it
    dob.step(ControlInput(DT, xi_moving, np.zeros(6), np.zeros(3), MASS, 0.0,
                          applied_input_prev=u))  # fmt: skip
    moved = dob.disturbance_estimate.copy()
    assert moved[0] > 0.1
    # a thrust clamp: the vehicle got 30 % less than commanded -> frozen, not wound up
    u = dob.diagnostics["u"]
    xi_more = xi_moving.copy()
    xi_more[1], xi_more[5] = 0.10, -0.03
    dob.step(ControlInput(DT, xi_more, np.zeros(6), np.zeros(3), MASS, 0.0,
                          applied_input_prev=0.7 * u))  # fmt: skip
    np.testing.assert_array_equal(dob.disturbance_estimate, moved)
    assert np.all(dob.diagnostics["observer_frozen"] == 1.0)
    # the estimate stays within its clamp whatever the measurement says
    gains = PidDobGains(disturbance_limit=(0.5,) * 6, observer_gain=(50.0,) * 6)
    clamped = PidDobController(gains, Channels.TRANSLATIONAL)
    clamped.step(ControlInput(DT, xi, np.zeros(6), np.zeros(3), MASS, 0.0))
    xi_jump = xi.copy()
    xi_jump[1] = 1.0
    clamped.step(ControlInput(DT, xi_jump, np.zeros(6), np.zeros(3), MASS, 0.0,
                              applied_input_prev=hover))  # fmt: skip
    assert clamped.disturbance_estimate[0] == pytest.approx(0.5)


def test_rotational_channels_estimate_an_unknown_torque():
    inertia = np.array([0.5, 0.6, 0.9])
    torque = np.array([0.4, -0.3, 0.2])
    dob = PidDobController(PidDobGains(observer_gain=(3.0,) * 3 + (10.0,) * 3), Channels.ALL)
    xi, u_prev = np.zeros(12), None
    for _ in range(200):
        u = dob.step(ControlInput(DT, xi, np.zeros(12), np.zeros(6), MASS, 0.0, inertia,
                                  applied_input_prev=u_prev))  # fmt: skip
        rates = xi[7::2] + (u[3:] + torque) / inertia * DT  # no gyroscopic terms at rest
        xi[7::2] = rates
        xi[6::2] += rates * DT
        xi[1:6:2] += ((u[:3]) / MASS - GRAVITY_MPS2 * E3) * DT
        xi[0:6:2] += xi[1:6:2] * DT
        u_prev = u
    np.testing.assert_allclose(dob.disturbance_estimate[3:], torque / inertia, rtol=0.05)


def test_non_finite_inputs_raise_the_library_error():
    dob = PidDobController(PidDobGains(), Channels.TRANSLATIONAL)
    good = ControlInput(DT, np.zeros(6), np.zeros(6), np.zeros(3), MASS, 0.0)
    dob.step(good)
    bad_state = np.zeros(6)
    bad_state[1] = math.nan
    with pytest.raises(NonFiniteInputError):
        dob.step(ControlInput(DT, bad_state, np.zeros(6), np.zeros(3), MASS, 0.0))
    with pytest.raises(NonFiniteInputError):
        dob.step(ControlInput(DT, np.zeros(6), np.zeros(6), np.zeros(3), MASS, 0.0,
                              applied_input_prev=np.array([0.0, math.inf, 0.0])))  # fmt: skip
    with pytest.raises(NonFiniteInputError):
        dob.step(ControlInput(DT, np.zeros(6), np.full(6, math.nan), np.zeros(3), MASS, 0.0))
    with pytest.raises(NonFiniteInputError):
        dob.step(ControlInput(DT, np.zeros(6), np.zeros(6), np.zeros(3), math.nan, 0.0))
    np.testing.assert_array_equal(dob.disturbance_estimate, np.zeros(3))  # nothing moved


def test_gains_are_validated_naming_the_field():
    with pytest.raises(ValueError, match="observer_gain"):
        PidDobGains(observer_gain=(1.0, 1.0, -1.0, 1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="disturbance_limit"):
        PidDobGains(disturbance_limit=(0.0,) * 6)


def test_closed_loop_through_the_field_step_and_the_mock_autopilot():
    """The field's ControlStep with ``pid_dob`` from the profile, flown through the mock's
    attitude loops on the sloshing plant in gusty wind: tracks, and estimates a load."""
    from offboard.app.controllers import controller_for
    from vehicle_mock.study.scenario_catalogue import nominal_scenario
    from vehicle_mock.study.setpoint_loop import DEFAULT_PROFILE, simulate_setpoint

    controller = controller_for(load_profile(DEFAULT_PROFILE), "pid_dob")
    assert isinstance(controller, PidDobController)
    estimates = []
    result = simulate_setpoint(
        nominal_scenario("sprayer-30kg", duration_s=8.0), "pid_dob", law=controller,
        on_tick=lambda tick: estimates.append(controller.disturbance_estimate.copy()),
    )  # fmt: skip
    assert result.diverged is None
    assert result.metrics["rms_position_error_m"] < 0.10
    assert result.metrics["max_position_error_m"] < 0.25
    horizontal = np.abs(np.array(estimates[100:]))[:, :2]
    assert horizontal.max() > 0.02  # m/s^2: wind, slosh and model error are seen
    assert horizontal.max() <= controller.gains.disturbance_limit[0]
