"""The controller API: one ``step(ControlInput)`` per period and ``reset`` to start over,
the applied input reaches AIPI-SMC's observer, and ``state_vector`` lays out xi."""

import numpy as np
import pytest

from offboard.control import (
    AipiSmc,
    AipiSmcGains,
    Channels,
    ControlInput,
    Controller,
    PidController,
    PidDobController,
    PidDobGains,
    PidGains,
    state_vector,
)

MASS = 17.0
INERTIA = np.array([1.5, 1.5, 3.0])


def inputs(channels, steps=40, applied=None):
    n, p = channels.state_size, channels.count
    for k in range(steps):
        xi = 0.05 * np.sin(0.3 * k + np.arange(n))
        xi_ref = np.zeros(n)
        xi_ref[0::2][:3] = [1.0, -1.0, 2.0]
        yield ControlInput(
            dt_s=0.01,
            xi=xi,
            xi_ref=xi_ref,
            accel_ref=np.zeros(p),
            mass_kg=MASS,
            mass_rate_kgps=-0.02,
            inertia_diag_kgm2=INERTIA if channels is Channels.ALL else None,
            applied_input_prev=None if applied is None or k == 0 else applied(k),
        )


def make(kind, channels):
    if kind == "aipi_smc":
        return AipiSmc(AipiSmcGains(inertia_diag_kgm2=tuple(INERTIA)), channels)
    if kind == "pid_dob":
        return PidDobController(PidDobGains(inertia_diag_kgm2=tuple(INERTIA)), channels)
    return PidController(PidGains(inertia_diag_kgm2=tuple(INERTIA)), channels)


@pytest.mark.parametrize("kind", ["aipi_smc", "pid", "pid_dob"])
@pytest.mark.parametrize("channels", [Channels.TRANSLATIONAL, Channels.ALL])
def test_reset_starts_the_same_steps_over(kind, channels):
    controller = make(kind, channels)
    assert isinstance(controller, Controller)
    assert not hasattr(controller, "update")  # one way in: step
    applied = np.concatenate([[0.0, 0.0, 160.0], np.zeros(channels.count - 3)])
    first = [controller.step(inp) for inp in inputs(channels, applied=lambda k: applied)]
    controller.reset()
    again = [controller.step(inp) for inp in inputs(channels, applied=lambda k: applied)]
    for u_first, u_again in zip(first, again, strict=True):
        np.testing.assert_array_equal(u_first, u_again)
        assert np.all(np.isfinite(u_first))
    # the internal state moved between the steps (each output is its own array)
    assert not np.array_equal(first[1], first[-1])


def test_the_applied_input_reaches_the_observer_and_the_pid_ignores_it():
    channels = Channels.TRANSLATIONAL
    # the vehicle delivered 20 N less along x than asked, every interval
    short = np.array([-20.0, 0.0, 0.0])
    plain, told = make("aipi_smc", channels), make("aipi_smc", channels)
    pid_plain, pid_told = make("pid", channels), make("pid", channels)
    last = None
    for k, inp in enumerate(inputs(channels)):
        u_plain = plain.step(inp)
        u_pid = pid_plain.step(inp)
        if k > 0:
            inp.applied_input_prev = last + short
        last = told.step(inp)
        np.testing.assert_array_equal(pid_told.step(inp), u_pid)
    assert not np.allclose(u_plain, last)
    # the same motion came about with 20 N less input along x: the observer told so
    # puts the difference into its disturbance estimate (a load pushing +x)
    d_plain = plain.diagnostics["disturbance_force_estimate"]
    d_told = told.diagnostics["disturbance_force_estimate"]
    assert d_told[0] - d_plain[0] > 5.0
    assert abs(d_told[1] - d_plain[1]) < 0.5 * (d_told[0] - d_plain[0])


def test_state_vector_is_the_papers_order():
    position, velocity = np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0])
    np.testing.assert_array_equal(state_vector(position, velocity), [1.0, 4.0, 2.0, 5.0, 3.0, 6.0])
    xi = state_vector(position, velocity, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6))
    np.testing.assert_array_equal(xi, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0, 0.1, 0.4, 0.2, 0.5, 0.3, 0.6])
