"""Named controllers for the study: how each one is built for a vehicle.

Gains come from ``configs/gains/<vehicle>/<controller>-study.toml`` (written by
``benchmarks/tune_controllers.py``) when that file exists, else the library's
defaults. ``aipi_smc_paper`` is AIPI-SMC with the gain set printed in the paper;
``pid_dob`` the PID with a disturbance observer (given the applied input, as AIPI-SMC).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from pydantic import BaseModel

from offboard.configuration import load_config
from offboard.control import Channels, Controller
from vehicle_mock.study.controllers import SixChannelAdapter, StudyTick
from vehicle_mock.study.gain_files import study_gains_path

if TYPE_CHECKING:
    from vehicle_mock.study.runner import ControllerContext, ControllerFactory

GainsT = TypeVar("GainsT", bound=BaseModel)

CONTROLLERS = ("aipi_smc", "pid", "px4_cascade", "reference")
EXTRA_CONTROLLERS = ("aipi_smc_paper", "pid_dob")

AIPI_DIAGNOSTIC_KEYS = ("R_hat", "Theta_hat", "S", "D_hat")


def _gains(
    model: type[GainsT],
    controller: str,
    context: ControllerContext,
    directory: Path | None,
    overrides: GainsT | None = None,
) -> GainsT | None:
    if overrides is not None:
        return overrides
    path = study_gains_path(controller, context.vehicle.name, directory)
    if path.is_file():
        return load_config(model, path, section="gains")
    return None


def aipi_estimates(diagnostics: dict[str, np.ndarray], inp: StudyTick) -> dict[str, np.ndarray]:
    """AIPI-SMC's estimates as loads on the vehicle: ``W^T phi`` is the slosh part (NN
    identifier), ``W^T phi + Xi2 D_hat`` the total (both cancelled by ``u_s``, eq. 26)."""
    slosh = np.asarray(diagnostics["slosh_estimate"], dtype=float)
    observer = np.asarray(diagnostics["disturbance_force_estimate"], dtype=float)
    total = slosh + observer
    return {
        "slosh_force_world_n": slosh[:3],
        "slosh_torque_body_nm": slosh[3:6],
        "disturbance_force_world_n": total[:3],
        "disturbance_torque_body_nm": total[3:6],
    }


def make_factory(name: str, gains: Any = None, directory: Path | None = None) -> ControllerFactory:
    """A ``ControllerFactory`` for a named controller (``gains`` overrides the file;
    ``directory`` the folder of the vehicles' gain folders, default ``configs/gains``)."""
    if name not in CONTROLLERS + EXTRA_CONTROLLERS:
        raise ValueError(
            f"unknown controller {name!r}; choose from {CONTROLLERS + EXTRA_CONTROLLERS}"
        )

    def factory(context: ControllerContext) -> SixChannelAdapter:
        if name in ("aipi_smc", "aipi_smc_paper"):
            from offboard.control.aipi_smc import AipiSmc, AipiSmcGains

            if name == "aipi_smc_paper":
                chosen = gains or AipiSmcGains.paper_printed(seed=0)
            else:
                chosen = _gains(AipiSmcGains, name, context, directory, gains) or AipiSmcGains()
            controller: Controller = AipiSmc(chosen, channels=Channels.ALL)
            return SixChannelAdapter(
                name, controller, context.limits, estimate_extractor=aipi_estimates,
                diagnostic_keys=AIPI_DIAGNOSTIC_KEYS, report_applied_force=True,
            )  # fmt: skip
        if name == "px4_cascade":
            from vehicle_mock.autopilot.cascade import CascadeGains, Px4CascadeController

            chosen = _gains(CascadeGains, name, context, directory, gains) or CascadeGains()
            controller = Px4CascadeController(
                chosen, channels=Channels.ALL, torque_scale_nm=context.max_torque_nm,
                limits=context.limits,
            )  # fmt: skip
            return SixChannelAdapter(
                name, controller, context.limits,
                diagnostic_keys=("velocity_integral", "rate_integral"),
            )  # fmt: skip
        if name == "pid":
            from offboard.control.pid import PidController, PidGains

            chosen = _gains(PidGains, name, context, directory, gains) or PidGains()
            controller = PidController(chosen, channels=Channels.ALL)
            return SixChannelAdapter(name, controller, context.limits)
        if name == "pid_dob":
            from offboard.control.pid_dob import PidDobController, PidDobGains

            chosen = _gains(PidDobGains, name, context, directory, gains) or PidDobGains()
            controller = PidDobController(chosen, channels=Channels.ALL)
            return SixChannelAdapter(
                name, controller, context.limits, diagnostic_keys=("disturbance_estimate",),
                report_applied_force=True,
            )  # fmt: skip
        if name == "reference":
            from vehicle_mock.study.reference_controller import ReferenceController, ReferenceGains

            chosen = _gains(ReferenceGains, name, context, directory, gains) or ReferenceGains()
            controller = ReferenceController(
                chosen, channels=Channels.ALL, limits=context.limits,
                torque_limit_nm=context.max_torque_nm,
            )  # fmt: skip
            return SixChannelAdapter(
                name,
                controller,
                context.limits,
                truth_feed=feed_true_disturbance,
                uses_truth=True,
            )
        raise AssertionError(name)

    return factory


def feed_true_disturbance(controller: Controller, inp: StudyTick) -> None:
    """Hand the reference controller the plant's truth (its whole point), as it stands
    when the control is computed.

    * Every exogenous load once: drag in the relative air (still-air drag included:
      the controller models none), jet reaction and the paper's mass-rate terms
      (``other``; the controller's known drift has no mass-rate term), the torque of
      the liquid's offset, scripted external loads (the paper's scripted slosh).
    * The scripted loads are those held over the *coming* period (``truth_extras``),
      not the previous period's that the plant's truth reports.
    * Not the physical slosh reaction (``slosh_*``, relative to a frozen liquid). It is
      not exogenous: it is the reaction of a mode coupled to the vehicle's own
      acceleration and attitude (``m1 P a`` and ``-m1 P g`` terms that nearly cancel
      each other while the liquid moves with the tank). A force can reach the vehicle
      only through the attitude loop, so cancelling it — even at the commanded
      acceleration, through ``force_per_accel_world_kg`` — feeds the attitude back
      and excites the mode: measured on ``spray``, 2-20x the IAE of leaving the mode to
      feedback like every other controller (docs/study.md). Zero on ``paper``.
    * True total mass, inertia about the body origin, mass rate.
    """
    from offboard.frames import quat_to_rotation_matrix
    from vehicle_mock.study.reference_controller import ReferenceController, TrueDisturbance

    assert isinstance(controller, ReferenceController)

    truth, state = inp.truth, inp.plant_state
    assert truth is not None  # a controller that uses the truth gets it every period
    extras = inp.truth_extras or {}
    external_force = np.asarray(truth.external_force_world_n, dtype=float)
    external_torque = np.asarray(truth.external_torque_body_nm, dtype=float)
    if "loads" in extras:
        loads = extras["loads"]
        if loads is None:
            external_force, external_torque = np.zeros(3), np.zeros(3)
        else:
            rotation = quat_to_rotation_matrix(state.q_body_to_enu)
            external_force = loads.force_world_n + rotation @ loads.force_body_n
            external_torque = np.asarray(loads.torque_body_nm, dtype=float)
    force = truth.wind_force_world_n + external_force + truth.other_force_world_n
    torque = external_torque + truth.other_torque_body_nm
    controller.set_true_disturbance(
        TrueDisturbance(
            force_world_n=force,
            torque_body_nm=torque,
            mass_kg=float(state.total_mass_kg),
            inertia_diag_kgm2=np.diag(state.inertia_body_kgm2).copy(),
            mass_rate_kgps=float(state.liquid_mass_rate_kgps),
        )
    )
