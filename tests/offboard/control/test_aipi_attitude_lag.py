"""AIPI-SMC through a lagging attitude loop like ArduCopter's: the adaptive PI must not
raise its gain on the error of a loop it cannot speed up.

Pure closed loop (numpy, no mock): a 34 kg point mass whose horizontal force is the
thrust along a tilt that follows the commanded tilt through ArduCopter's input shaping
(a square-root controller with an angular-acceleration limit, ``ATC_INPUT_TC`` 0.15 s,
``ATC_ACCEL_R_MAX`` 400 deg/s^2 as in the sprayer's parameter file), a first-order
loop (0.2 s, the lag docs/firmware.md measures on this airframe) and a 60 ms delay;
the control step's 30 deg tilt clamp; a steady side wind with gusts; back-and-forth
spray lines at 4 m/s with 3 s turns. The law is told the applied force (measured
thrust axis x thrust sent), as ``ControlStep`` tells it.

On this loop the hand-default gains at ``Theta0`` are stable and twice ``Theta0`` is
not; the printed Theta law (eq. 39) grows on the turns' lag error, reaches its cap
within seconds and the loop falls into a saturated oscillation, as on the firmware
(docs/control.md, "The limit cycle on ArduCopter").
"""

import math

import numpy as np
import pytest

from offboard.configuration import load_config
from offboard.control import GRAVITY_MPS2, AipiSmc, AipiSmcGains, Channels, ControlInput

DEFAULT = "configs/gains/sprayer-30kg/aipi_smc-default.toml"
MASS = 34.0
DT = 0.01
SUBSTEPS = 4
END_S = 30.0
TAU_S, DELAY_S = 0.2, 0.06
INPUT_TC_S, ACCEL_MAX = 0.15, math.radians(400.0)
TILT_MAX = math.radians(30.0)
THRUST_MAX_N = 828.0
WIND_N = np.array([0.0, 20.0])
GUST_N = 10.0
SPEED, LINE_M, TURN_S = 4.0, 30.0, 3.0


def sqrt_controller(error: float, gain: float, accel_max: float) -> float:
    linear = accel_max / (gain * gain)
    if abs(error) <= linear:
        return gain * error
    return math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - linear / 2.0)), error)


def reference(t: float) -> tuple[float, float, float]:
    """x, vx, ax of lines along x joined by half-cosine turns (velocity reversal)."""
    leg = LINE_M / SPEED
    phase = t % (2.0 * leg + 2.0 * TURN_S)
    sign, start = 1.0, 0.0
    if phase >= leg + TURN_S:
        sign, start, phase = -1.0, LINE_M, phase - leg - TURN_S
    if phase < leg:
        return start + sign * SPEED * phase, sign * SPEED, 0.0
    s = (phase - leg) / TURN_S
    x = start + sign * (SPEED * leg + SPEED * TURN_S / math.pi * math.sin(math.pi * s))
    return (
        x,
        sign * SPEED * math.cos(math.pi * s),
        -sign * SPEED * math.pi / TURN_S * math.sin(math.pi * s),
    )


def fly(gains: AipiSmcGains, seed: int = 0) -> dict[str, np.ndarray]:
    law = AipiSmc(gains, Channels.TRANSLATIONAL)
    rng = np.random.default_rng(seed)
    p, v = np.array([0.0, 0.0, 3.0]), np.array([SPEED, 0.0, 0.0])
    tilt, shaped, shaped_rate, gust = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    queue = [(np.zeros(2), MASS * GRAVITY_MPS2)] * (round(DELAY_S / DT) + 1)
    applied = None
    error, saturated, theta = [], [], []
    for k in range(round(END_S / DT)):
        x_ref, vx_ref, ax_ref = reference(k * DT)
        u = law.step(
            ControlInput(
                dt_s=DT,
                xi=np.array([p[0], v[0], p[1], v[1], p[2], v[2]]),
                xi_ref=np.array([x_ref, vx_ref, 0.0, 0.0, 3.0, 0.0]),
                accel_ref=np.array([ax_ref, 0.0, 0.0]),
                mass_kg=MASS,
                mass_rate_kgps=0.0,
                applied_input_prev=applied,
                fill_fraction=1.0,
            )
        )
        vertical = min(max(u[2], 40.0), THRUST_MAX_N)  # the control step's clamp
        horizontal = np.array(u[:2])
        h_max = vertical * math.tan(TILT_MAX)
        clamped = float(np.linalg.norm(horizontal)) > h_max
        if clamped:
            horizontal *= h_max / float(np.linalg.norm(horizontal))
        thrust = math.hypot(vertical, float(np.linalg.norm(horizontal)))
        queue.append((np.arctan2(horizontal, vertical), thrust))
        lean_cmd, thrust_now = queue.pop(0)
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):
            for i in range(2):
                want = sqrt_controller(lean_cmd[i] - shaped[i], 1.0 / INPUT_TC_S, ACCEL_MAX)
                shaped_rate[i] += min(max(want - shaped_rate[i], -ACCEL_MAX * h), ACCEL_MAX * h)
                shaped[i] += shaped_rate[i] * h
            tilt += h / TAU_S * (shaped - tilt)
            gust += -gust * h / 2.0 + math.sqrt(h) * GUST_N * rng.normal(size=2)
            axis = np.array([math.sin(tilt[0]), math.sin(tilt[1]), 0.0])
            axis[2] = math.sqrt(1.0 - axis[0] ** 2 - axis[1] ** 2)
            force = axis * thrust_now
            force[:2] += WIND_N + gust - 3.0 * v[:2]
            v += (force / MASS - np.array([0.0, 0.0, GRAVITY_MPS2])) * h
            p += v * h
        axis = np.array([math.sin(tilt[0]), math.sin(tilt[1]), 0.0])
        axis[2] = math.sqrt(1.0 - axis[0] ** 2 - axis[1] ** 2)
        applied = axis * thrust  # the measured thrust axis x the thrust sent
        error.append(math.hypot(p[0] - x_ref, p[1]))
        saturated.append(clamped)
        theta.append(float(np.max(np.diag(law.diagnostics["Theta_hat"])[:2])))
    return {"error": np.array(error), "saturated": np.array(saturated), "theta": np.array(theta)}


@pytest.mark.slow  # three 30 s flights at 400 Hz in Python: ~4 CPU-s
def test_the_printed_theta_law_walks_the_lagged_loop_into_a_limit_cycle() -> None:
    """Before the fix (the printed Theta law, no clamp in the law): Theta reaches its cap
    and the command is clamped most of the second half; with Theta held while the
    applied force misses the command (and the law's own clamp) it stays near Theta0 and
    flies as well as the same law with Theta frozen at Theta0."""
    gains = load_config(AipiSmcGains, DEFAULT)
    theta0 = gains.pi_theta_initial[0]
    printed = fly(
        gains.model_copy(update={"pi_adaptation_hold_tolerance": 0.0, "clamp_to_envelope": False})
    )
    fixed = fly(gains)
    frozen = fly(gains.model_copy(update={"adaptive_pi": False}))
    half = round(END_S / DT / 2)
    assert printed["theta"].max() > 1.9 * theta0  # at its cap (2 Theta0)
    assert printed["saturated"][half:].mean() > 0.5
    assert fixed["theta"].max() < 1.15 * theta0
    assert fixed["saturated"][half:].mean() < 0.2
    p95 = {name: np.percentile(run["error"][half:], 95) for name, run in
           (("printed", printed), ("fixed", fixed), ("frozen", frozen))}  # fmt: skip
    assert p95["printed"] > 3.0 * p95["fixed"]
    assert p95["fixed"] < 1.2 * p95["frozen"]


def test_the_hold_is_off_in_the_printed_form() -> None:
    assert AipiSmcGains().pi_adaptation_hold_tolerance == 0.0
    assert not AipiSmcGains().clamp_to_envelope
    assert AipiSmcGains.paper_printed().pi_adaptation_hold_tolerance == 0.0
    assert not AipiSmcGains.paper_printed().clamp_to_envelope
