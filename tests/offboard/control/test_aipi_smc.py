"""AIPI-SMC against simple internal physics models (not the project's plant)."""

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
    NonFiniteInputError,
)
from offboard.frames import quat_from_euler, quat_to_rotation_matrix

MASS = 17.0
INERTIA = np.array([1.5, 1.5, 3.0])
E3 = np.array([0.0, 0.0, 1.0])


def translational_state(position, velocity):
    xi = np.zeros(6)
    xi[0::2], xi[1::2] = position, velocity
    return xi


class PointMass:
    """x_ddot = -(mdot/M) x_dot + (u + F)/M - g e3 (the paper's eq. 13, gravity explicit)."""

    def __init__(self, mass=MASS, mass_rate=0.0):
        self.mass, self.mass_rate = mass, mass_rate
        self.position, self.velocity = np.zeros(3), np.zeros(3)

    def step(self, dt, force, disturbance):
        accel = (
            -(self.mass_rate / self.mass) * self.velocity
            + (force + disturbance) / self.mass
            - GRAVITY_MPS2 * E3
        )
        self.velocity = self.velocity + accel * dt
        self.position = self.position + self.velocity * dt

    @property
    def xi(self):
        return translational_state(self.position, self.velocity)


def run_translational(controller, duration_s, dt_s, disturbance_at, reference_at, plant=None):
    plant = plant or PointMass()
    log = []
    for k in range(round(duration_s / dt_s)):
        t = k * dt_s
        xi_ref = reference_at(t)
        u = controller.step(
            ControlInput(dt_s, plant.xi, xi_ref, np.zeros(3), plant.mass, plant.mass_rate)
        )
        plant.step(dt_s, u, disturbance_at(t))
        log.append((t, plant.xi.copy(), controller.diagnostics))
    return plant, log


def test_tracks_a_step():
    controller = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL)
    target = translational_state([1.0, -2.0, 3.0], np.zeros(3))
    plant, log = run_translational(controller, 25.0, 0.01, lambda t: np.zeros(3), lambda t: target)
    np.testing.assert_allclose(plant.position, [1.0, -2.0, 3.0], atol=1e-2)
    np.testing.assert_allclose(plant.velocity, 0.0, atol=1e-2)
    # bounded overshoot of the well-damped nominal design
    peak_x = max(entry[1][0] for entry in log)
    assert peak_x < 1.2


def test_observer_converges_to_constant_unknown_force():
    """A force step at t0: the observer's error decays like exp(-Lambda (t - t0))."""
    gains = AipiSmcGains()
    lam = gains.observer_gain[0]
    force = np.array([12.0, -7.0, 20.0])
    onset = 2.0
    dt = 0.005
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    hover = translational_state(np.zeros(3), np.zeros(3))
    plant, log = run_translational(
        controller,
        onset + 10.0 / lam,
        dt,
        lambda t: force if t >= onset else np.zeros(3),
        lambda t: hover,
    )
    for t, _, diag in log:
        elapsed = t - onset - dt  # the force acts from the step after t0
        if elapsed < 3.0 / lam:
            continue
        estimate = diag["disturbance_force_estimate"] + diag["slosh_estimate"]
        bound = np.abs(force) * (2.0 * math.exp(-lam * elapsed) + 0.02)
        assert np.all(np.abs(estimate - force) <= bound), (t, estimate)
    # and the vehicle is held: the disturbance is rejected
    np.testing.assert_allclose(plant.position, 0.0, atol=0.05)


def test_rejects_constant_force_without_steady_state_error():
    controller = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL)
    hover = translational_state([0.5, 0.5, 2.0], np.zeros(3))
    plant, _ = run_translational(
        controller, 20.0, 0.01, lambda t: np.array([-8.6, 2.7, -5.0]), lambda t: hover
    )
    np.testing.assert_allclose(plant.position, [0.5, 0.5, 2.0], atol=2e-3)


def test_adaptive_gains_stay_bounded_under_persistent_excitation():
    """With leakage, |W_ij| <= max|phi_j s_i| / n1, R_hat <= max sum|s| / lambda_b and
    Theta <= Theta0 + s0 max|e_z|^2 K1 / s1 (sigma-modification bounds)."""
    gains = AipiSmcGains(nn_learning_rate=5.0, switching_rate=50.0)
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)

    def reference(t):
        return translational_state(
            [math.cos(0.5 * t), math.sin(0.7 * t), 1.0],
            [-0.5 * math.sin(0.5 * t), 0.7 * math.cos(0.7 * t), 0.0],
        )

    def disturbance(t):
        return np.array([5.0 * math.sin(3.0 * t), 4.0 * math.sin(2.1 * t), 3.0 * math.cos(t)])

    _, log = run_translational(controller, 60.0, 0.01, disturbance, reference)
    s_max = max(np.abs(d["Xi1T_S"]).max() for _, _, d in log)
    s_sum_max = max(np.abs(d["Xi1T_S"]).sum() for _, _, d in log)
    ez_sq_max = max(float(d["e_z"] @ d["e_z"]) for _, _, d in log)
    w_max = max(np.abs(d["W_hat"]).max() for _, _, d in log)
    r_max = max(d["R_hat"].max() for _, _, d in log)
    theta_max = max(np.abs(d["Theta_hat"]).max() for _, _, d in log)
    assert w_max <= s_max / gains.nn_leakage * 1.01
    assert r_max <= s_sum_max / gains.switching_leakage * 1.01
    theta_bound = (
        max(gains.pi_theta_initial) + gains.pi_s0 * ez_sq_max * max(gains.pi_k1) / gains.pi_s1
    )
    assert theta_max <= theta_bound * 1.01
    assert w_max > 0.0 and r_max > 0.0  # they did adapt


def test_mass_rate_term_sign():
    """f = -(mdot/M) v (eq. 15): feeding it forward changes u by exactly mdot * v."""
    xi = translational_state([0.0, 0.0, 5.0], [3.0, -1.0, 0.5])
    mdot = -0.4
    u_draining = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL).step(
        ControlInput(0.01, xi, xi, np.zeros(3), MASS, mdot)
    )
    u_constant = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL).step(
        ControlInput(0.01, xi, xi, np.zeros(3), MASS, 0.0)
    )
    np.testing.assert_allclose(u_draining - u_constant, mdot * xi[1::2], atol=1e-12)


def test_known_mass_rate_is_not_mistaken_for_a_disturbance():
    """On a plant with the eq. 13 mdot term, the observer sees no disturbance when told
    the true mass rate, and sees ``-mdot v`` when told zero."""

    def cruise(t):
        return translational_state([3.0 * t, 0.0, 1.0], [3.0, 0.0, 0.0])

    estimates = {}
    for told in (-0.5, 0.0):
        plant = PointMass(mass_rate=-0.5)
        plant.position = np.array([0.0, 0.0, 1.0])
        plant.velocity = np.array([3.0, 0.0, 0.0])
        controller = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL)
        for k in range(400):
            t = k * 0.005
            u = controller.step(
                ControlInput(0.005, plant.xi, cruise(t), np.zeros(3), plant.mass, told)
            )
            plant.step(0.005, u, np.zeros(3))
        d = controller.diagnostics
        estimates[told] = d["disturbance_force_estimate"] + d["slosh_estimate"]
    assert abs(estimates[-0.5][0]) < 0.05
    assert estimates[0.0][0] == pytest.approx(0.5 * 3.0, rel=0.05)


class EulerQuadrotor:
    """Small rigid-body model in the paper's form: translational force along body z
    (thrust only), rotational Euler-angle dynamics of eq. 16 (constant inertia)."""

    def __init__(self):
        self.xi = np.zeros(12)

    def step(self, dt, u, force_dist, torque_dist):
        roll, pitch, yaw = self.xi[6], self.xi[8], self.xi[10]
        rotation = quat_to_rotation_matrix(quat_from_euler(roll, pitch, yaw))
        thrust = float(np.linalg.norm(u[:3]))
        accel = (rotation @ E3 * thrust + force_dist) / MASS - GRAVITY_MPS2 * E3
        rp, rt, ry = self.xi[7], self.xi[9], self.xi[11]
        ix, iy, iz = INERTIA
        ang_accel = (
            np.array([rt * ry * (iy - iz) / ix, rp * ry * (iz - ix) / iy, rp * rt * (ix - iy) / iz])
            + (u[3:] + torque_dist) / INERTIA
        )
        acc = np.concatenate([accel, ang_accel])
        self.xi[1::2] += acc * dt
        self.xi[0::2] += self.xi[1::2] * dt


def test_all_channels_fly_the_paper_architecture():
    """Six channels, roll/pitch references from the controller's own force (NaN in
    xi_ref), unknown force and torque: reaches the target, estimates the torque."""
    controller = AipiSmc(AipiSmcGains(inertia_diag_kgm2=tuple(INERTIA)), Channels.ALL)
    vehicle = EulerQuadrotor()
    vehicle.xi[[6, 8, 10]] = [-0.1, 0.3, 0.1]
    reference = np.zeros(12)
    reference[[0, 2, 4]] = [1.0, -1.0, 2.0]
    reference[[6, 7, 8, 9]] = math.nan
    reference[10] = 0.5
    force_dist = np.array([3.0, -2.0, 1.0])
    torque_dist = np.array([0.3, -0.5, 0.2])
    dt = 0.002
    for _ in range(int(15.0 / dt)):
        u = controller.step(ControlInput(dt, vehicle.xi.copy(), reference, np.zeros(6), MASS, 0.0))
        vehicle.step(dt, u, force_dist, torque_dist)
    np.testing.assert_allclose(vehicle.xi[[0, 2, 4]], [1.0, -1.0, 2.0], atol=0.02)
    assert vehicle.xi[10] == pytest.approx(0.5, abs=0.01)
    diagnostics = controller.diagnostics
    estimate = diagnostics["disturbance_force_estimate"] + diagnostics["slosh_estimate"]
    np.testing.assert_allclose(estimate[3:], torque_dist, atol=0.02)
    # the observer integrates the thrust realised along the tilted body axis (eq. 14),
    # so what it reports is the true force, not the attitude loop's lag
    np.testing.assert_allclose(estimate[:3], force_dist, atol=0.05)


@pytest.mark.parametrize(
    "field, value",
    [
        ("xi", math.nan),
        ("xi_ref", math.inf),
        ("accel_ref", math.nan),
        ("mass_kg", math.inf),
        ("mass_rate_kgps", math.nan),
        ("dt_s", math.nan),
    ],
)
def test_non_finite_input_raises(field, value):
    controller = AipiSmc(AipiSmcGains(inertia_diag_kgm2=(1.5, 1.5, 3.0)), Channels.ALL)
    args = {
        "dt_s": 0.01,
        "xi": np.zeros(12),
        "xi_ref": np.zeros(12),
        "accel_ref": np.zeros(6),
        "mass_kg": MASS,
        "mass_rate_kgps": 0.0,
    }
    controller.step(ControlInput(**args))
    if isinstance(args[field], np.ndarray):
        args[field] = args[field].copy()
        args[field][1] = value
    else:
        args[field] = value
    with pytest.raises(NonFiniteInputError):
        controller.step(ControlInput(**args))
    # the controller is still usable afterwards
    assert np.all(
        np.isfinite(
            controller.step(ControlInput(0.01, np.zeros(12), np.zeros(12), np.zeros(6), MASS, 0.0))
        )
    )


def test_bad_shapes_and_missing_inertia():
    controller = AipiSmc(AipiSmcGains(), Channels.ALL)
    with pytest.raises(ValueError, match="inertia"):
        controller.step(ControlInput(0.01, np.zeros(12), np.zeros(12), np.zeros(6), MASS, 0.0))
    with pytest.raises(ValueError, match="xi"):
        AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL).step(
            ControlInput(0.01, np.zeros(12), np.zeros(6), np.zeros(3), MASS, 0.0)
        )
    with pytest.raises(ValueError, match="mass"):
        AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL).step(
            ControlInput(0.01, np.zeros(6), np.zeros(6), np.zeros(3), 0.0, 0.0)
        )


def test_paper_printed_gain_set():
    a, b = AipiSmcGains.paper_printed(3).matrices(), AipiSmcGains.paper_printed(3).matrices()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert a["r1"].shape == (6, 12) and a["k1"].shape == (6, 6) and a["v_in"].shape == (11, 12)
    assert a["r1"].min() >= 0.0 and a["r1"].max() <= 20.0 and a["r1"].max() > 10.0
    assert a["r2"].max() <= 2.0 and a["k1"].max() <= 7.0 and a["ks"].max() <= 1.0
    assert np.all(np.abs(a["r1"][:, 1::2]) > 0.0)  # fully coupled, as printed
    c = AipiSmcGains.paper_printed(4).matrices()
    assert not np.array_equal(a["r1"], c["r1"])
    # the shipped config is the printed set with the seed that stabilises
    loaded = load_config(AipiSmcGains, "configs/gains/paper-table1/aipi_smc-paper.toml")
    assert loaded == AipiSmcGains.paper_printed(loaded.seed)


def test_configs_load_and_default_config_is_the_default():
    """The hand defaults are AipiSmcGains() (the tuned structure the study's gain files
    extend) with the adaptive parts in physical units on normalised NN inputs."""
    loaded = load_config(AipiSmcGains, "configs/gains/sprayer-30kg/aipi_smc-default.toml")
    field = {
        "nn_inputs",
        "adaptation_units",
        "nn_input_weight_range",
        "nn_learning_rate",
        "boundary_layer",
        # through a lagging attitude loop: Theta held, the law's own clamp (docs/control.md,
        # "The limit cycle on ArduCopter"); off in AipiSmcGains() and the paper set
        "pi_adaptation_hold_tolerance",
        "clamp_to_envelope",
        "attitude_limits",
    }
    assert loaded.model_dump(exclude=field) == AipiSmcGains().model_dump(exclude=field)
    assert loaded.pi_adaptation_hold_tolerance > 0.0 and loaded.clamp_to_envelope
    assert loaded.nn_inputs == "normalised" and loaded.adaptation_units == "physical"
    assert AipiSmcGains().nn_inputs == "paper_state" and AipiSmcGains().adaptation_units == "paper"


@pytest.mark.parametrize(
    "text, field",
    [
        ("pi_r1_matrix = [[1.0, 2.0], [3.0, 4.0]]\n", "pi_r1_matrix"),
        ("observer_gain = [15.0, -1.0, 15.0, 15.0, 15.0, 15.0]\n", "observer_gain"),
        ("sliding_damping = [1.0, 1.0]\n", "sliding_damping"),
        ("pi_s0 = -3.0\n", "pi_s0"),
        ("observer_gian = [15.0]\n", "observer_gian"),
        ('structure = "diagonal"\n', "structure"),
        ("nn_input_weight_range = [1.0, 0.0]\n", "nn_input_weight_range"),
    ],
)
def test_bad_config_names_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(AipiSmcGains, path)
    message = str(info.value)
    assert field in message and str(path) in message
    assert len(message.splitlines()) == 1


def test_output_limits_without_windup():
    """A push the vehicle cannot fully resist: the output stays within the limits, the
    observer estimates the true push (not a ramp), and the vehicle recovers at once."""
    from offboard.control import TiltThrustLimits

    hover_n = MASS * GRAVITY_MPS2
    limits = TiltThrustLimits(
        tilt_max_rad=math.radians(20.0), thrust_min_n=0.1 * hover_n, thrust_max_n=1.3 * hover_n
    )
    controller = AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL, limits=limits)
    push = np.array([0.0, 0.0, -0.6 * hover_n])
    hover = translational_state([0.0, 0.0, 10.0], np.zeros(3))
    plant = PointMass()
    plant.position = np.array([0.0, 0.0, 10.0])
    dt = 0.01
    heights = []
    for k in range(int(20.0 / dt)):
        t = k * dt
        u = controller.step(ControlInput(dt, plant.xi, hover, np.zeros(3), MASS, 0.0))
        assert limits.thrust_min_n - 1e-9 <= u[2] <= limits.thrust_max_n + 1e-9
        plant.step(dt, u, push if t < 2.0 else np.zeros(3))
        heights.append(plant.position[2])
        if 1.0 < t < 2.0:
            assert controller.diagnostics["saturated"][2]
            estimate = controller.diagnostics["disturbance_force_estimate"][2]
            assert estimate == pytest.approx(push[2], rel=0.05)  # the push, not a ramp
    # Wound-up integrators would overshoot far above the hover height on recovery.
    drop = 10.0 - min(heights)
    assert max(heights) - 10.0 < 0.3 * drop
    np.testing.assert_allclose(plant.position, [0.0, 0.0, 10.0], atol=0.05)
