"""AIPI-SMC's integral zone, switching-term low-pass (Remark 4.3) and anti-windup from
the applied input, against a point mass (not the project's plant)."""

import numpy as np

from offboard.control import GRAVITY_MPS2, AipiSmc, AipiSmcGains, Channels, ControlInput

MASS = 17.0
E3 = np.array([0.0, 0.0, 1.0])


def xi_of(position, velocity):
    xi = np.zeros(6)
    xi[0::2], xi[1::2] = position, velocity
    return xi


def fly_step(gains, step_m=1.0, duration_s=15.0, dt_s=0.01, push_n=(0.0, 0.0, 0.0)):
    """A point mass under a constant unknown push, a ``step_m`` reference step in y at
    t = 5 s; returns time and y."""
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    position, velocity = np.zeros(3), np.zeros(3)
    push = np.asarray(push_n, dtype=float)
    times, ys = [], []
    for k in range(round(duration_s / dt_s)):
        t = k * dt_s
        ref = xi_of([0.0, step_m if t >= 5.0 else 0.0, 0.0], np.zeros(3))
        u = controller.step(
            ControlInput(dt_s, xi_of(position, velocity), ref, np.zeros(3), MASS, 0.0)
        )
        accel = (u + push) / MASS - GRAVITY_MPS2 * E3
        velocity = velocity + accel * dt_s
        position = position + velocity * dt_s
        times.append(t)
        ys.append(position[1])
    return np.array(times), np.array(ys)


def test_integral_zone_limits_step_overshoot_and_keeps_integral_action():
    always = AipiSmcGains(integral_zone=(0.0,) * 6)
    zoned = AipiSmcGains(integral_zone=(0.3, 0.3, 0.3, 0.0, 0.0, 0.0))
    push = (0.0, 8.0, 0.0)  # constant, unknown: needs integral action (or the observer)
    _, y_always = fly_step(always, push_n=push)
    t, y_zoned = fly_step(zoned, push_n=push)
    after = t >= 5.0
    overshoot_always = y_always[after].max() - 1.0
    overshoot_zoned = y_zoned[after].max() - 1.0
    # a 1 m step winds the integrator up for as long as the error is large
    assert overshoot_zoned < overshoot_always
    # inside the zone it integrates again: no steady-state error under the push
    assert abs(y_zoned[-1] - 1.0) < 0.01


def _alternating_velocity_error_switching(filter_s):
    gains = AipiSmcGains(
        switching_rate=50.0, boundary_layer=(1e-4,) * 6, switching_filter_s=filter_s,
        nn_learning_rate=0.0, sliding_damping=(0.0,) * 6,
    )  # fmt: skip
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    ref = xi_of([0.0, 0.0, 0.0], np.zeros(3))
    switching = []
    for k in range(400):
        velocity = np.array([0.0, 0.0, 0.02 if k % 2 else -0.02])  # sign every sample
        u = controller.step(
            ControlInput(0.005, xi_of(np.zeros(3), velocity), ref, np.zeros(3), MASS, 0.0)
        )
        assert np.all(np.isfinite(u))
        d = controller.diagnostics
        # u_s minus its other terms = - R_hat sgn (filtered)
        switching.append(d["u_s"][2] + d["disturbance_force_estimate"][2])
    return np.array(switching[200:])


def test_switching_low_pass_attenuates_sample_rate_chatter():
    raw = _alternating_velocity_error_switching(0.0)
    filtered = _alternating_velocity_error_switching(0.05)
    raw_swing = np.abs(np.diff(raw)).mean()
    filtered_swing = np.abs(np.diff(filtered)).mean()
    assert raw_swing > 0.0
    # a first-order filter at tau = 10 dt passes at most ~ dt / tau of a Nyquist swing
    assert filtered_swing < 0.2 * raw_swing


def test_short_applied_input_holds_switching_gain_growth():
    """The vehicle delivers nothing of the commanded z force (dead actuator): with a
    saturation tolerance the switching gain R_hat does not wind up on the error it cannot
    act on; without it it grows."""

    def final_r_hat(tolerance):
        gains = AipiSmcGains(saturation_tolerance=tolerance, switching_rate=10.0)
        controller = AipiSmc(gains, Channels.TRANSLATIONAL)
        ref = xi_of([0.0, 0.0, 0.0], np.zeros(3))
        position, velocity = np.zeros(3), np.zeros(3)
        applied = None
        for _ in range(200):
            inp = ControlInput(
                0.01, xi_of(position, velocity), ref, np.zeros(3), MASS, 0.0,
                applied_input_prev=applied,
            )  # fmt: skip
            u = controller.step(inp)
            applied = np.array([u[0], u[1], 0.5 * u[2]])  # half the thrust arrives
            accel = applied / MASS - GRAVITY_MPS2 * E3
            velocity = velocity + accel * 0.01
            position = position + velocity * 0.01
        return float(controller.diagnostics["R_hat"][0])

    assert final_r_hat(0.0) > 0.0
    assert final_r_hat(0.02) == 0.0
