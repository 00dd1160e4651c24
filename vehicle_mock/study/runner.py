"""The closed loop: a controller against :class:`QuadrotorPlant`, in-process, in
simulated time (deterministic, faster than real time).

Per control period (``scenario.control_hz``, physics at ``scenario.physics_hz``):

1. sample the reference; command the pump (``pump_on`` -> ``scenario.pump_flow_lpm``);
   apply the scripted liquid mass if the scenario has one;
2. advance the tank-level sensor and offboard's TankMassEstimator -> the mass and
   mass rate the controller uses (the reference controller gets the plant's truth),
   and the inertia at that estimated fill from the vehicle model (InertiaModel);
3. build ``xi`` from the plant state (Euler ZYX angles, Euler-angle rates; yaw
   unwrapped next to the reference yaw so a +-pi crossing is not a 2 pi error);
4. the controller adapter -> thrust and body torques -> ``plant.allocate`` -> rotor
   speeds, held over the period with the scenario's scripted loads;
5. record the row (state, reference, commands, mass, truth, estimates).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.control import (
    TiltThrustLimits,
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    state_vector,
)
from offboard.frames import euler_from_quat, quat_from_euler
from vehicle_mock.study.controllers import StudyController, StudyTick, wrap_near
from vehicle_mock.study.metrics import summarise
from vehicle_mock.study.scenario import Scenario
from vehicle_mock.study.sensing import MassSensing, truth_estimate
from vehicle_mock.study.trace import Trace, TraceRecorder
from vehicle_mock.study.vehicle import (
    InertiaModel,
    max_torque_nm,
    tank_estimator_config,
    tilt_thrust_limits,
)

if TYPE_CHECKING:
    from vehicle_mock.plant import DisturbanceTruth, PlantState, QuadrotorPlant, VehicleParams


@dataclass(frozen=True)
class ControllerContext:
    """What a controller factory may know: the vehicle *model*, never its live truth."""

    scenario: Scenario
    vehicle: VehicleParams
    control_dt_s: float
    limits: TiltThrustLimits
    inertia_diag_kgm2: np.ndarray  # model inertia at the initial fill
    max_torque_nm: np.ndarray
    initial_total_mass_kg: float


ControllerFactory = Callable[[ControllerContext], StudyController]


@dataclass
class StudyResult:
    scenario: str
    controller: str
    trace: Trace
    metrics: dict[str, Any]
    wall_time_s: float
    sim_time_s: float
    diverged: str | None = None

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / max(self.wall_time_s, 1e-9)


def _truth_signals(truth: DisturbanceTruth) -> dict[str, np.ndarray]:
    force = (
        np.asarray(truth.slosh_force_world_n)
        + np.asarray(truth.wind_force_world_n)
        + np.asarray(truth.external_force_world_n)
        + np.asarray(truth.other_force_world_n)
    )
    torque = (
        np.asarray(truth.slosh_torque_body_nm)
        + np.asarray(truth.external_torque_body_nm)
        + np.asarray(truth.other_torque_body_nm)
    )
    return {
        "slosh_force_world_n": np.asarray(truth.slosh_force_world_n),
        "slosh_torque_body_nm": np.asarray(truth.slosh_torque_body_nm),
        "wind_force_world_n": np.asarray(truth.wind_force_world_n),
        "disturbance_force_world_n": force,
        "disturbance_torque_body_nm": torque,
    }


def make_plant(scenario: Scenario) -> QuadrotorPlant:
    from vehicle_mock.plant import PlantResetArguments, QuadrotorPlant

    plant = QuadrotorPlant(scenario.vehicle, physics_hz=scenario.physics_hz, seed=scenario.seed)
    init = scenario.initial_state
    roll, pitch, yaw = init.euler_rad
    kwargs = PlantResetArguments(
        position_enu_m=np.array(init.position_enu_m, dtype=float),
        velocity_enu_mps=np.array(init.velocity_enu_mps, dtype=float),
        q_body_to_enu=quat_from_euler(roll, pitch, yaw),
        omega_body_flu_radps=euler_rates_to_body_rates(
            roll, pitch, np.array(init.euler_rate_radps)
        ),
        liquid_mass_kg=init.liquid_mass_kg,
    )
    plant.reset(**kwargs)
    if init.rotors_at_hover:  # in flight: the rotors already turn at hover speed
        kwargs["rotor_speed_radps"] = np.full(4, plant.hover_rotor_speed_radps())
        plant.reset(**kwargs)
    return plant


def controller_context(scenario: Scenario, plant: QuadrotorPlant) -> ControllerContext:
    state = plant.state
    return ControllerContext(
        scenario=scenario,
        vehicle=scenario.vehicle,
        control_dt_s=scenario.control_dt_s,
        limits=tilt_thrust_limits(scenario.vehicle, scenario.tilt_max_rad),
        inertia_diag_kgm2=np.diag(state.inertia_body_kgm2).copy(),
        max_torque_nm=max_torque_nm(scenario.vehicle),
        initial_total_mass_kg=float(state.total_mass_kg),
    )


def measured_xi(state: PlantState, yaw_center_rad: float) -> np.ndarray:
    """The plant state as the controllers see it (yaw unwrapped next to the reference)."""
    roll, pitch, yaw = euler_from_quat(state.q_body_to_enu)
    yaw = wrap_near(yaw, yaw_center_rad)
    rates = body_rates_to_euler_rates(roll, pitch, state.omega_body_flu_radps)
    angles = np.array([roll, pitch, yaw])
    return state_vector(state.position_enu_m, state.velocity_enu_mps, angles, rates)


def run_study(
    scenario: Scenario,
    controller_factory: ControllerFactory,
    *,
    duration_s: float | None = None,
    progress: Any = None,
    uses_truth: bool | None = None,
    truth_every: int = 5,
) -> StudyResult:
    """Run one controller on one scenario; returns the trace and its metrics.

    ``progress`` is an optional ``rich.progress.Progress`` (a task is added to it).
    ``uses_truth`` gives the controller the plant's true mass (for the reference
    controller); by default it is read from the adapter's ``uses_truth`` attribute.
    The plant's disturbance truth is recorded every ``truth_every`` control periods
    (it is costly to evaluate; rows in between are NaN), every period for a controller
    that reads it. A controller that raises or drives the state non-finite ends the run early; the
    result says so in ``diverged`` and the metrics cover the flown part.
    """
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    plant = make_plant(scenario)
    context = controller_context(scenario, plant)
    controller = controller_factory(context)
    controller.reset()
    if uses_truth is None:
        uses_truth = bool(getattr(controller, "uses_truth", False))
    params = scenario.vehicle
    density_kg_per_l = params.tank.liquid_density_kgpm3 / 1000.0
    initial = plant.state
    estimator_cfg = scenario.tank_estimator or tank_estimator_config(
        params, scenario.level_sensor, initial_liquid_kg=float(initial.liquid_mass_kg)
    )
    inertia_model = InertiaModel(params)
    sensing = MassSensing.build(scenario.level_sensor, estimator_cfg, seed=scenario.seed + 7)
    dt = scenario.control_dt_s
    n_steps = round(duration / dt)
    recorder = TraceRecorder(n_steps + 1)
    task = None
    if progress is not None:
        task = progress.add_task(f"{scenario.name}/{controller.name}", total=n_steps)
    report_every = max(1, n_steps // 200)
    scripted_mass = None
    yaw_ref_unwrapped = None
    diverged = None
    wall_start = time.perf_counter()
    for k in range(n_steps):
        t = k * dt
        state = plant.state
        ref = scenario.reference.sample(t)
        yaw_ref_unwrapped = (
            ref.yaw_rad if yaw_ref_unwrapped is None else wrap_near(ref.yaw_rad, yaw_ref_unwrapped)
        )
        pump_cmd = scenario.pump_flow_lpm if ref.pump_on else 0.0
        plant.set_pump_flow_cmd_lpm(pump_cmd)
        if scenario.liquid_mass_schedule is not None:
            wanted = float(scenario.liquid_mass_schedule(t))
            if scripted_mass is None or wanted != scripted_mass:
                if scripted_mass is not None:
                    plant.set_liquid_mass_kg(wanted)
                    state = plant.state
                scripted_mass = wanted
        read_truth = uses_truth or k % truth_every == 0
        truth = plant.truth if read_truth else None
        mass_est = sensing.step(t, dt, pump_cmd, float(state.liquid_volume_l))
        mass = (
            truth_estimate(
                float(state.liquid_mass_kg), float(state.liquid_mass_rate_kgps),
                float(state.total_mass_kg), density_kg_per_l,
            )
            if uses_truth
            else mass_est
        )  # fmt: skip
        xi = measured_xi(state, yaw_ref_unwrapped)
        if not np.all(np.isfinite(xi)):
            diverged = f"non-finite state at t = {t:.3f} s"
            break
        # the scripted loads held over this period (evaluated before the control so a
        # controller that reads the truth cancels these, not the previous period's)
        loads = scenario.loads(t, state) if scenario.loads is not None else None
        extras = None
        if uses_truth:
            extras = {"loads": loads}
        inp = StudyTick(
            t_s=t, dt_s=dt, xi=xi, reference=ref, yaw_ref_rad=yaw_ref_unwrapped, mass=mass,
            inertia_diag_kgm2=inertia_model.diag(mass.liquid_mass_kg), plant_state=state,
            truth=truth, truth_extras=extras,
        )  # fmt: skip
        try:
            out = controller.step(inp)
        except (ArithmeticError, ValueError) as exc:
            diverged = f"{type(exc).__name__} at t = {t:.3f} s: {exc}"
            break
        rotor_cmd = plant.allocate(out.thrust_n, out.torque_body_nm)
        if hasattr(controller, "notify_allocation"):
            achieved = plant.mixer.wrench(rotor_cmd)
            controller.notify_allocation(achieved[0], achieved[1:4])
        recorder.record(
            t_s=t, xi=xi, xi_ref=out.xi_ref, accel_ref_enu_mps2=ref.acceleration_enu_mps2,
            force_cmd_world_n=out.force_world_n, thrust_cmd_n=out.thrust_n,
            torque_cmd_body_nm=out.torque_body_nm, rotor_speed_cmd_radps=rotor_cmd,
            saturated=float(out.saturated), total_mass_true_kg=state.total_mass_kg,
            total_mass_est_kg=mass.total_mass_kg, liquid_mass_true_kg=state.liquid_mass_kg,
            liquid_mass_est_kg=mass.liquid_mass_kg, mass_rate_true_kgps=state.liquid_mass_rate_kgps,
            mass_rate_est_kgps=mass.liquid_mass_rate_kgps, pump_on=float(ref.pump_on),
            pump_flow_lpm=state.pump_flow_lpm,
        )  # fmt: skip
        if truth is not None:
            truth_signals = _truth_signals(truth)
            if scenario.extra_truth is not None:
                truth_signals.update(scenario.extra_truth(t, state))
            recorder.record("truth", **truth_signals)
        if out.estimates:
            recorder.record("estimates", **out.estimates)
        if out.diagnostics:
            recorder.record("diagnostics", **out.diagnostics)
        recorder.next_row()
        plant.step(dt, rotor_cmd, loads)
        if task is not None and (k % report_every == 0 or k == n_steps - 1):
            progress.update(task, completed=k + 1)
    wall = time.perf_counter() - wall_start
    if task is not None:
        progress.update(task, completed=n_steps)
    trace = recorder.finish()
    if trace.t_s.size < 2:
        raise RuntimeError(f"{scenario.name}/{controller.name}: run ended at once ({diverged})")
    metrics = summarise(trace, list(scenario.mass_event_times_s), scenario.event_window_s)
    metrics["diverged"] = diverged
    return StudyResult(
        scenario=scenario.name,
        controller=controller.name,
        trace=trace,
        metrics=metrics,
        wall_time_s=wall,
        sim_time_s=float(trace.t_s[-1] + dt),
        diverged=diverged,
    )
