"""Build the translational controller, and the control step around it, that a
profile asks for: one builder for the field process and the study's setpoint loop."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from offboard.app.mission_factory import build_plan
from offboard.app.plan import FlightPlan
from offboard.app.step import ControlStep, LagCompensation, LinkDelay, StepLimits
from offboard.app.supervisor import FlightSupervisor
from offboard.app.tick import FlightTick
from offboard.configuration import ConfigError, ModelT, load_config
from offboard.control import Channels, Controller
from offboard.estimation import HoverThrustEstimator, TankMassEstimator
from offboard.profile import Profile
from offboard.state import VehicleState
from offboard.wire import StackTraits


def build_flight_tick(
    profile: Profile,
    controller: Controller | None,
    traits: StackTraits,
    *,
    tank_estimator: TankMassEstimator | None = None,
    supervisor: FlightSupervisor | None = None,
    vehicle_clock: bool = False,
    vehicle_clock_wall_timeout_s: float = 1.0,
    plan_for: Callable[[VehicleState, float], FlightPlan] | None = None,
    pump_flow_lpm: Callable[[bool, float], float] | None = None,
    position_targets: bool = False,
) -> FlightTick:
    """The flight's tick from a profile, as the field flies it. The study hands in its
    own tank estimator (the scenario's fill), plan (the scenario's reference) and pump;
    everything else comes from the profile in both."""
    if tank_estimator is None:
        tank_estimator = TankMassEstimator(
            profile.tank.estimator_config(profile.vehicle.dry_mass_kg)
        )
    if supervisor is None:
        supervisor = FlightSupervisor(
            profile,
            vehicle_clock=vehicle_clock,
            vehicle_clock_wall_timeout_s=vehicle_clock_wall_timeout_s,
        )

    def plan_from_profile(state: VehicleState, ground_z_m: float) -> FlightPlan:
        return build_plan(profile, state, ground_z_m)[0]

    return FlightTick(
        profile,
        build_control_step(profile, controller, traits),
        tank_estimator,
        traits,
        supervisor,
        plan_for or plan_from_profile,
        pump_flow_lpm,
        position_targets=position_targets,
    )


def build_control_step(
    profile: Profile, controller: Controller | None, traits: StackTraits | None = None
) -> ControlStep:
    """The tick's control path: ``controller`` (None: the autopilot's own position
    loop flies), the thrust map learned from the profile's sizing, the profile's limits
    and its slosh stage (``control.shaper``), for the stack's ``traits`` (None: a stack
    whose attitude loop takes body-rate feed-forward)."""
    limits = profile.limits
    shaper = None
    if profile.control.shaper != "off":
        from offboard.control.shaping import SloshShaper

        shaping = profile.control.shaping
        shaper = SloshShaper(
            profile.control.shaper, profile.tank.geometry, profile.tank.capacity_l,
            notch_width=shaping.notch_width, notch_depth=shaping.notch_depth,
            slosh_damping_ratio=shaping.slosh_damping_ratio,
            min_fill_fraction=shaping.min_fill_fraction,
        )  # fmt: skip
    return ControlStep(
        controller,
        HoverThrustEstimator(profile.vehicle.thrust_config()),
        StepLimits(
            max_tilt_rad=limits.max_tilt_rad,
            min_thrust_norm=limits.min_thrust_norm,
            max_thrust_norm=limits.max_thrust_norm,
            max_attitude_rate_radps=math.radians(limits.max_attitude_rate_dps),
        ),
        learn_thrust=profile.vehicle.learn_thrust,
        shaper=shaper,
        lag=lag_compensation(profile),
        link=link_delay(profile),
        rates_reach_attitude_loop=True if traits is None else traits.rates_reach_attitude_loop,
    )


def link_delay(profile: Profile) -> LinkDelay:
    """The profile's link-delay handling (default: none, the tick as without it)."""
    from offboard.estimation.delay import PredictorConfig

    control = profile.control
    measured = control.link_delay_s == "measured"
    return LinkDelay(
        delay_s=0.0 if measured else float(control.link_delay_s),
        measured=measured,
        mode=control.link_delay_mode,
        predictor=PredictorConfig(residual_filter_s=control.link_delay_residual_filter_s),
    )


def lag_compensation(profile: Profile) -> LagCompensation:
    """The profile's attitude-lag compensation and rate feed-forward (default: off)."""
    control = profile.control
    return LagCompensation(
        mode=control.attitude_lag,
        time_constant_s=control.attitude_time_constant_s,
        delay_s=control.attitude_delay_s,
        lead_source=control.attitude_lead_source,
        max_lead_rad=math.radians(control.attitude_lead_max_deg),
        rate_feedforward=control.rate_feedforward,
        derivative_filter_s=control.attitude_lead_filter_s,
    )


def controller_for(profile: Profile, kind: str) -> Controller | None:
    """The profile's gains for ``kind``; None for ``autopilot_cascade``."""
    if kind == "autopilot_cascade":
        return None
    return make_controller(kind, getattr(profile.control.gains, kind))


def make_controller(kind: str, gains_file: Path | None = None) -> Controller:
    """``aipi_smc``, ``pid`` or ``pid_dob`` on the translational channels (world force out)."""
    if kind == "aipi_smc":
        from offboard.control import AipiSmc, AipiSmcGains

        gains = AipiSmcGains() if gains_file is None else _load_gains(AipiSmcGains, gains_file)
        return AipiSmc(gains, channels=Channels.TRANSLATIONAL)
    if kind == "pid":
        from offboard.control import PidController, PidGains

        pid_gains = PidGains() if gains_file is None else _load_gains(PidGains, gains_file)
        return PidController(pid_gains, channels=Channels.TRANSLATIONAL)
    if kind == "pid_dob":
        from offboard.control import PidDobController, PidDobGains

        dob_gains = PidDobGains() if gains_file is None else _load_gains(PidDobGains, gains_file)
        return PidDobController(dob_gains, channels=Channels.TRANSLATIONAL)
    raise ConfigError(f"control.controller: unknown controller {kind!r}")


def _load_gains(model: type[ModelT], path: Path) -> ModelT:
    # a gains file may hold the table at the top level or under [gains]
    from offboard.configuration import read_toml

    data = read_toml(path)
    if "gains" in data and isinstance(data["gains"], dict):
        return load_config(model, path, section="gains")
    return load_config(model, path)
