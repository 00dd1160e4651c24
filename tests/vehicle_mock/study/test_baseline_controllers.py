"""The truth-fed reference controller; every controller the study flies shares the
Controller protocol and rejects bad input; the baselines' gain files."""

import math

import numpy as np
import pytest

from offboard.configuration import ConfigError, load_config
from offboard.control import (
    GRAVITY_MPS2,
    AipiSmc,
    AipiSmcGains,
    Channels,
    ControlInput,
    Controller,
    NonFiniteInputError,
    PidController,
    PidGains,
)
from vehicle_mock.autopilot.cascade import CascadeGains, Px4CascadeController
from vehicle_mock.study.reference_controller import ReferenceController, TrueDisturbance

MASS = 12.0
E3 = np.array([0.0, 0.0, 1.0])


def fly(controller, duration_s, disturbance, target, dt=0.01, truth=False):
    position, velocity = np.zeros(3), np.zeros(3)
    xi_ref = np.zeros(6)
    xi_ref[0::2] = target
    trace = []
    for _ in range(int(duration_s / dt)):
        xi = np.zeros(6)
        xi[0::2], xi[1::2] = position, velocity
        if truth:
            controller.set_true_disturbance(TrueDisturbance(disturbance, np.zeros(3), MASS))
        u = controller.step(ControlInput(dt, xi, xi_ref, np.zeros(3), MASS, 0.0))
        accel = (u + disturbance) / MASS - GRAVITY_MPS2 * E3
        velocity = velocity + accel * dt
        position = position + velocity * dt
        trace.append(position.copy())
    return np.array(trace)


def test_reference_controller_cancels_disturbance_exactly():
    """With the true disturbance cancelled, the closed loop is the undisturbed one."""
    target = np.array([1.0, -1.0, 2.0])
    disturbed = fly(ReferenceController(channels=Channels.TRANSLATIONAL), 30.0,
                    np.array([9.0, -4.0, 6.0]), target, truth=True)  # fmt: skip
    clean = fly(ReferenceController(channels=Channels.TRANSLATIONAL), 30.0, np.zeros(3), target,
                truth=True)  # fmt: skip
    np.testing.assert_allclose(disturbed, clean, atol=1e-9)
    np.testing.assert_allclose(clean[-1], target, atol=1e-3)


def test_reference_controller_cancels_acceleration_dependent_force_at_the_command():
    """A load ``d0 + C a`` (a liquid's reaction ~ m1 a) is cancelled at the acceleration
    being commanded: the loop equals the undisturbed one, no period-late feedback."""
    target = np.array([1.0, -1.0, 2.0])
    d0 = np.array([3.0, -2.0, 1.0])
    coupling = np.diag([4.0, 4.0, 0.0])
    controller = ReferenceController(channels=Channels.TRANSLATIONAL)
    position, velocity = np.zeros(3), np.zeros(3)
    xi_ref = np.zeros(6)
    xi_ref[0::2] = target
    trace = []
    dt = 0.01
    for _ in range(3000):
        xi = np.zeros(6)
        xi[0::2], xi[1::2] = position, velocity
        truth = TrueDisturbance(d0, np.zeros(3), MASS, force_per_accel_world_kg=coupling)
        controller.set_true_disturbance(truth)
        u = controller.step(ControlInput(dt, xi, xi_ref, np.zeros(3), MASS, 0.0))
        # M a = u - M g e3 + d0 + C a, solved for a
        accel = np.linalg.solve(MASS * np.eye(3) - coupling, u + d0 - MASS * GRAVITY_MPS2 * E3)
        velocity = velocity + accel * dt
        position = position + velocity * dt
        trace.append(position.copy())
    clean = fly(ReferenceController(channels=Channels.TRANSLATIONAL), 30.0, np.zeros(3), target,
                truth=True)  # fmt: skip
    np.testing.assert_allclose(np.array(trace), clean, atol=1e-9)


def test_reference_controller_respects_limits_without_windup():
    from offboard.control import TiltThrustLimits

    limits = TiltThrustLimits(tilt_max_rad=math.radians(20.0), thrust_min_n=10.0,
                              thrust_max_n=2.0 * MASS * GRAVITY_MPS2)  # fmt: skip
    controller = ReferenceController(
        channels=Channels.ALL, limits=limits, torque_limit_nm=np.array([0.5, 0.5, 0.1])
    )
    truth = TrueDisturbance(np.zeros(3), np.zeros(3), MASS, np.array([1.5, 1.5, 3.0]))
    xi_ref = np.zeros(12)
    xi_ref[0] = 50.0  # far away: the tilt limit bites
    xi_ref[6] = 1.0  # large roll error: the torque limit bites
    controller.set_true_disturbance(truth)
    for _ in range(300):
        u = controller.step(ControlInput(0.01, np.zeros(12), xi_ref, np.zeros(6), MASS, 0.0))
    horizontal = math.hypot(u[0], u[1])
    assert horizontal <= u[2] * math.tan(limits.tilt_max_rad) * (1 + 1e-9)
    assert abs(u[3]) <= 0.5 + 1e-12
    assert controller.integral[0] == 0.0 and controller.integral[3] == 0.0  # held
    assert controller.integral[2] == 0.0  # no error on z: nothing to integrate


def test_reference_controller_needs_truth():
    with pytest.raises(ValueError, match="set_true_disturbance"):
        ReferenceController(channels=Channels.TRANSLATIONAL).step(
            ControlInput(0.01, np.zeros(6), np.zeros(6), np.zeros(3), MASS, 0.0)
        )


def all_controllers(channels):
    inertia = (1.5, 1.5, 3.0)
    reference = ReferenceController(channels=channels)
    reference.set_true_disturbance(
        TrueDisturbance(np.zeros(3), np.zeros(3), MASS, np.array(inertia))
    )
    return [
        AipiSmc(AipiSmcGains(inertia_diag_kgm2=inertia), channels),
        AipiSmc(
            AipiSmcGains.paper_printed().model_copy(update={"inertia_diag_kgm2": inertia}), channels
        ),
        PidController(PidGains(inertia_diag_kgm2=inertia), channels),
        Px4CascadeController(CascadeGains(), channels, torque_scale_nm=np.array([20.0, 20.0, 5.0])),
        reference,
    ]


@pytest.mark.parametrize("channels", [Channels.TRANSLATIONAL, Channels.ALL])
def test_every_controller_shares_the_protocol_and_rejects_non_finite(channels):
    n, p = channels.state_size, channels.count
    xi = np.zeros(n)
    xi[4] = 1.0
    for controller in all_controllers(channels):
        assert isinstance(controller, Controller)
        u = controller.step(ControlInput(0.01, xi, xi, np.zeros(p), MASS, 0.0))
        assert u.shape == (p,) and np.all(np.isfinite(u))
        assert u[2] == pytest.approx(MASS * GRAVITY_MPS2, rel=0.2)
        assert isinstance(controller.diagnostics, dict)
        for bad in (math.nan, math.inf, -math.inf):
            broken = xi.copy()
            broken[n - 1] = bad
            with pytest.raises(NonFiniteInputError):
                controller.step(ControlInput(0.01, broken, xi, np.zeros(p), MASS, 0.0))
            with pytest.raises(NonFiniteInputError):
                controller.step(ControlInput(0.01, xi, xi, np.zeros(p), bad, 0.0))
        controller.reset()


@pytest.mark.parametrize(
    "model, text, field",
    [
        (PidGains, "kp = [1.0, 2.0, -3.0, 1.0, 1.0, 1.0]\n", "kp"),
        (PidGains, "kd = [1.0]\n", "kd"),
        (PidGains, "kpp = 3\n", "kpp"),
        (CascadeGains, "xy_vel_p = -1.8\n", "xy_vel_p"),
        (CascadeGains, "MPC_XY_P = 0.95\n", "MPC_XY_P"),
    ],
)
def test_bad_baseline_configs_name_the_field(tmp_path, model, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(model, path)
    assert field in str(info.value) and len(str(info.value).splitlines()) == 1


def test_shipped_baseline_configs_are_the_defaults():
    folder = "configs/gains/sprayer-30kg"
    assert load_config(PidGains, f"{folder}/pid-default.toml") == PidGains()
    assert load_config(CascadeGains, f"{folder}/px4_cascade-default.toml") == CascadeGains()
