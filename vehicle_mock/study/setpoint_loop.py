"""The field's tick in the study: one explicit simulate loop, in lockstep simulated time.

    plant (vehicle_mock.plant)
      -> state -> the field's FlightTick (offboard.app.tick, the same class and profile
         the offboard process flies: supervisor, tank estimate, pump policy, the
         control step, the stack's wire rules and the final guard) -> the
         SET_ATTITUDE_TARGET content it would send
      -> the mock's autopilot personality takes those fields as it takes the
         message (its thrust semantics), and its PX4-style attitude P and rate PID
         (vehicle_mock.autopilot.cascade) turn it into body torques
      -> mixer -> rotor speeds -> plant

A run starts engaged and in the air at the scenario's first reference point
(``FlightTick.start_airborne``), ends at the scenario's duration or where the field
would hand the vehicle back (a failsafe, the guard, a control fault: ``diverged``
says why), and the pump follows the tick's pump policy (off at empty).

``autopilot_cascade`` is the baseline a user has without the offboard controller:
the reference goes to the same autopilot as a position setpoint
(SET_POSITION_TARGET_LOCAL_NED) and its position cascade forms the attitude and
thrust. The tick builds the state vector (``offboard.control.state_vector``);
this loop never does.

Timing: the autopilot's loops at ``rate_loop_hz`` (the mock's 500 Hz), the plant
integrated between them at the scenario's ``physics_hz``, ControlStep at the
profile's ``control.rate_hz`` (100 Hz) with the setpoint held in between. The field
reads the state from telemetry; here the tick reads the plant's state at its tick,
without the mock's estimator noise (the link's delay is a perturbation below), and
the tank level from the study's level-sensor model, fused by the tick's own
TankMassEstimator as in the field.

This is the path the field flies. The torque-level loop (:mod:`.runner`), where a
6-channel controller stands in for the autopilot's attitude loop, is the paper's
experiment (its Fig. 2) and stays for it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.controllers import build_flight_tick, controller_for
from offboard.app.plan import FlightPlan
from offboard.app.step import Command, ControlStep
from offboard.app.supervisor import Do, Snapshot
from offboard.app.tick import TickInput
from offboard.control import Controller
from offboard.estimation import MassEstimate, TankMassEstimator
from offboard.frames import euler_from_quat
from offboard.missions import ReferenceSample
from offboard.missions.spray_quality import spray_quality, tilt_from_quaternions
from offboard.profile import Profile, load_profile
from offboard.state import VehicleState
from offboard.wire import AttitudeTarget, stack_traits
from vehicle_mock.autopilot import AutopilotKind
from vehicle_mock.autopilot.types import Estimate, SetpointKind
from vehicle_mock.services.setpoints import attitude_target_fields
from vehicle_mock.study.runner import make_plant
from vehicle_mock.study.scenario import Scenario
from vehicle_mock.study.sensing import BiasedMassEstimator, LevelSensor
from vehicle_mock.study.vehicle import tank_estimator_config

REPO = Path(__file__).resolve().parents[2]
DEFAULT_PROFILE = REPO / "configs" / "sim-px4.toml"
SETPOINT_CONTROLLERS = ("aipi_smc", "pid", "pid_dob", "autopilot_cascade")
# the plant's ground: the take-off ground heights are measured from
GROUND_Z_M = 0.0


@dataclass(frozen=True)
class SetpointTick:
    """What the tick's control step was handed at one tick and what it answered (None
    for the autopilot's own cascade)."""

    t_s: float
    dt_s: float
    state: VehicleState
    reference: ReferenceSample
    mass: MassEstimate
    command: Command | None
    control_step: ControlStep


@dataclass
class SetpointTrace:
    """One row per offboard tick (world ENU, body FLU)."""

    t_s: np.ndarray
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    q_body_to_enu: np.ndarray
    position_ref_enu_m: np.ndarray
    velocity_ref_enu_mps: np.ndarray
    q_sp_body_to_enu: np.ndarray  # the attitude setpoint the autopilot flew
    thrust_sp_n: np.ndarray  # the collective thrust the autopilot allocated
    saturated: np.ndarray
    pump_on: np.ndarray
    total_mass_true_kg: np.ndarray
    total_mass_est_kg: np.ndarray


@dataclass
class SetpointResult:
    scenario: str
    controller: str
    trace: SetpointTrace
    control_step: ControlStep
    autopilot: Any
    metrics: dict[str, Any] = field(default_factory=dict)
    diverged: str | None = None
    wall_time_s: float = 0.0

    @property
    def sim_time_s(self) -> float:
        return float(self.trace.t_s[-1]) if self.trace.t_s.size else 0.0


def build_autopilot(
    plant: Any, personality: AutopilotKind, seed: int, mock_profile: Any = None
) -> Any:
    """The mock's personality on this plant (parameters at their defaults; the
    personality settings of ``mock_profile``, a MockProfile, default: MockProfile())."""
    from vehicle_mock.autopilot import build_autopilot as build
    from vehicle_mock.profile import MockProfile

    profile = MockProfile() if mock_profile is None else mock_profile
    return build(personality, plant, profile, rng=np.random.default_rng(seed))


def _vehicle_state(plant_state: Any, t_s: float) -> VehicleState:
    return VehicleState(
        t_s, t_s, plant_state.position_enu_m.copy(), plant_state.velocity_enu_mps.copy(),
        plant_state.q_body_to_enu.copy(), plant_state.omega_body_flu_radps.copy(), t_s,
    )  # fmt: skip


def _tilt(q_body_to_enu: np.ndarray) -> float:
    _w, x, y, _z = q_body_to_enu
    return math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x * x + y * y))))


# the plant's kinematics vector (QuadrotorPlant.kinematics): position, velocity,
# attitude quaternion, body rates
_POS, _VEL, _Q, _OMEGA = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)


def _estimate_from(kinematics: np.ndarray, t_s: float) -> Estimate:
    """The autopilot's estimate: the truth, from the kinematics (no estimator noise)."""
    q = kinematics[_Q]
    roll, pitch, yaw = euler_from_quat(q.tolist())  # the same floats, without numpy scalars
    # Estimate(...) field by field, without the frozen dataclass's per-field
    # object.__setattr__: once per rate tick, this is most of what building it costs
    estimate = _new_estimate(Estimate)
    estimate.__dict__.update(
        t_s=t_s,
        position_enu_m=kinematics[_POS],
        velocity_enu_mps=kinematics[_VEL],
        acceleration_enu_mps2=np.zeros(3),
        q_body_to_enu=q,
        omega_body_flu_radps=kinematics[_OMEGA],
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
    )
    return estimate


_new_estimate = object.__new__


def _observed_state(t_then_s: float, kinematics: np.ndarray, received_s: float) -> VehicleState:
    """The vehicle state observed at ``t_then_s`` (kinematics then), received now."""
    return VehicleState(
        t_then_s, received_s, kinematics[_POS].copy(), kinematics[_VEL].copy(),
        kinematics[_Q].copy(), kinematics[_OMEGA].copy(), t_then_s,
    )  # fmt: skip


class _TraceRows:
    """The trace's rows in arrays preallocated for the whole run (one per offboard tick)."""

    def __init__(self, n: int) -> None:
        self.n = 0
        self.t_s = np.empty(n)
        self.position_enu_m = np.empty((n, 3))
        self.velocity_enu_mps = np.empty((n, 3))
        self.q_body_to_enu = np.empty((n, 4))
        self.position_ref_enu_m = np.empty((n, 3))
        self.velocity_ref_enu_mps = np.empty((n, 3))
        self.q_sp_body_to_enu = np.empty((n, 4))
        self.thrust_sp_n = np.empty(n)
        self.saturated = np.empty(n, dtype=bool)
        self.pump_on = np.empty(n, dtype=bool)
        self.total_mass_true_kg = np.empty(n)
        self.total_mass_est_kg = np.empty(n)

    def add(
        self,
        t_s: float,
        state: Any,
        ref: ReferenceSample,
        q_sp: np.ndarray,
        thrust_n: float,
        saturated: bool,
        pump_on: bool,
        total_mass_est_kg: float,
    ) -> None:
        i = self.n
        self.t_s[i] = t_s
        self.position_enu_m[i] = state.position_enu_m
        self.velocity_enu_mps[i] = state.velocity_enu_mps
        self.q_body_to_enu[i] = state.q_body_to_enu
        self.position_ref_enu_m[i] = ref.position_enu_m
        self.velocity_ref_enu_mps[i] = ref.velocity_enu_mps
        self.q_sp_body_to_enu[i] = q_sp
        self.thrust_sp_n[i] = thrust_n
        self.saturated[i] = saturated
        self.pump_on[i] = pump_on
        self.total_mass_true_kg[i] = state.total_mass_kg
        self.total_mass_est_kg[i] = total_mass_est_kg
        self.n = i + 1

    def trace(self) -> SetpointTrace:
        n = self.n
        return SetpointTrace(
            **{name: getattr(self, name)[:n].copy() for name in SetpointTrace.__dataclass_fields__}
        )


def simulate_setpoint(
    scenario: Scenario,
    controller: str = "aipi_smc",
    *,
    profile: Profile | Path | None = None,
    duration_s: float | None = None,
    personality: AutopilotKind = "px4",
    rate_loop_hz: int = 500,
    on_tick: Callable[[SetpointTick], None] | None = None,
    law: Controller | None = None,
    configure_autopilot: Callable[[Any], None] | None = None,
    observation_delay_s: float = 0.0,
    command_delay_s: float = 0.0,
    mass_estimate_scale: float = 1.0,
    liquid_dumps: Sequence[tuple[float, float]] = (),
    mock_profile: Any = None,
    compiled_rate_loop: bool = True,
) -> SetpointResult:
    """Fly ``scenario`` through the field's FlightTick and the mock's inner loops.

    ``profile`` (default ``configs/sim-px4.toml``) gives the controller's gains, the
    limits, the thrust model, the failsafes and the control rate, as in the field.
    ``on_tick`` sees every tick. ``law`` replaces the control law the profile would
    fly (gains under study; ``controller`` is then its label); ``controller =
    "autopilot_cascade"`` flies the autopilot's own position loop. ``configure_autopilot``
    sees the autopilot before the first tick (its gains, its parameters). A hand-back
    by the tick or a non-finite state ends the run early; ``diverged`` says why.

    Perturbations (the robustness campaign; the defaults fly the loop unperturbed):
    ``observation_delay_s`` hands the tick the plant state from that long ago and
    ``command_delay_s`` holds each attitude setpoint that long before the autopilot
    takes it (the telemetry and command legs of the link; both rounded to rate-loop
    ticks; the autopilot's own cascade closes on board and sees neither).
    ``mass_estimate_scale`` scales the total mass the controller is told (a biased
    mass estimate; the plant is untouched). ``liquid_dumps`` are ``(t_s, fraction)``:
    at ``t_s`` that fraction of the liquid then in the tank leaves at once (a scripted
    dump: a mass step the level sensor sees). ``mock_profile`` (a MockProfile) gives the
    personality its settings (default: MockProfile()).

    ``compiled_rate_loop = False`` flies every rate tick through the Python calls (the
    slow path the compiled rate ticks are checked against); the rows are the same.
    """
    if law is None and controller not in SETPOINT_CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from {SETPOINT_CONTROLLERS}")
    if not isinstance(profile, Profile):
        profile = load_profile(profile or DEFAULT_PROFILE)
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    control_hz = profile.control.rate_hz
    per_control = round(rate_loop_hz / control_hz)
    if per_control < 1 or abs(per_control * control_hz - rate_loop_hz) > 1e-9:
        raise ValueError(f"rate_loop_hz {rate_loop_hz} is no multiple of {control_hz} Hz")
    if scenario.physics_hz % rate_loop_hz:
        raise ValueError(f"physics_hz {scenario.physics_hz} is no multiple of {rate_loop_hz}")
    dt_rate = 1.0 / rate_loop_hz
    dt_control = per_control * dt_rate
    obs_ticks = _delay_ticks("observation_delay_s", observation_delay_s, dt_rate)
    cmd_ticks = _delay_ticks("command_delay_s", command_delay_s, dt_rate)
    if not (math.isfinite(mass_estimate_scale) and mass_estimate_scale > 0.0):
        raise ValueError(f"mass_estimate_scale must be positive, got {mass_estimate_scale!r}")
    dumps = sorted((float(t), float(f)) for t, f in liquid_dumps)
    if any(not 0.0 <= f <= 1.0 for _, f in dumps):
        raise ValueError(f"liquid_dumps fractions must be within [0, 1], got {dumps!r}")
    # the observations of the last obs_ticks + 1 rate ticks; (due rate tick, target)
    observed_history: deque[tuple[float, np.ndarray]] = deque(maxlen=obs_ticks + 1)
    pending: deque[tuple[int, AttitudeTarget]] = deque()

    plant = make_plant(scenario)
    autopilot = build_autopilot(plant, personality, scenario.seed, mock_profile)
    if configure_autopilot is not None:
        configure_autopilot(autopilot)
    own_position_loop = controller == "autopilot_cascade"
    if own_position_loop:
        law = None
    elif law is None:
        law = controller_for(profile, controller)
    initial = plant.state
    estimator_cfg = scenario.tank_estimator or tank_estimator_config(
        scenario.vehicle, scenario.level_sensor, initial_liquid_kg=float(initial.liquid_mass_kg)
    )
    estimator: TankMassEstimator = TankMassEstimator(estimator_cfg)
    if mass_estimate_scale != 1.0:
        estimator = BiasedMassEstimator(estimator_cfg, mass_estimate_scale)
    level_sensor = LevelSensor(scenario.level_sensor, seed=scenario.seed + 7)
    reference = scenario.reference

    def scenario_plan(state: VehicleState, ground_z_m: float) -> FlightPlan:
        return FlightPlan(
            reference,
            reference.sample(0.0).position_enu_m,
            relative_to_start=False,
            climb_speed_mps=profile.mission.climb_speed_mps,
            land_speed_mps=profile.mission.land_speed_mps,
            land=False,
            ground_z_m=ground_z_m,
        )

    tick = build_flight_tick(
        profile,
        law,
        stack_traits(personality),
        tank_estimator=estimator,
        vehicle_clock=True,
        plan_for=scenario_plan,
        pump_flow_lpm=lambda on, _speed: scenario.pump_flow_lpm if on else 0.0,
        position_targets=own_position_loop,
    )
    step = tick.step
    tick.start_airborne(0.0, _vehicle_state(initial, 0.0), GROUND_Z_M)
    engaged_mode = tick.traits.engaged_mode

    n_ticks = round(duration / dt_control)
    trace_rows = _TraceRows(n_ticks)
    diverged = None
    saturated = False
    ref: ReferenceSample = reference.sample(0.0)
    mass: MassEstimate = estimator.estimate
    loads_of = scenario.loads
    # a load source that declares ``reads_state = False`` (the campaign's force step)
    # is handed the state of the last offboard tick instead of a fresh one
    loads_read_state = loads_of is not None and getattr(loads_of, "reads_state", True)
    state = plant.state
    wall_start = time.perf_counter()
    total_ticks = n_ticks * per_control
    # every tick's snapshot is this one at its own time
    snapshot_fields = Snapshot(
        now=0.0, wall_s=0.0, armed=True, engaged=True, mode_name=engaged_mode
    ).__dict__
    # the stretches between events go to the compiled rate ticks (rate_kernels) where
    # that flies the same numbers: the PX4 personality's own compiled loops on an
    # attitude setpoint, loads that do not read the state
    compiled = (
        compiled_rate_loop
        and not own_position_loop
        and not loads_read_state
        and _compiled_loops(autopilot)
    )
    # the same for the autopilot's own position loop on a held position setpoint
    compiled_position = (
        compiled_rate_loop
        and own_position_loop
        and not loads_read_state
        and _compiled_loops(autopilot)
        and _compiled_position_loop(autopilot)
    )
    physics_per_rate = plant.steps_per(dt_rate)
    k = 0
    while k < total_ticks:
        t = k * dt_rate
        while dumps and dumps[0][0] <= t + 1e-9:
            _, fraction = dumps.pop(0)
            plant.set_liquid_mass_kg(float(plant.state.liquid_mass_kg) * (1.0 - fraction))
        # position, velocity, attitude, rates now (a copy: the plant integrates in place)
        kinematics = plant.kinematics()
        if obs_ticks:
            observed_history.append((t, kinematics))
        offboard_tick = k % per_control == 0
        if offboard_tick:  # the offboard tick
            state = plant.state
            position = state.position_enu_m
            if not all(math.isfinite(p) and abs(p) < 1e5 for p in position.tolist()):
                diverged = f"non-finite state at t = {t:.3f} s"
                break
            # the oldest kept observation: obs_ticks rate ticks ago (fewer at the start),
            # stamped with the vehicle's time then and received now
            observed = (
                _observed_state(*observed_history[0], t) if obs_ticks else _vehicle_state(state, t)
            )
            levels = level_sensor.read(t, float(state.liquid_volume_l))
            out = tick.update(
                TickInput(
                    _snapshot_at(snapshot_fields, t),
                    observed,
                    levels,
                    period_s=dt_control,
                )
            )
            if out.do is Do.HAND_BACK:
                diverged = f"hand-back at t = {t:.3f} s: {out.decision.reason}"
                break
            plant.set_pump_flow_cmd_lpm(scenario.pump_flow_lpm if tick.pump_on else 0.0)
            assert out.reference is not None and out.mass is not None
            ref, mass = out.reference, out.mass
            if out.position_target is not None:
                autopilot.set_position_target(
                    ref.position_enu_m, ref.velocity_enu_mps, ref.acceleration_enu_mps2,
                    ref.yaw_rad, ref.yaw_rate_radps,
                )  # fmt: skip
            if out.target is not None:
                pending.append((k + cmd_ticks, out.target))  # delivered below, after the delay
            if out.command is not None:
                saturated = out.command.saturated
            if on_tick is not None:
                on_tick(SetpointTick(t, tick.dt_s, observed, ref, mass, out.command, step))
        while pending and pending[0][0] <= k:  # the command leg of the link delivers
            delivered = pending.popleft()[1]
            q_enu, rates_flu, thrust = attitude_target_fields(
                delivered.type_mask,
                delivered.q_frd_to_ned,
                (0.0, 0.0, 0.0) if delivered.body_rate_frd_radps is None
                else delivered.body_rate_frd_radps,
                delivered.thrust,
            )  # fmt: skip
            autopilot.set_attitude_target(q_enu, rates_flu, thrust)
        # the autopilot's rate-loop tick, as the mock's personality flies its setpoint
        q_now = kinematics[_Q]
        omega_now = kinematics[_OMEGA]
        if compiled_position and _position_setpoint(autopilot):
            n = _stretch(k, per_control, total_ticks, pending, dumps, dt_rate)
            normals, offset, left = plant.gust_block(physics_per_rate)
            n = min(n, left // physics_per_rate)
            if n > 0:
                kinematics_seen, setpoints = _compiled_position_ticks(
                    n, k, dt_rate, plant, autopilot, normals, offset, physics_per_rate,
                    loads_of, state,
                )  # fmt: skip
                if offboard_tick:  # at the autopilot's tilt or thrust limit
                    q_sp, thrust_n = setpoints[0, :4], float(setpoints[0, 4])
                    limits = autopilot.limits
                    saturated = bool(
                        _tilt(q_sp) >= limits.tilt_max_rad - 1e-3
                        or thrust_n >= limits.thrust_max_n * (1 - 1e-6)
                        or thrust_n <= limits.thrust_min_n * (1 + 1e-6)
                    )
                    trace_rows.add(
                        t, state, ref, q_sp, thrust_n, saturated, tick.pump_on,
                        mass.total_mass_kg,
                    )  # fmt: skip
                if obs_ticks:
                    for j in range(1, n):
                        observed_history.append(((k + j) * dt_rate, kinematics_seen[j]))
                k += n
                continue
        estimate = _estimate_from(kinematics, t)
        q_sp, thrust_n, rate_sp, yaw_rate_ff = autopilot.response.setpoint(
            *autopilot.navigator.external(dt_rate, estimate)
        )
        if compiled and rate_sp is None and _attitude_setpoint(autopilot):
            n = _stretch(k, per_control, total_ticks, pending, dumps, dt_rate)
            normals, offset, left = plant.gust_block(physics_per_rate)
            n = min(n, left // physics_per_rate)
            if n > 0:
                thrust_n = min(max(float(thrust_n), 0.0), float(autopilot.thrust_max_n))
                if offboard_tick:
                    trace_rows.add(
                        t, state, ref, q_sp, thrust_n, saturated, tick.pump_on,
                        mass.total_mass_kg,
                    )  # fmt: skip
                kinematics_seen = _compiled_rate_ticks(
                    n, k, dt_rate, plant, autopilot, normals, offset, physics_per_rate,
                    q_sp, float(yaw_rate_ff), thrust_n, loads_of, state,
                )  # fmt: skip
                if obs_ticks:
                    for j in range(1, n):
                        observed_history.append(((k + j) * dt_rate, kinematics_seen[j]))
                k += n
                continue
        if rate_sp is None:
            rate_sp = autopilot.attitude_ctrl.update(q_now, q_sp, yaw_rate_ff)
        torque = autopilot.response.torque(autopilot.rate_ctrl.update(dt_rate, omega_now, rate_sp))
        thrust_n = min(max(float(thrust_n), 0.0), float(autopilot.thrust_max_n))
        if offboard_tick:
            if own_position_loop:  # at the autopilot's tilt or thrust limit
                limits = autopilot.limits
                saturated = bool(
                    _tilt(q_sp) >= limits.tilt_max_rad - 1e-3
                    or thrust_n >= limits.thrust_max_n * (1 - 1e-6)
                    or thrust_n <= limits.thrust_min_n * (1 + 1e-6)
                )
            trace_rows.add(
                t, state, ref, q_sp, thrust_n, saturated, tick.pump_on, mass.total_mass_kg
            )
        rotor_cmd = plant.allocate(thrust_n, torque)
        if loads_of is None:
            loads = None
        else:
            loads = loads_of(t, plant.state if loads_read_state else state)
        plant.step(dt_rate, rotor_cmd, loads)
        k += 1
    wall = time.perf_counter() - wall_start
    trace = trace_rows.trace()
    result = SetpointResult(
        scenario.name, controller, trace, step, autopilot, diverged=diverged, wall_time_s=wall
    )
    result.metrics = setpoint_metrics(trace, scenario)
    result.metrics["diverged"] = diverged
    return result


def _snapshot_at(fields: dict[str, Any], t_s: float) -> Snapshot:
    """``Snapshot(now=t_s, wall_s=t_s, ...)`` with the other fields as ``fields``, without
    the frozen dataclass's per-field ``object.__setattr__`` (28 of them, once per tick)."""
    snapshot: Snapshot = object.__new__(Snapshot)
    values = snapshot.__dict__
    values.update(fields)
    values["now"] = values["wall_s"] = t_s
    return snapshot


def _compiled_loops(autopilot: Any) -> bool:
    """The PX4 personality flying its own compiled attitude and rate loops (not, say,
    the plain-numpy originals a test swaps in), with no attitude response added: the
    calibrated response's delay line and torque scaling (autopilot/response.py) are
    flown by the Python ticks only."""
    from vehicle_mock.autopilot.cascade import AttitudeControl, RateControl
    from vehicle_mock.autopilot.px4 import Px4Autopilot

    return (
        isinstance(autopilot, Px4Autopilot)
        and autopilot.response.neutral
        and type(autopilot.attitude_ctrl) is AttitudeControl
        and type(autopilot.rate_ctrl) is RateControl
    )


def _compiled_position_loop(autopilot: Any) -> bool:
    from vehicle_mock.autopilot.cascade import PositionCascade

    return type(autopilot.position_ctrl) is PositionCascade


def _position_setpoint(autopilot: Any) -> bool:
    """PX4 flies a position setpoint with its yaw given: each rate tick its position
    loop turns the held setpoint and the state into attitude and thrust."""
    sp = autopilot.setpoint
    return (
        sp is not None
        and sp.kind is SetpointKind.POSITION
        and sp.position_enu_m is not None
        and sp.yaw_rad is not None
    )


def _loads_rows(n: int, k: int, dt_rate: float, loads_of: Any, state: Any) -> np.ndarray:
    """The external loads of rate ticks ``k .. k + n - 1`` (world force, body force, body
    torque), as the Python loop hands them to the plant."""
    loads = np.zeros((n, 9))
    if loads_of is not None:
        for j in range(n):
            load = loads_of((k + j) * dt_rate, state)
            if load is not None:
                loads[j, 0:3] = load.force_world_n
                loads[j, 3:6] = load.force_body_n
                loads[j, 6:9] = load.torque_body_nm
    return loads


def _raise_for(code: int, failed: int, k: int, dt_rate: float, plant: Any) -> None:
    """The error the Python loop would have raised where a compiled stretch stopped."""
    from vehicle_mock.study import rate_kernels

    if code == rate_kernels.BAD_PLANT:
        raise FloatingPointError(f"plant state became non-finite by t = {plant.t_s:.3f} s")
    what = {
        rate_kernels.BAD_ATTITUDE: "the attitude loop's input",
        rate_kernels.BAD_RATE: "the rate loop's input",
        rate_kernels.BAD_ALLOCATION: "the mixer's thrust or torque request",
        rate_kernels.BAD_POSITION_LOOP: "the position loop's input",
    }[code]
    raise ValueError(f"{what} is not finite at t = {(k + failed) * dt_rate:.3f} s")


def _end_stretch(
    status: np.ndarray, n: int, k: int, dt_rate: float, plant: Any, physics_per_rate: int
) -> None:
    """After a compiled stretch: the plant told how many of its ``n`` ticks were flown,
    and what the Python loop would have raised where the kernel stopped."""
    from vehicle_mock.study import rate_kernels

    code, failed = int(status[0]), int(status[1])
    done = n if code == rate_kernels.OK else failed + (code == rate_kernels.BAD_PLANT)
    plant.stepped(physics_per_rate * done)
    if code != rate_kernels.OK:
        _raise_for(code, failed, k, dt_rate, plant)


def _compiled_position_ticks(
    n: int,
    k: int,
    dt_rate: float,
    plant: Any,
    autopilot: Any,
    normals: np.ndarray,
    offset: int,
    physics_per_rate: int,
    loads_of: Any,
    state: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Rate ticks ``k .. k + n - 1`` of PX4's position loop in
    :func:`.rate_kernels.position_rate_ticks`; returns the kinematics at the start of
    each tick and the attitude and thrust setpoints each flew."""
    from offboard.frames import GRAVITY_MPS2
    from vehicle_mock.study import rate_kernels

    sp = autopilot.setpoint
    zero = np.zeros(3)
    kinematics = np.empty((n, rate_kernels.N_KINEMATICS))
    setpoints = np.empty((n, 5))
    status = np.zeros(2, dtype=np.int64)
    x, p, u, geom, diag, out, gust = plant.kernel_arrays()
    position_state, position_gains = autopilot.position_ctrl.kernel_arrays()
    rate_state, rate_gains = autopilot.rate_ctrl.kernel_arrays()
    inverse, thrust_column, w2_min, w2_max = plant.mixer.kernel_arrays()
    limits = autopilot.limits
    as_vector = np.ascontiguousarray
    rate_kernels.position_rate_ticks(
        n, x, p, u, geom, diag, out, gust, normals, offset, physics_per_rate, plant.dt_s,
        dt_rate, as_vector(sp.position_enu_m, dtype=np.float64),
        zero if sp.velocity_enu_mps is None else as_vector(sp.velocity_enu_mps, np.float64),
        zero if sp.accel_enu_mps2 is None else as_vector(sp.accel_enu_mps2, np.float64),
        float(sp.yaw_rad), float(sp.yaw_rate_radps or 0.0), float(autopilot.believed_mass_kg),
        float(GRAVITY_MPS2),
        np.array([limits.tilt_max_rad, limits.thrust_min_n, limits.thrust_max_n]),
        float(autopilot.thrust_max_n), position_state, position_gains,
        autopilot.attitude_ctrl.kernel_gains, rate_state, rate_gains, inverse, thrust_column,
        w2_min, w2_max, _loads_rows(n, k, dt_rate, loads_of, state), kinematics, setpoints,
        status,
    )  # fmt: skip
    _end_stretch(status, n, k, dt_rate, plant, physics_per_rate)
    return kinematics, setpoints


def _attitude_setpoint(autopilot: Any) -> bool:
    """PX4 flies an attitude setpoint: its outer loop hands on the setpoint's attitude,
    thrust and yaw-rate feed-forward whatever the state (held until the next one)."""
    sp = autopilot.setpoint
    return sp is not None and sp.kind is SetpointKind.ATTITUDE and sp.q_body_to_enu is not None


def _stretch(
    k: int,
    per_control: int,
    total_ticks: int,
    pending: deque[tuple[int, AttitudeTarget]],
    dumps: list[tuple[float, float]],
    dt_rate: float,
) -> int:
    """How many rate ticks from ``k`` on pass without an event: up to the next offboard
    tick, setpoint delivery or liquid dump (the ones at ``k`` already done)."""
    n = min((k // per_control + 1) * per_control, total_ticks) - k
    if pending:
        n = min(n, pending[0][0] - k)
    if dumps:
        for j in range(1, n):
            if dumps[0][0] <= (k + j) * dt_rate + 1e-9:
                return j
    return n


def _compiled_rate_ticks(
    n: int,
    k: int,
    dt_rate: float,
    plant: Any,
    autopilot: Any,
    normals: np.ndarray,
    offset: int,
    physics_per_rate: int,
    q_sp: np.ndarray,
    yaw_rate_ff: float,
    thrust_n: float,
    loads_of: Any,
    state: Any,
) -> np.ndarray:
    """Rate ticks ``k .. k + n - 1`` in :func:`.rate_kernels.rate_ticks`; returns the
    kinematics at the start of each. Raises what the Python loop would have raised."""
    from vehicle_mock.study import rate_kernels

    loads = _loads_rows(n, k, dt_rate, loads_of, state)
    kinematics = np.empty((n, rate_kernels.N_KINEMATICS))
    status = np.zeros(2, dtype=np.int64)
    x, p, u, geom, diag, out, gust = plant.kernel_arrays()
    rate_state, rate_gains = autopilot.rate_ctrl.kernel_arrays()
    inverse, thrust_column, w2_min, w2_max = plant.mixer.kernel_arrays()
    rate_kernels.rate_ticks(
        n, x, p, u, geom, diag, out, gust, normals, offset, physics_per_rate, plant.dt_s,
        dt_rate, np.ascontiguousarray(q_sp, dtype=np.float64), yaw_rate_ff, thrust_n,
        autopilot.attitude_ctrl.kernel_gains, rate_state, rate_gains, inverse, thrust_column,
        w2_min, w2_max, loads, kinematics, status,
    )  # fmt: skip
    _end_stretch(status, n, k, dt_rate, plant, physics_per_rate)
    return kinematics


def _delay_ticks(name: str, delay_s: float, dt_rate_s: float) -> int:
    if not (math.isfinite(delay_s) and delay_s >= 0.0):
        raise ValueError(f"{name} must be >= 0, got {delay_s!r}")
    return round(delay_s / dt_rate_s)


def setpoint_metrics(trace: SetpointTrace, scenario: Scenario) -> dict[str, Any]:
    """Position tracking (IAE per axis, RMS, max) and the spray quality of a run."""
    if trace.t_s.size < 2:
        return {}
    error = trace.position_enu_m - trace.position_ref_enu_m
    dt = np.diff(trace.t_s)
    iae = np.sum(0.5 * (np.abs(error[1:]) + np.abs(error[:-1])) * dt[:, None], axis=0)
    norm = np.linalg.norm(error, axis=1)
    quality = spray_quality(
        trace.t_s, trace.position_enu_m, trace.position_ref_enu_m, trace.velocity_enu_mps,
        trace.velocity_ref_enu_mps, trace.pump_on, events_s=scenario.mass_event_times_s,
        tilt_rad=tilt_from_quaternions(trace.q_sp_body_to_enu), thrust=trace.thrust_sp_n,
        saturated=trace.saturated, event_window_s=scenario.event_window_s,
    )  # fmt: skip
    return {
        "iae_position": {"x": float(iae[0]), "y": float(iae[1]), "z": float(iae[2])},
        "rms_position_error_m": float(np.sqrt(np.mean(norm**2))),
        "max_position_error_m": float(np.max(norm)),
        "spray_quality": quality.as_dict(),
    }
