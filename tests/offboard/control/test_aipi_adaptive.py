"""AIPI-SMC's adaptive parts in the field configuration: normalised NN inputs, the
adaptation laws in physical units, the ablation switches, and the paper form kept.

Closed loop on a point mass (pure numpy, no mock) with a slosh-like force at 1.5 Hz
and a wind-like step, both switched off half-way.
"""

import math

import numpy as np
import pytest

from offboard.configuration import load_config
from offboard.control import GRAVITY_MPS2, AipiSmc, AipiSmcGains, Channels, ControlInput

MASS = 30.0
DT = 0.01
ON_S, OFF_S, END_S = 1.0, 13.0, 30.0
SLOSH_N = np.array([25.0, 10.0, 0.0])  # amplitude, 1.5 Hz
SLOSH_HZ = 1.5
WIND_N = np.array([-8.0, 20.0, 0.0])  # step at ON_S
DEFAULT = "configs/gains/sprayer-30kg/aipi_smc-default.toml"
ABLATION = "configs/gains/sprayer-30kg/aipi_smc-ablation-{}.toml"
SCALED_PI = "configs/gains/sprayer-30kg/aipi_smc-scaled-pi.toml"


def field_gains(path: str = DEFAULT, **updates) -> AipiSmcGains:
    gains = load_config(AipiSmcGains, path)
    return gains.model_copy(update=updates) if updates else gains


def disturbance(t: float) -> np.ndarray:
    if not ON_S <= t < OFF_S:
        return np.zeros(3)
    return SLOSH_N * math.sin(2.0 * math.pi * SLOSH_HZ * (t - ON_S)) + WIND_N


def fly(gains: AipiSmcGains, offset=(0.0, 0.0, 0.0), end_s: float = END_S, fill=0.6):
    """Hold a hover at ``offset + (0, 0, 3)``; returns time and diagnostics per step."""
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    target = np.asarray(offset, dtype=float) + np.array([0.0, 0.0, 3.0])
    position, velocity = target.copy(), np.zeros(3)
    xi_ref = np.zeros(6)
    xi_ref[0::2] = target
    log = []
    for k in range(round(end_s / DT)):
        t = k * DT
        xi = np.zeros(6)
        xi[0::2], xi[1::2] = position, velocity
        u = controller.step(
            ControlInput(DT, xi, xi_ref, np.zeros(3), MASS, 0.0, fill_fraction=fill)
        )
        accel = (u + disturbance(t)) / MASS - np.array([0.0, 0.0, GRAVITY_MPS2])
        velocity = velocity + accel * DT
        position = position + velocity * DT
        diag = controller.diagnostics
        log.append(
            {
                "t": t,
                "u": u,
                "error": np.linalg.norm(position - target),
                "R_hat": float(diag["R_hat"][0]),
                "nn": float(np.linalg.norm(diag["slosh_estimate"])),
                "switching": float(np.linalg.norm(diag["switching_term"])),
                "theta": np.diag(diag["Theta_hat"]).copy(),
                "W_hat": diag["W_hat"],
                "nn_inputs": diag["nn_inputs"],
            }
        )
    return log


def window(log, start, stop, key):
    return np.array([row[key] for row in log if start <= row["t"] < stop])


def test_adaptive_parts_move_under_slosh_and_wind_and_settle_after():
    """The scaled-PI gain set: the field default (R_hat, NN) plus a Theta law that moves."""
    gains = field_gains(SCALED_PI)
    log = fly(gains)
    paper_units = fly(gains.model_copy(update={"adaptation_units": "paper"}))
    theta0 = np.asarray(gains.pi_theta_initial[:3])
    during = (ON_S, OFF_S)
    r_peak = window(log, *during, "R_hat").max()
    nn_peak = window(log, *during, "nn").max()
    theta_excess = (window(log, *during, "theta") - theta0).max()
    # the printed units leave them inert; in physical units they do work
    assert r_peak > 10.0 * window(paper_units, *during, "R_hat").max()
    assert window(log, *during, "switching").max() > 2.0  # N
    assert nn_peak > 0.1 * np.linalg.norm(SLOSH_N)  # a fraction of the slosh force
    assert nn_peak > 10.0 * window(paper_units, *during, "nn").max()
    printed_pi = fly(field_gains())  # the default: Theta law as printed
    for key in ("R_hat", "nn"):  # the default's NN and switching are the same
        np.testing.assert_allclose(
            window(printed_pi, 0.0, ON_S, key), window(log, 0.0, ON_S, key), atol=1e-12
        )
    printed_excess = (window(printed_pi, *during, "theta") - theta0).max()
    assert theta_excess > 0.03 * theta0.max()
    assert theta_excess > 4.0 * printed_excess
    # the closed loop holds the hover through it
    assert window(log, *during, "error").max() < 0.5
    # and they settle towards their leakage targets (R = 0, W = 0, Theta = Theta0)
    tail = (END_S - 1.0, END_S)
    assert window(log, *tail, "R_hat").max() < 0.2 * r_peak
    assert window(log, *tail, "nn").max() < 0.2 * nn_peak
    assert (np.abs(window(log, *tail, "theta") - theta0)).max() < 0.2 * theta_excess
    assert window(log, *tail, "error").max() < 0.02


def test_nn_inputs_are_bounded_and_blind_to_where_the_vehicle_is():
    gains = field_gains()
    here = fly(gains, end_s=8.0)
    far = fly(gains, offset=(1000.0, -1000.0, 0.0), end_s=8.0)
    for a, b in zip(here, far, strict=True):
        assert np.all(np.abs(b["nn_inputs"]) <= 1.0)
        np.testing.assert_allclose(b["nn_inputs"], a["nn_inputs"], atol=1e-9)
        np.testing.assert_allclose(b["u"], a["u"], rtol=1e-9, atol=1e-6)
    # a vehicle a kilometre off its reference: every input clipped, none beyond 1
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    xi = np.array([1000.0, 40.0, -1000.0, -40.0, 500.0, 9.0])
    controller.step(ControlInput(DT, xi, np.zeros(6), np.zeros(3), MASS, 0.0, fill_fraction=3.0))
    inputs = controller.diagnostics["nn_inputs"]
    assert inputs.shape == (11,) and np.all(np.abs(inputs) <= 1.0)
    assert np.all(np.abs(inputs[:9]) == 1.0) and inputs[9] == 1.0 and inputs[10] == 1.0


def test_fill_level_is_an_nn_input():
    gains = field_gains(nn_initial_weight_range=(0.5, 1.0))
    outputs = {}
    for fill in (None, 0.0, 1.0):
        controller = AipiSmc(gains, Channels.TRANSLATIONAL)
        inp = ControlInput(DT, np.zeros(6), np.zeros(6), np.zeros(3), MASS, 0.0)
        inp.fill_fraction = fill
        controller.step(inp)
        outputs[fill] = controller.diagnostics
    assert outputs[None]["nn_inputs"][9] == 0.0  # unknown: neutral
    assert outputs[0.0]["nn_inputs"][9] == -1.0 and outputs[1.0]["nn_inputs"][9] == 1.0
    assert not np.allclose(outputs[0.0]["slosh_estimate"], outputs[1.0]["slosh_estimate"])


def test_fill_fraction_is_liquid_over_capacity():
    from offboard.estimation import MassEstimate, TankEstimatorConfig, TankMassEstimator
    from offboard.estimation.liquid_mass import TankFault

    # 12 L in a 16 L tank is 3/4 full, whatever the dry mass (not 12 kg / 30 kg = 0.4)
    estimate = MassEstimate(
        12.0, -0.1, 30.0, True, TankFault.NONE, 12.0, 0.1, 6.0, 0.0, 3, 0, tank_capacity_l=16.0
    )
    assert estimate.fill_fraction == pytest.approx(0.75)
    unknown = MassEstimate(12.0, -0.1, 30.0, True, TankFault.NONE, 12.0, 0.1, 6.0, 0.0, 3, 0)
    assert unknown.fill_fraction is None
    cfg = TankEstimatorConfig(dry_mass_kg=18.0, capacity_l=20.0, initial_volume_l=5.0)
    assert TankMassEstimator(cfg).estimate.fill_fraction == pytest.approx(0.25)


@pytest.mark.parametrize(
    "switch, quiet",
    [("use_nn", ("nn",)), ("use_switching", ("R_hat", "switching")), ("adaptive_pi", ("theta",))],
)
def test_each_ablation_switch_removes_its_part(switch, quiet):
    gains = field_gains(**{switch: False})
    log = fly(gains, end_s=8.0)
    theta0 = np.asarray(gains.pi_theta_initial[:3])
    for key in quiet:
        values = window(log, 0.0, 8.0, key)
        if key == "theta":
            values = values - theta0
        assert np.all(values == 0.0), key
    if switch == "use_nn":
        assert all(np.all(row["W_hat"] == 0.0) for row in log)
    # the other parts still work
    for key in ("nn", "R_hat"):
        if key not in quiet:
            assert window(log, 0.0, 8.0, key).max() > 0.0


def test_ablation_gain_files():
    default = field_gains()
    scaled = field_gains(SCALED_PI)
    pi_law = {"pi_adaptation_rate", "pi_adaptation_error_scale", "pi_theta_max_ratio"}
    assert scaled.model_dump(exclude=pi_law) == default.model_dump(exclude=pi_law)
    assert scaled.pi_adaptation_error_scale[:3] < default.pi_adaptation_error_scale[:3]
    variants = {
        name: load_config(AipiSmcGains, ABLATION.format(name))
        for name in ("observer", "nn", "switching", "full")
    }
    assert variants["full"] == default
    switches = {name: (g.use_nn, g.use_switching, g.adaptive_pi) for name, g in variants.items()}
    assert switches == {
        "observer": (False, False, False),
        "nn": (True, False, False),
        "switching": (True, True, False),
        "full": (True, True, True),
    }
    # apart from the switches they are the default
    keys = {"use_nn", "use_switching", "adaptive_pi"}
    for gains in variants.values():
        assert gains.model_dump(exclude=keys) == default.model_dump(exclude=keys)


def _paper_nn_reference(gains, xi):
    """The printed NN (eq. 20) on the absolute state, in numpy, at W_hat(0)."""
    full = gains.matrices()
    phi = np.tanh(0.5 * full["v_in"][:, :6] @ xi)
    return full["w0"][:, :3].T @ phi


def test_paper_variant_is_the_printed_form():
    gains = AipiSmcGains.paper_printed(1)
    assert load_config(AipiSmcGains, "configs/gains/paper-table1/aipi_smc-paper.toml") == gains
    assert gains.nn_inputs == "paper_state" and gains.adaptation_units == "paper"
    assert gains.use_nn and gains.use_switching and gains.adaptive_pi
    xi = np.array([12.0, 0.3, -7.0, -0.2, 3.0, 0.1])
    ref = np.array([11.5, 0.0, -7.2, 0.0, 3.0, 0.0])
    controller = AipiSmc(gains, Channels.TRANSLATIONAL)
    controller.step(ControlInput(DT, xi, ref, np.zeros(3), 17.0, 0.0))
    # the NN sees the absolute state, as printed
    np.testing.assert_allclose(
        controller.diagnostics["slosh_estimate"], _paper_nn_reference(gains, xi)
    )
    # R_hat is driven by Xi1^T S = S_rate / M (eq. 29 with R_hat(0) = 0)
    for _ in range(2):
        xi = xi + 0.01 * np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
        controller.step(ControlInput(DT, xi, ref, np.zeros(3), 17.0, 0.0))
    diag = controller.diagnostics
    np.testing.assert_allclose(diag["adaptation_drive"], diag["S"][1::2] / 17.0)
    # the paper gains with the new fields spelt out give the same output, step by step
    spelt = gains.model_copy(
        update={"nn_inputs": "paper_state", "adaptation_units": "paper", "use_nn": True}
    )
    a, b = AipiSmc(gains, Channels.TRANSLATIONAL), AipiSmc(spelt, Channels.TRANSLATIONAL)
    rng = np.random.default_rng(3)
    for _ in range(50):
        state = ref + 0.2 * rng.normal(size=6)
        np.testing.assert_array_equal(
            a.step(ControlInput(DT, state, ref, np.zeros(3), 17.0, -0.01)),
            b.step(ControlInput(DT, state, ref, np.zeros(3), 17.0, -0.01)),
        )
