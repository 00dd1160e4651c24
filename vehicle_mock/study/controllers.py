"""Adapters that fly any controller of ``offboard.control`` in the study's loop.

The 6-channel path (paper Fig. 2): the controller's translational outputs are a world
force ``u1``; :func:`force_to_attitude_thrust` turns it into the collective thrust and
the roll/pitch command (yaw from the reference). The rotational channels track that
attitude command and output body torques; the plant's mixer turns thrust and torques
into rotor speeds.

The attitude command of step ``k`` is formed from the force of step ``k``, but the
rotational channels of step ``k`` run in the same ``step`` call, so they track the
command of step ``k - 1`` (one control period, 4 ms at 250 Hz), smoothed by a
critically damped second-order reference model (:class:`AttitudeCommandShaper`, 20
rad/s by default) that also gives the rate and acceleration references — unless the
controller forms its own attitude reference (it then reports ``attitude_sp_rpy_rad`` in
its diagnostics, as the PX4 cascade does).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from offboard.control import (
    ControlInput,
    Controller,
    TiltThrustLimits,
    body_rates_to_euler_rates,
    force_to_attitude_thrust,
    state_vector,
)
from offboard.frames import quat_to_rotation_matrix
from offboard.missions import ReferenceSample

if TYPE_CHECKING:
    from offboard.estimation import MassEstimate
    from vehicle_mock.plant import DisturbanceTruth, PlantState


@dataclass
class StudyTick:
    """What the study loop hands a controller adapter each control period: the
    measured state and the estimates, plus the plant's truth for the one controller
    allowed to read it."""

    t_s: float
    dt_s: float
    xi: np.ndarray  # (12,) measured state, yaw unwrapped next to the reference yaw
    reference: ReferenceSample
    yaw_ref_rad: float  # unwrapped continuously over the run
    mass: MassEstimate  # from the level sensor + estimator (truth for "reference")
    inertia_diag_kgm2: np.ndarray
    plant_state: PlantState
    # only the reference controller may read it; None on the periods the loop skips it
    truth: DisturbanceTruth | None
    # for a controller that reads the truth: what the truth alone does not say at the
    # instant of the control (the loads held over the coming period, the slosh mass)
    truth_extras: dict[str, Any] | None = None


@dataclass
class ControlOutput:
    thrust_n: float
    torque_body_nm: np.ndarray
    force_world_n: np.ndarray
    xi_ref: np.ndarray  # (12,) the reference every channel actually tracked this step
    saturated: bool
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)


class StudyController(Protocol):
    name: str

    def reset(self) -> None: ...

    def step(self, inp: StudyTick) -> ControlOutput: ...


class AttitudeCommandShaper:
    """Second-order, critically damped reference model for the roll/pitch command.

    ``angle'' = w^2 (cmd - angle) - 2 w angle'``: the rotational channels get a smooth
    angle, its rate and its acceleration (feed-forward) instead of a raw command that
    can jump by tenths of a radian in one period (whose difference quotient would be
    a rate spike of tens of rad/s). Integrated exactly for a command held over dt.
    """

    def __init__(self, size: int = 2, natural_frequency_radps: float = 20.0) -> None:
        self.size = size
        self.natural_frequency_radps = natural_frequency_radps
        self.reset()

    def reset(self, angle: np.ndarray | None = None) -> None:
        self.angle = np.zeros(self.size) if angle is None else np.array(angle, dtype=float)
        self.rate = np.zeros(self.size)
        self.acceleration = np.zeros(self.size)
        self.started = angle is not None

    def update(self, dt_s: float, command: np.ndarray) -> None:
        w = self.natural_frequency_radps
        e0 = self.angle - command
        v0 = self.rate
        # exact solution of the critically damped system over dt
        decay = math.exp(-w * dt_s)
        c2 = v0 + w * e0
        e1 = (e0 + c2 * dt_s) * decay
        v1 = (c2 - w * (e0 + c2 * dt_s)) * decay
        self.angle = command + e1
        self.rate = v1
        self.acceleration = -(w * w) * e1 - 2 * w * v1


# extracts disturbance estimates (world N / body N m) from a controller's diagnostics
EstimateExtractor = Callable[[dict[str, np.ndarray], StudyTick], dict[str, np.ndarray]]
# hands a controller the plant's truth before it steps
TruthFeed = Callable[[Controller, StudyTick], None]


@dataclass
class SixChannelAdapter:
    """Runs a ``Controller`` (AipiSmc, PidController, Px4CascadeController,
    ReferenceController) on ``Channels.ALL``."""

    name: str
    controller: Controller
    limits: TiltThrustLimits
    estimate_extractor: EstimateExtractor | None = None
    # the reference controller reads the plant's truth through this hook
    truth_feed: TruthFeed | None = None
    diagnostic_keys: tuple[str, ...] = ()
    # the run gives it the plant's true mass (see run_study)
    uses_truth: bool = False

    attitude_shaping_radps: float = 20.0
    # pass what the vehicle actually received last period to controllers whose observer
    # can use it (AipiSmc ``applied_input_prev``): the force R_measured e3 T and the body
    # torque, both as achieved by the mixer after its saturation (the allocator knows
    # what it could deliver; PX4's control allocator reports the same)
    report_applied_force: bool = False

    def __post_init__(self) -> None:
        self._shaper = AttitudeCommandShaper(2, self.attitude_shaping_radps)
        self.reset()

    def reset(self) -> None:
        self.controller.reset()
        self._shaper.reset()
        self._thrust_prev: float | None = None
        self._torque_achieved: np.ndarray | None = None

    def notify_allocation(self, thrust_n: float, torque_body_nm: np.ndarray) -> None:
        """What the mixer delivered for the last command (after saturation)."""
        self._thrust_prev = float(thrust_n)
        self._torque_achieved = np.asarray(torque_body_nm, dtype=float).copy()

    def step(self, inp: StudyTick) -> ControlOutput:
        ref = inp.reference
        dt = inp.dt_s
        shaper = self._shaper
        if not shaper.started:  # first step: start from the current attitude
            shaper.reset(np.array([inp.xi[6], inp.xi[8]]))
        angle, rate, accel = shaper.angle, shaper.rate, shaper.acceleration
        xi_ref = state_vector(
            ref.position_enu_m, ref.velocity_enu_mps,
            np.array([angle[0], angle[1], inp.yaw_ref_rad]),
            np.array([rate[0], rate[1], ref.yaw_rate_radps]),
        )  # fmt: skip
        accel_ref = np.array(
            [*ref.acceleration_enu_mps2, accel[0], accel[1], ref.yaw_acceleration_radps2]
        )
        if self.truth_feed is not None:
            self.truth_feed(self.controller, inp)
        applied = None
        if self.report_applied_force and self._thrust_prev is not None:
            body_z = quat_to_rotation_matrix(inp.plant_state.q_body_to_enu)[:, 2]
            force = body_z * self._thrust_prev
            applied = (
                force if self._torque_achieved is None
                else np.concatenate([force, self._torque_achieved])
            )  # fmt: skip
        u = self.controller.step(
            ControlInput(
                dt_s=dt, xi=inp.xi, xi_ref=xi_ref, accel_ref=accel_ref,
                mass_kg=inp.mass.total_mass_kg, mass_rate_kgps=inp.mass.liquid_mass_rate_kgps,
                inertia_diag_kgm2=inp.inertia_diag_kgm2, applied_input_prev=applied,
            )
        )  # fmt: skip
        u = np.asarray(u, dtype=float)
        diagnostics = self.controller.diagnostics
        setpoint = force_to_attitude_thrust(u[:3], inp.yaw_ref_rad, self.limits)
        torque = u[3:6]
        if not np.all(np.isfinite(torque)):
            raise FloatingPointError(f"{self.name}: non-finite torque {torque!r}")
        used_ref = xi_ref.copy()
        own = diagnostics.get("attitude_sp_rpy_rad")
        if own is not None:  # the controller formed its attitude command itself
            used_ref[6], used_ref[8] = float(own[0]), float(own[1])
            rate_sp = diagnostics.get("rate_sp_flu_radps")
            if rate_sp is not None:
                euler_rate = body_rates_to_euler_rates(inp.xi[6], inp.xi[8], rate_sp)
                used_ref[7], used_ref[9] = float(euler_rate[0]), float(euler_rate[1])
        self._thrust_prev, self._torque_achieved = float(setpoint.thrust_n), None
        # the attitude reference of the next step
        shaper.update(dt, np.array([setpoint.roll_rad, setpoint.pitch_rad]))
        estimates = self.estimate_extractor(diagnostics, inp) if self.estimate_extractor else {}
        kept = {k: np.asarray(diagnostics[k], dtype=float) for k in self.diagnostic_keys
                if k in diagnostics}  # fmt: skip
        return ControlOutput(
            thrust_n=float(setpoint.thrust_n),
            torque_body_nm=torque.copy(),
            force_world_n=u[:3].copy(),
            xi_ref=used_ref,
            saturated=bool(setpoint.saturated),
            estimates=estimates,
            diagnostics=kept,
        )


def wrap_near(angle: float, center: float) -> float:
    """``angle`` shifted by a multiple of 2 pi to lie within pi of ``center``."""
    return center + (angle - center + math.pi) % (2 * math.pi) - math.pi
