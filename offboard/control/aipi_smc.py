"""AIPI-SMC: adaptive integral sliding-mode control with an NN slosh identifier, a
nonlinear disturbance observer and an adaptive PI nominal controller (the paper's
section 4; where its printed equations contradict each other or the stability proof,
the corrected form is used and named below, ``docs/control.md`` gives the reasons).

Per step (``AipiSmc.step``), with ``z = xi - y_r`` and ``g = diag(1/M, .., 1/I)``:

* NN identifier (eq. 20): ``Delta ~ W^T phi(xi)``, ``phi_j = 2/(1+exp(-V_j xi)) - 1``,
  ``V`` fixed, ``W_dot = Gamma_n (phi S^T Xi1 - n1 W)`` (eq. 30 with the leakage sign
  the proof needs).
* Disturbance observer (eq. 22, corrected): ``D_hat = Lambda (z - zeta)``,
  ``zeta_dot = A z + F_z + B g (u + W^T phi) + D_hat``, ``zeta(0) = z(0)``.
* Integral sliding surface (eq. 25, ``Pi = H = I``):
  ``S = z - z(0) - int(A z + F_z + B g u_o)``; ``Xi1 = B g``, ``Xi2 = pinv(Xi1)``.
* Sliding-mode part (eq. 26): ``u_s = -W^T phi - R_hat sgn_iota(Xi1^T S) - Xi2 D_hat
  - K_s S`` with ``sgn_iota(s) = (2/pi) atan(s/iota)`` (Remark 4.3) and
  ``R_hat_dot = alpha_o (sum |Xi1^T S| - lambda_b R_hat)`` (eq. 29).
* Adaptive PI nominal (eq. 35-39): ``e_z = R1 z + R2 int z``, ``u_o = -s0 Theta e_z``,
  ``Theta_dot = Gamma_p (s0 |e_z|^2 K1 - s1 (Theta - Theta0))``.
* Total (eq. 43): ``u = u_s + u_o``.

The departures from the printed text (known dynamics fed forward, mass-scaled nominal
gains, structured ``K_s``, leakage towards ``Theta0``, the integral zone of ``int z``,
the optional low-pass on the switching term and anti-windup from the applied input) are
switches in
:class:`AipiSmcGains` and are listed with their reasons in ``docs/control.md``. So are
the field default's ``nn_inputs = "normalised"`` (the NN on bounded tracking errors,
rates and the fill level instead of the absolute state), ``adaptation_units =
"physical"`` (eq. 29-30 driven by ``S_rate`` rather than ``Xi1^T S = S_rate / M``,
``R_hat`` and ``W^T phi`` accelerations) and the ablation switches ``use_nn``,
``use_switching``, ``adaptive_pi``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from offboard.configuration import StrictModel
from offboard.control._aipi_core import KERNEL_PARAMETERS, aipi_smc_step
from offboard.control.common import (
    GRAVITY_MPS2,
    Channels,
    ControlInput,
    NonFiniteInputError,
    NonFiniteOutputError,
    Positive,
    SixNonNegative,
    SixPositive,
    checked_inputs,
)
from offboard.control.mapping import TiltThrustLimits, force_to_attitude_thrust
from offboard.vec import all_finite, norm

Matrix = list[list[float]]

STATE_SIZE = 12
CHANNELS = 6
# normalised NN inputs of the six channels: position errors, rate errors, rates, the
# fill feature and a constant (AipiSmcGains.nn_inputs = "normalised")
NORMALISED_INPUTS = 3 * CHANNELS + 2

# Scale factors of the printed random matrices (section 5.1).
PAPER_R1_SCALE = 20.0
PAPER_R2_SCALE = 2.0
PAPER_K1_SCALE = 7.0


def _shape_checked(value: Matrix | None, shape: tuple[int, int], name: str) -> Matrix | None:
    if value is None:
        return None
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name} must be a {shape[0]}x{shape[1]} matrix, got shape {array.shape}")
    if not all_finite(array):
        raise ValueError(f"{name} must be finite")
    return value


class AipiSmcGains(StrictModel):
    """Gains of :class:`AipiSmc`, sized for all six channels (the translational
    controller uses the x, y, z part: first three channels / first six state rows).

    ``structure`` picks how the matrices ``R1, R2, K1, K_s`` are built:
    ``per_channel`` — block-diagonal from the per-channel vectors (the project's tuned
    design); ``paper_random`` — as printed in section 5.1, ``R1 = 20 rand(6,12)``,
    ``R2 = 2 rand(6,12)``, ``K1 = 7 rand(6,6)``, ``K_s = rand(6,12)``, drawn from
    ``seed``. Explicit ``*_matrix`` fields override either.
    """

    structure: Literal["per_channel", "paper_random"] = "per_channel"
    seed: int = 0

    # NN identifier (eq. 20, 30)
    hidden_units: int = Field(default=11, ge=1, le=64)
    nn_input_weight_range: tuple[float, float] = (-0.5, 0.5)
    nn_initial_weight_range: tuple[float, float] = (0.0, 0.0)
    nn_learning_rate: float = Field(default=0.5, ge=0.0)  # Gamma_n (times identity)
    nn_leakage: float = Field(default=0.5, gt=0.0)  # n1
    nn_input_weights_matrix: Matrix | None = None  # V, hidden x 12 (normalised: x 20)
    # what the NN sees: "paper_state" = xi as printed (absolute positions included),
    # "normalised" = per channel the position error, rate error and rate, each divided
    # by its scale and clipped to [-1, 1], the fill level (2 f - 1) and a constant
    nn_inputs: Literal["paper_state", "normalised"] = "paper_state"
    nn_position_error_scale: SixPositive = (1.0, 1.0, 1.0, 0.2, 0.2, 0.2)  # m, rad
    nn_rate_error_scale: SixPositive = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # m/s, rad/s
    nn_rate_scale: SixPositive = (5.0, 5.0, 5.0, 2.0, 2.0, 2.0)  # m/s, rad/s
    # units of the adaptation laws (eq. 29-30): "paper" = driven by Xi1^T S = g S_rate
    # (1e-3 on a 30 kg vehicle), R_hat and W_hat^T phi in N / N m; "physical" = driven
    # by S_rate (m/s, rad/s), R_hat and W_hat^T phi accelerations, times g^-1 in u_s
    # (the boundary layer is then in m/s, rad/s)
    adaptation_units: Literal["paper", "physical"] = "paper"
    # ablation: each adaptive part of u can be switched off (its state stays at its
    # initial value and its diagnostic at zero); all off = PI + disturbance observer
    use_nn: bool = True
    use_switching: bool = True
    adaptive_pi: bool = True
    nn_initial_weights_matrix: Matrix | None = None  # W_hat(0), hidden x 6

    # Disturbance observer (eq. 22): Lambda per channel (position and rate rows)
    observer_gain: SixPositive = (3.75,) * 6

    # Switching term (eq. 26, 29) and boundary layer (Remark 4.3)
    switching_rate: float = Field(default=10.0, ge=0.0)  # alpha_o
    switching_leakage: float = Field(default=0.7, gt=0.0)  # lambda_b
    switching_per_channel: bool = False
    boundary_layer: SixPositive = (0.000625,) * 6  # iota, in units of Xi1^T S
    # first-order low-pass on R_hat sgn_iota(Xi1^T S) (Remark 4.3), s; 0 = none
    switching_filter_s: float = Field(default=0.0, ge=0.0)

    # Sliding damping K_s: structured K_s = diag(k_s) Xi2 (1/s) or a raw 6x12 matrix
    sliding_damping: SixNonNegative = (1.0,) * 6
    sliding_damping_matrix: Matrix | None = None

    # Adaptive PI nominal (eq. 35-39), per channel: e_z = r1_rate zdot + r1_pos z + r2 int z
    pi_r1_position: SixNonNegative = (1.0, 1.0, 1.0, 2.5, 2.5, 2.5)
    pi_r1_rate: SixNonNegative = (1.0,) * 6
    pi_r2_position: SixNonNegative = (0.25, 0.25, 0.25, 0.25, 0.25, 0.25)
    pi_k1: SixNonNegative = (1.0,) * 6
    pi_s0: float = Field(default=14.0, gt=0.0)  # varsigma_0
    pi_s1: float = Field(default=10.0, ge=0.0)  # varsigma_1
    pi_adaptation_rate: SixNonNegative = (0.01,) * 6  # Gamma_p diagonal
    # Theta(0) and the value the leakage pulls towards; s0 * theta = rate gain (1/s)
    pi_theta_initial: SixNonNegative = (4.0 / 14.0,) * 3 + (10.0 / 14.0,) * 3
    pi_theta_max: float = Field(default=10.0, gt=0.0)
    # cap each diagonal Theta entry at this multiple of Theta0 (0: pi_theta_max only)
    pi_theta_max_ratio: float = Field(default=2.0, ge=0.0)
    # adapt each channel's Theta from its own e_z,i^2 instead of |e_z|^2 (eq. 39)
    pi_adaptation_per_channel: bool = True
    # e_z in the Theta law is taken relative to this scale (m/s, rad/s; 1 = as printed)
    pi_adaptation_error_scale: SixPositive = (1.0,) * 6
    pi_r1_matrix: Matrix | None = None
    pi_r2_matrix: Matrix | None = None
    pi_k1_matrix: Matrix | None = None

    # Structure switches (docs/control.md, "Departures")
    feedforward_known_dynamics: bool = True
    # Channels.ALL: the observer integrates the force realised by the thrust |u| along
    # the measured body z axis (eq. 14), not the commanded vector (see "Bandwidths")
    observer_realised_thrust: bool = True
    nominal_mass_scaled: bool = True

    integral_limit: float = Field(default=50.0, gt=0.0)  # on each entry of int z
    # integrate z_i only while |position error_i| < zone_i (m, rad; 0 = always)
    integral_zone: SixNonNegative = (0.3, 0.3, 0.3, 0.1, 0.1, 0.1)
    # applied_input_prev short of the command by more than this fraction (torque per
    # axis, force magnitude) counts as saturated: int z, R_hat, W_hat growth held
    # (0 = off: only the output limits of the constructor mark a channel)
    saturation_tolerance: float = Field(default=0.0, ge=0.0)
    # Theta does not grow on a channel whose applied input (applied_input_prev) missed
    # the command by more than this fraction of |u| (the force as a vector: attitude lag
    # counts, unlike saturation_tolerance), so that the adaptive PI does not raise its
    # gain on the error of a loop it cannot speed up; the leakage still acts (0 = off)
    pi_adaptation_hold_tolerance: float = Field(default=0.0, ge=0.0)
    # clamp the output to attitude_limits (tilt, thrust; vertical first) when the
    # constructor is given no limits, with the anti-windup of constructor limits (int z,
    # R_hat, W_hat, Theta held while clamped). False: only a clamp after the law (the
    # control step's), which the law's integrators and Theta do not see (as before)
    clamp_to_envelope: bool = False
    gravity_mps2: float = Field(default=GRAVITY_MPS2, gt=0.0)
    inertia_diag_kgm2: tuple[Positive, Positive, Positive] | None = None
    # Channels.ALL with roll/pitch references left NaN: limits of the internal
    # force -> attitude mapping, and the time constant of its rate estimate.
    attitude_limits: TiltThrustLimits = TiltThrustLimits(tilt_max_rad=math.radians(35.0))
    attitude_reference_rate_filter_s: float = Field(default=0.05, gt=0.0)

    @field_validator("nn_input_weight_range", "nn_initial_weight_range")
    @classmethod
    def _ordered_range(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not (math.isfinite(value[0]) and math.isfinite(value[1])) or value[1] < value[0]:
            raise ValueError("range must be finite (low, high) with low <= high")
        return value

    @model_validator(mode="after")
    def _matrix_shapes(self) -> AipiSmcGains:
        h = self.hidden_units
        inputs = NORMALISED_INPUTS if self.nn_inputs == "normalised" else STATE_SIZE
        _shape_checked(self.nn_input_weights_matrix, (h, inputs), "nn_input_weights_matrix")
        _shape_checked(self.nn_initial_weights_matrix, (h, CHANNELS), "nn_initial_weights_matrix")
        _shape_checked(
            self.sliding_damping_matrix, (CHANNELS, STATE_SIZE), "sliding_damping_matrix"
        )
        _shape_checked(self.pi_r1_matrix, (CHANNELS, STATE_SIZE), "pi_r1_matrix")
        _shape_checked(self.pi_r2_matrix, (CHANNELS, STATE_SIZE), "pi_r2_matrix")
        _shape_checked(self.pi_k1_matrix, (CHANNELS, CHANNELS), "pi_k1_matrix")
        return self

    @classmethod
    def paper_printed(cls, seed: int = 1) -> AipiSmcGains:
        """The gain set printed in section 5.1 (random matrices drawn from ``seed``).

        ``Gamma_p`` is not given in the paper (1 is used); the boundary layer ``iota``
        is "a small constant" (0.01). The structural corrections of the reading
        (observer state, leakage sign, pseudo-inverse ``Xi2``) apply; the project's
        own departures are switched off except the known-dynamics feed-forward,
        without which gravity (known, in ``f``) would have to be learnt by the
        integrator of the PI.
        """
        return cls(
            structure="paper_random",
            seed=seed,
            hidden_units=11,
            nn_input_weight_range=(0.0, 1.0),
            nn_initial_weight_range=(0.0, 1.0),
            nn_learning_rate=3e-3,
            nn_leakage=0.5,
            observer_gain=(15.0,) * 6,
            switching_rate=10.0,
            switching_leakage=0.7,
            switching_per_channel=False,
            boundary_layer=(0.01,) * 6,
            integral_zone=(0.0,) * 6,
            pi_s0=14.0,
            pi_s1=1.8e-3,
            pi_adaptation_rate=(1e-3,) * 6,
            pi_theta_initial=(0.0,) * 6,
            pi_theta_max=1e6,
            pi_theta_max_ratio=0.0,
            pi_adaptation_per_channel=False,
            feedforward_known_dynamics=True,
            nominal_mass_scaled=False,
            nn_inputs="paper_state",
            adaptation_units="paper",
        )

    def matrices(self) -> dict[str, np.ndarray]:
        """The full-size (6-channel) matrices this gain set stands for."""
        rng = np.random.default_rng(self.seed)
        h = self.hidden_units
        low, high = self.nn_input_weight_range
        v_in = rng.uniform(low, high, size=(h, STATE_SIZE))
        low, high = self.nn_initial_weight_range
        w0 = rng.uniform(low, high, size=(h, CHANNELS))
        if self.structure == "paper_random":
            ks = rng.uniform(0.0, 1.0, size=(CHANNELS, STATE_SIZE))
            r1 = PAPER_R1_SCALE * rng.uniform(0.0, 1.0, size=(CHANNELS, STATE_SIZE))
            r2 = PAPER_R2_SCALE * rng.uniform(0.0, 1.0, size=(CHANNELS, STATE_SIZE))
            k1 = PAPER_K1_SCALE * rng.uniform(0.0, 1.0, size=(CHANNELS, CHANNELS))
        else:
            ks = np.zeros((CHANNELS, STATE_SIZE))
            r1 = np.zeros((CHANNELS, STATE_SIZE))
            r2 = np.zeros((CHANNELS, STATE_SIZE))
            for i in range(CHANNELS):
                r1[i, 2 * i] = self.pi_r1_position[i]
                r1[i, 2 * i + 1] = self.pi_r1_rate[i]
                r2[i, 2 * i] = self.pi_r2_position[i]
            k1 = np.diag(self.pi_k1)
        explicit = {
            "v_in": self.nn_input_weights_matrix,
            "w0": self.nn_initial_weights_matrix,
            "ks": self.sliding_damping_matrix,
            "r1": self.pi_r1_matrix,
            "r2": self.pi_r2_matrix,
            "k1": self.pi_k1_matrix,
        }
        built = {"v_in": v_in, "w0": w0, "ks": ks, "r1": r1, "r2": r2, "k1": k1}
        for key, value in explicit.items():
            if value is not None:
                built[key] = np.asarray(value, dtype=float)
        if self.nn_inputs == "normalised" and self.nn_input_weights_matrix is None:
            # its own stream: the other matrices are the same whatever the NN sees
            low, high = self.nn_input_weight_range
            stream = np.random.default_rng([self.seed, NORMALISED_INPUTS])
            built["v_in"] = stream.uniform(low, high, size=(h, NORMALISED_INPUTS))
        built["theta0"] = np.diag(self.pi_theta_initial)
        return built

    @property
    def structured_sliding_damping(self) -> bool:
        return self.structure == "per_channel" and self.sliding_damping_matrix is None


class AipiSmc:
    """The composite controller of eq. 43 on 3 (translational) or 6 channels.

    ``step`` returns the world ENU force (N, gravity included) and, on
    ``Channels.ALL``, the body torques (N m). The mass and mass rate come from the
    caller's estimate. On ``Channels.ALL`` the roll and pitch references (``xi_ref``
    rows 6-9) may be NaN: they are then computed from the previous step's translational
    force by :func:`force_to_attitude_thrust` at the yaw reference (a one-sample delay
    that keeps the step a single vectorised evaluation), their rates by a filtered
    difference.
    """

    def __init__(
        self,
        gains: AipiSmcGains | None = None,
        channels: Channels = Channels.ALL,
        limits: TiltThrustLimits | None = None,
        torque_limit_nm: np.ndarray | None = None,
    ):
        self.gains = gains or AipiSmcGains()
        g = self.gains
        params = np.zeros(1, dtype=KERNEL_PARAMETERS)
        record = params[0]
        record["pi_s0"] = g.pi_s0
        record["pi_s1"] = g.pi_s1
        record["nn_leakage"] = g.nn_leakage
        record["switching_rate"] = g.switching_rate
        record["switching_leakage"] = g.switching_leakage
        record["integral_limit"] = g.integral_limit
        record["gravity_mps2"] = g.gravity_mps2
        record["switching_filter_s"] = g.switching_filter_s
        record["feedforward_known_dynamics"] = g.feedforward_known_dynamics
        record["nominal_mass_scaled"] = g.nominal_mass_scaled
        record["switching_per_channel"] = g.switching_per_channel
        record["structured_sliding_damping"] = g.structured_sliding_damping
        record["pi_adaptation_per_channel"] = g.pi_adaptation_per_channel
        record["nn_normalised"] = g.nn_inputs == "normalised"
        record["physical_adaptation"] = g.adaptation_units == "physical"
        record["use_nn"] = g.use_nn
        record["use_switching"] = g.use_switching
        record["adaptive_pi"] = g.adaptive_pi
        # What the vehicle can produce. The output is clamped to it and the observer,
        # the surface integral, int z and Theta see the clamped value (anti-windup).
        if limits is None and g.clamp_to_envelope:
            limits = g.attitude_limits
        if limits is not None:
            record["force_limited"] = True
            record["thrust_min_n"] = limits.thrust_min_n
            record["thrust_max_n"] = limits.thrust_max_n
            record["tan_tilt_max"] = math.tan(limits.tilt_max_rad)
        if torque_limit_nm is not None and channels is Channels.ALL:
            bounds = np.asarray(torque_limit_nm, dtype=float).reshape(3)
            if not all_finite(bounds) or np.any(bounds <= 0.0):
                raise ValueError(f"torque_limit_nm must be positive, got {bounds!r}")
            record["torque_limited"] = True
            record["torque_max_x_nm"], record["torque_max_y_nm"], record["torque_max_z_nm"] = bounds
        self._params = params
        self.channels = channels
        p = channels.count
        n = channels.state_size
        full = g.matrices()
        if g.nn_inputs == "normalised":
            # columns of the p channels' errors, rate errors and rates, fill, constant
            columns = [block * CHANNELS + i for block in range(3) for i in range(p)]
            columns += [3 * CHANNELS, 3 * CHANNELS + 1]
            self._v_in = np.ascontiguousarray(full["v_in"][:, columns])
        else:
            self._v_in = np.ascontiguousarray(full["v_in"][:, :n])
        self._w0 = np.ascontiguousarray(full["w0"][:, :p])
        self._ks = np.ascontiguousarray(full["ks"][:p, :n])
        self._r1 = np.ascontiguousarray(full["r1"][:p, :n])
        self._r2 = np.ascontiguousarray(full["r2"][:p, :n])
        self._k1 = np.ascontiguousarray(full["k1"][:p, :p])
        self._theta0 = np.ascontiguousarray(full["theta0"][:p, :p])
        self._lam = np.repeat(np.asarray(g.observer_gain[:p], dtype=float), 2)
        self._gamma_n = np.full(g.hidden_units, g.nn_learning_rate)
        self._pvec = np.zeros((8, p))
        self._pvec[0] = g.boundary_layer[:p]
        self._pvec[1] = g.sliding_damping[:p]
        self._pvec[2] = g.pi_adaptation_rate[:p]
        self._pvec[3] = g.integral_zone[:p]
        self._pvec[4] = g.nn_position_error_scale[:p]
        self._pvec[5] = g.nn_rate_error_scale[:p]
        self._pvec[6] = g.nn_rate_scale[:p]
        self._pvec[7] = g.pi_adaptation_error_scale[:p]
        cap = np.full((p, p), g.pi_theta_max)
        if g.pi_theta_max_ratio > 0.0:
            for i in range(p):
                if self._theta0[i, i] > 0.0:
                    cap[i, i] = min(cap[i, i], g.pi_theta_max_ratio * self._theta0[i, i])
        self._theta_cap = cap
        self._phys = np.zeros(9)
        self._ginv_prev = np.ones(6)
        self._u = np.zeros(p)
        self._diag = np.zeros((10, max(n, 3 * p + 2)))
        self._nn_input_count = self._v_in.shape[1]
        self.reset()

    def reset(self) -> None:
        p, n, h = self.channels.count, self.channels.state_size, self.gains.hidden_units
        self._vstate = np.zeros((10, n))
        self._w = np.zeros((2, h, p))
        self._w[0] = self._w0
        self._theta = np.zeros((2, p, p))
        self._theta[0] = self._theta0
        self._rhat = np.zeros((2, p))
        self._first = True
        self._diag[:] = 0.0
        self._u[:] = 0.0
        self._attitude_ref_prev: np.ndarray | None = None
        self._attitude_rate_ref = np.zeros(2)

    def step(self, inp: ControlInput) -> np.ndarray:
        """One control step; returns a new array ``u`` (3 or 6 entries).

        ``inp.applied_input_prev`` (3 or 6 entries, or just the 3 force entries) is
        what the vehicle actually received over the last interval, e.g. the world
        force ``R_measured e3 T_sent`` when the force is realised through an attitude
        loop. The observer then integrates the true input and does not mistake the
        attitude loop's lag for a disturbance (see docs/control.md, "Bandwidths").
        """
        dt_s, mass_kg, mass_rate_kgps = inp.dt_s, inp.mass_kg, inp.mass_rate_kgps
        inertia_diag_kgm2 = inp.inertia_diag_kgm2
        inertia_rate_diag_kgm2ps = inp.inertia_rate_diag_kgm2ps
        applied_input_prev = inp.applied_input_prev
        xi, xi_ref, accel_ref = inp.xi, inp.xi_ref, inp.accel_ref
        channels = self.channels
        xi_a = np.asarray(xi, dtype=float)
        ref_a = np.asarray(xi_ref, dtype=float)
        acc_a = np.asarray(accel_ref, dtype=float)
        n = channels.state_size
        if xi_a.shape != (n,) or ref_a.shape != (n,) or acc_a.shape != (channels.count,):
            self._explain_bad_input(
                dt_s, xi_a, ref_a, acc_a, mass_kg, mass_rate_kgps, inertia_diag_kgm2
            )
            raise ValueError("bad input shapes")
        phys = self._phys
        phys[0] = mass_kg
        phys[1] = mass_rate_kgps
        # the fill level for the normalised NN inputs (NaN: unknown, its input is 0)
        phys[8] = math.nan if inp.fill_fraction is None else inp.fill_fraction
        if channels is Channels.ALL:
            inertia = (
                inertia_diag_kgm2
                if inertia_diag_kgm2 is not None
                else (self.gains.inertia_diag_kgm2)
            )
            if inertia is None:
                raise ValueError("Channels.ALL needs inertia_diag_kgm2 (argument or gains)")
            phys[2:5] = inertia
            phys[5:8] = 0.0 if inertia_rate_diag_kgm2ps is None else inertia_rate_diag_kgm2ps
            if math.isnan(ref_a[6]) or math.isnan(ref_a[8]):
                ref_a = self._internal_attitude_reference(float(dt_s), ref_a, mass_kg)
        non_positive = not (phys[0] > 0.0) or (
            channels is Channels.ALL and not np.all(phys[2:5] > 0.0)
        )
        if non_positive and all_finite(phys[:8]):
            raise ValueError(f"mass and inertia must be positive, got {phys[:5]!r}")
        realised_thrust = False
        if applied_input_prev is not None and not self._first:
            self._use_applied_input(applied_input_prev)
        elif self.gains.observer_realised_thrust:
            realised_thrust = True
        status = aipi_smc_step(
            float(dt_s),
            self._first,
            realised_thrust,
            xi_a,
            ref_a,
            acc_a,
            phys,
            self._params,
            self._v_in,
            self._lam,
            self._pvec,
            self._ks,
            self._r1,
            self._r2,
            self._k1,
            self._gamma_n,
            self._theta0,
            self._theta_cap,
            self._vstate,
            self._w,
            self._theta,
            self._rhat,
            self._u,
            self._diag,
        )
        if status == 1:
            self._explain_bad_input(
                dt_s, xi_a, ref_a, acc_a, mass_kg, mass_rate_kgps, inertia_diag_kgm2
            )
            raise NonFiniteInputError(
                f"non-finite input: dt_s={dt_s!r} xi_ref={ref_a!r} phys={phys!r}"
            )
        if status == 2:
            raise NonFiniteOutputError("AIPI-SMC internal state diverged (non-finite output)")
        self._first = False
        self._ginv_prev[:3] = phys[0]
        self._ginv_prev[3:] = phys[2:5]
        return self._u.copy()

    def _explain_bad_input(
        self,
        dt_s: float,
        xi: np.ndarray,
        xi_ref: np.ndarray,
        accel_ref: np.ndarray,
        mass_kg: float,
        mass_rate: float,
        inertia: np.ndarray | None,
    ) -> None:
        """Raise the error naming the bad argument; the fast path only knows *that* one is bad.

        The kernel checks finiteness itself so that a good step pays for no Python-level
        validation; on failure this runs the full check to say which input it was.
        """
        checked_inputs(
            self.channels,
            dt_s,
            xi,
            xi_ref,
            accel_ref,
            mass_kg,
            mass_rate,
            inertia,
            self.gains.inertia_diag_kgm2,
        )

    def _use_applied_input(self, applied_input_prev: np.ndarray) -> None:
        applied = np.asarray(applied_input_prev, dtype=float).reshape(-1)
        count = applied.shape[0]
        if count not in (3, self.channels.count):
            raise ValueError(f"applied_input_prev must have 3 or {self.channels.count} entries")
        if not all_finite(applied):
            raise NonFiniteInputError(f"applied_input_prev is not finite: {applied!r}")
        # The stored observer derivative used u_prev / ginv_prev; swap in the applied input.
        ginv_prev = self._ginv_prev[:count]
        correction = (applied - self._u[:count]) / ginv_prev
        self._vstate[4, 1 : 2 * count : 2] += correction  # observer
        self._vstate[5, 1 : 2 * count : 2] += correction  # surface integral
        # the vehicle could not deliver the command: conditional integration (the
        # kernel holds int z, R_hat and W_hat growth of these channels this interval)
        hold = self.gains.pi_adaptation_hold_tolerance
        if hold > 0.0:
            # the force as a vector: a lagging attitude loop turns it away from the command
            scale = hold * max(norm(self._u[:3]), 1e-9)
            held = self._vstate[9]
            for i in range(count):
                bound = scale if i < 3 else hold * max(abs(self._u[i]), 1e-9)
                if abs(applied[i] - self._u[i]) > bound:
                    held[i] = 1.0
        tolerance = self.gains.saturation_tolerance
        if tolerance <= 0.0:
            return
        saturated = self._vstate[7]
        commanded_force = norm(self._u[:3])
        force_short = abs(norm(applied[:3]) - commanded_force)
        if force_short > tolerance * max(commanded_force, 1e-9):
            saturated[:3] = 1.0
        for i in range(3, count):
            if abs(applied[i] - self._u[i]) > tolerance * max(abs(self._u[i]), 1e-9):
                saturated[i] = 1.0

    def _internal_attitude_reference(
        self, dt_s: float, ref: np.ndarray, mass_kg: float
    ) -> np.ndarray:
        ref = ref.copy()
        yaw = float(ref[10])
        if self._first:
            force = np.array([0.0, 0.0, mass_kg * self.gains.gravity_mps2])
        else:
            force = self._u[:3]
        setpoint = force_to_attitude_thrust(force, yaw, self.gains.attitude_limits)
        angles = np.array([setpoint.roll_rad, setpoint.pitch_rad])
        if self._attitude_ref_prev is not None and dt_s > 0.0:
            raw = (angles - self._attitude_ref_prev) / dt_s
            alpha = dt_s / (self.gains.attitude_reference_rate_filter_s + dt_s)
            self._attitude_rate_ref = self._attitude_rate_ref + alpha * (
                raw - self._attitude_rate_ref
            )
        self._attitude_ref_prev = angles
        ref[6], ref[8] = angles
        ref[7], ref[9] = self._attitude_rate_ref
        return ref

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """Estimates and internal signals of the last step (copies), for plots:
        ``D_hat`` (12 or 6, observer, acceleration units per state row),
        ``disturbance_force_estimate`` (= ``Xi2 D_hat``, N / N m per channel),
        ``slosh_estimate`` (= ``W_hat^T phi``, N / N m), ``R_hat``, ``Theta_hat``,
        ``S`` (sliding surface), ``u_s``, ``u_o``, ``e_z``, ``u``, ``switching_term``
        (``R_hat sgn_iota``, N / N m), ``adaptation_drive`` (what drives eq. 29-30:
        ``Xi1^T S``, or ``S_rate`` with ``adaptation_units = "physical"``, also under
        its old name ``Xi1T_S``) and ``nn_inputs`` (what the NN saw)."""
        p, n = self.channels.count, self.channels.state_size
        d = self._diag
        r_hat = self._rhat[0].copy() if self.gains.switching_per_channel else self._rhat[0, :1]
        return {
            "D_hat": d[0, :n].copy(),
            "S": d[1, :n].copy(),
            "slosh_estimate": d[2, :p].copy(),
            "disturbance_force_estimate": d[3, :p].copy(),
            "u_s": d[4, :p].copy(),
            "u_o": d[5, :p].copy(),
            "Xi1T_S": d[6, :p].copy(),
            "adaptation_drive": d[6, :p].copy(),
            "switching_term": d[8, :p].copy(),
            "nn_inputs": d[9, : self._nn_input_count].copy(),
            "e_z": d[7, :p].copy(),
            "R_hat": r_hat.copy(),
            "Theta_hat": self._theta[0].copy(),
            "W_hat": self._w[0].copy(),
            "saturated": self._vstate[7, :p] > 0.5,
            "u": self._u.copy(),
        }
