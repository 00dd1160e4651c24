"""Fair tuning on the field's setpoint path: one search, one budget, one cost for all.

Every controller the field can fly (``pid``, ``aipi_smc``, ``pid_dob`` when
``offboard.control`` has it, and the autopilot's own PX4-style cascade
``autopilot_cascade``) is tuned the same way, on missions kept apart from the
evaluation:

* **Search space**: a few *knobs* per controller, each a multiplicative factor on a
  group of the controller's default gains (the profile's gain file; the
  autopilot's PX4 parameter defaults for the cascade), searched in log space within
  per-knob bounds (1/4 .. 4 unless a PX4 parameter range is narrower). PID: kp, ki,
  kd on x, y, z. AIPI-SMC: observer gain, PI r1 / r2 / s0, sliding damping,
  switching rate. PID + DOB: kp, ki, kd, observer gain. Cascade: MPC_XY_P, MPC_Z_P,
  MPC_XY_VEL_P/I/D_ACC, MPC_Z_VEL_P/I_ACC (set as the parameters, as a ground
  station would).
* **Search** (:func:`search`), the same for every controller and deterministic for
  a seed: evaluation 0 is the defaults; then a Latin-hypercube design of
  ``round(lhs_fraction * budget) - 1`` points drawn in :data:`MAX_DIMS` dimensions
  from the seed (a controller with ``d`` knobs takes the first ``d`` columns, so
  every controller sees the same unit-cube candidates); then a compass refinement
  from the best point: each sweep polls ``best +- step`` along every knob (seeded
  order) as one batch, moves to the best improvement or halves the step. The run
  stops at exactly ``budget`` evaluations (the last batch is cut in the seeded
  order), the same number for every controller.
* **Cost** (:func:`mission_cost`), summed over the tuning missions, dimensionless
  (1.0 per term is "at the scale"), from ``offboard.missions.spray_quality`` only:
  ``XTE p95 / 0.15 m + height error p95 / 0.10 m + 0.5 * recovery + 2 * saturated
  fraction``, where ``recovery`` is the mean over the events (pump switches) of
  ``0.5 * peak error / 0.25 m + 0.5 * settling time / window`` (a window when it
  never settles within 5 cm). A run that diverges (ControlFault, non-finite state)
  or sprays no line costs ``100 * (2 - flown fraction)``. The scales are the
  campaign's goals (XTE p95 <= 0.15 m, height p95 <= 0.10 m) and the metrics'
  0.25 m XTE limit.
* **Missions** (:func:`tuning_missions`): spray passes on the sprayer over their
  own field (two 24 m lines along +y west of the start, 4.5 m/s, 3 m up, its own
  wind and seeds), full tank, nearly empty tank (3 L) and a windy one (5 m/s
  steady + gusts), each with a 20 ms link delay each way (the offboard
  controllers know the round trip) and an 18 N force step across the second line;
  no geometry, wind, event or seed shared with ``spray`` nor with the campaign's
  field. ``quick``: 16 m lines. (The ``nominal_spray`` waypoint
  missions spray round a corner, so the straight-line XTE of the metrics is
  meaningless on them; they stay for the torque-level tuner.)

Each evaluation flies :func:`vehicle_mock.study.setpoint_loop.simulate_setpoint`
with a ControlStep built by ``offboard.app.controllers.build_control_step`` from the
gains under study (or, for the cascade, the autopilot's parameters set before the
first tick); a mission's seed fixes everything, so an evaluation is deterministic
whichever process runs it.
"""

from __future__ import annotations

import datetime
import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.controllers import make_controller
from offboard.profile import Profile, load_profile
from vehicle_mock.study import tomlio
from vehicle_mock.study.gain_files import default_gains_path, flown_gains_path, vehicle_gains_dir
from vehicle_mock.study.scenario import InitialState, Scenario

MAX_DIMS = 8  # the sampler's dimension: every space has at most this many knobs
DEFAULT_BUDGET = 24
DEFAULT_SEED = 0
LHS_FRACTION = 0.5
CASCADE = "autopilot_cascade"
TRANSLATIONAL = (0, 1, 2)
TUNING_VEHICLE = "sprayer-30kg"
# where the tuned files are written: the vehicle's gain folder, which its profiles read
TUNED_GAINS_DIR = vehicle_gains_dir(TUNING_VEHICLE)


# --- search spaces -------------------------------------------------------------------


@dataclass(frozen=True)
class Knob:
    """One factor of a search space: scales ``fields`` of the gain model (the
    ``channels`` entries of a per-channel tuple, or the scalar) by ``exp(x)`` with
    ``x`` in ``[log low, log high]``."""

    name: str
    fields: tuple[str, ...]
    low: float = 0.25
    high: float = 4.0
    channels: tuple[int, ...] = TRANSLATIONAL
    px4_params: tuple[str, ...] = ()  # the cascade: PX4 parameter of each field

    @property
    def log_bounds(self) -> tuple[float, float]:
        return math.log(self.low), math.log(self.high)


@dataclass(frozen=True)
class SearchSpace:
    controller: str
    knobs: tuple[Knob, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.knobs)

    @property
    def dims(self) -> int:
        return len(self.knobs)

    def to_log_factors(self, unit: np.ndarray) -> np.ndarray:
        """Unit-cube points (..., d) -> log factors."""
        low = np.array([k.log_bounds[0] for k in self.knobs])
        high = np.array([k.log_bounds[1] for k in self.knobs])
        # rounded so that a point on the defaults is exactly on them (exp(0) = 1)
        return np.asarray(np.round(low + np.asarray(unit) * (high - low), 12))

    def to_unit(self, log_factors: np.ndarray) -> np.ndarray:
        low = np.array([k.log_bounds[0] for k in self.knobs])
        high = np.array([k.log_bounds[1] for k in self.knobs])
        return np.asarray((np.asarray(log_factors) - low) / (high - low))

    def factors(self, log_factors: Sequence[float] | np.ndarray) -> dict[str, float]:
        return {k.name: math.exp(float(x)) for k, x in zip(self.knobs, log_factors, strict=True)}

    def apply(self, base: Any, factors: dict[str, float]) -> Any:
        """The gain model ``base`` with every knob's fields scaled, re-validated."""
        data = base.model_dump()
        for knob in self.knobs:
            factor = float(factors[knob.name])
            for name in knob.fields:
                value = data[name]
                if isinstance(value, (list, tuple)):
                    scaled = list(value)
                    for i in knob.channels:
                        scaled[i] = float(scaled[i]) * factor
                    data[name] = tuple(scaled)
                else:
                    data[name] = float(value) * factor
        return type(base).model_validate(data)


def _px4_knob(name: str, field_name: str, param: str, default: float, param_max: float) -> Knob:
    # never past the PX4 parameter's range (PARAM_SET would refuse it)
    return Knob(name, (field_name,), 0.25, min(4.0, param_max / default), (), (param,))


def search_spaces() -> dict[str, SearchSpace]:
    """The knobs of every controller available here (``pid_dob`` when importable)."""
    from vehicle_mock.autopilot.cascade import CascadeGains

    d = CascadeGains()
    spaces = {
        "pid": SearchSpace("pid", (Knob("kp", ("kp",)), Knob("ki", ("ki",)), Knob("kd", ("kd",)))),
        "aipi_smc": SearchSpace(
            "aipi_smc",
            (
                Knob("observer", ("observer_gain",)),
                Knob("pi_r1", ("pi_r1_position",)),
                Knob("pi_r2", ("pi_r2_position",)),
                Knob("pi_s0", ("pi_s0",), channels=()),
                Knob("sliding_damping", ("sliding_damping",)),
                Knob("switching_rate", ("switching_rate",), channels=()),
            ),
        ),
        CASCADE: SearchSpace(
            CASCADE,
            (
                _px4_knob("xy_p", "xy_p", "MPC_XY_P", d.xy_p, 2.0),
                _px4_knob("z_p", "z_p", "MPC_Z_P", d.z_p, 2.0),
                _px4_knob("xy_vel_p", "xy_vel_p", "MPC_XY_VEL_P_ACC", d.xy_vel_p, 10.0),
                _px4_knob("xy_vel_i", "xy_vel_i", "MPC_XY_VEL_I_ACC", d.xy_vel_i, 10.0),
                _px4_knob("xy_vel_d", "xy_vel_d", "MPC_XY_VEL_D_ACC", d.xy_vel_d, 10.0),
                _px4_knob("z_vel_p", "z_vel_p", "MPC_Z_VEL_P_ACC", d.z_vel_p, 15.0),
                _px4_knob("z_vel_i", "z_vel_i", "MPC_Z_VEL_I_ACC", d.z_vel_i, 15.0),
            ),
        ),
    }
    if pid_dob_available():
        spaces["pid_dob"] = SearchSpace(
            "pid_dob",
            (
                Knob("kp", ("kp",)),
                Knob("ki", ("ki",)),
                Knob("kd", ("kd",)),
                Knob("observer", ("observer_gain",)),
            ),
        )
    for space in spaces.values():
        assert space.dims <= MAX_DIMS, space.controller
    return spaces


def pid_dob_available() -> bool:
    """PID + disturbance observer: in ``offboard.control`` and buildable by name."""
    import offboard.control

    if not hasattr(offboard.control, "PidDobGains"):
        return False
    try:
        make_controller("pid_dob")
    except Exception:
        return False
    return True


def available_controllers() -> tuple[str, ...]:
    return tuple(search_spaces())


# --- the seeded search ---------------------------------------------------------------


def unit_design(seed: int, n: int, dims: int = MAX_DIMS) -> np.ndarray:
    """A Latin-hypercube design of ``n`` points in ``[0, 1]^dims`` (stratum centres
    jittered), from ``seed`` alone: the same for every controller."""
    rng = np.random.default_rng(seed)
    if n <= 0:
        return np.zeros((0, dims))
    strata = np.stack([rng.permutation(n) for _ in range(dims)], axis=1)
    jitter = rng.uniform(0.0, 1.0, size=(n, dims))
    return np.asarray((strata + jitter) / n)


@dataclass
class SearchResult:
    best_log_factors: np.ndarray
    best_cost: float
    default_cost: float
    candidates: list[np.ndarray] = field(default_factory=list)  # log factors, in order
    costs: list[float] = field(default_factory=list)

    @property
    def evaluations(self) -> int:
        return len(self.costs)


BatchCost = Callable[[list[np.ndarray]], list[float]]


def search(
    space: SearchSpace,
    evaluate_batch: BatchCost,
    *,
    budget: int = DEFAULT_BUDGET,
    seed: int = DEFAULT_SEED,
    lhs_fraction: float = LHS_FRACTION,
    initial_step: float = 0.25,
) -> SearchResult:
    """Minimise ``evaluate_batch`` (log factors -> cost, a batch at a time) in
    exactly ``budget`` evaluations: defaults, Latin hypercube, compass refinement."""
    if budget < 1:
        raise ValueError("budget must be at least 1")
    d = space.dims
    origin = np.zeros(d)
    n_design = max(0, min(budget, round(lhs_fraction * budget)) - 1)
    design = space.to_log_factors(unit_design(seed, n_design)[:, :d])
    first = [origin, *list(design)]
    costs = evaluate_batch(first)
    result = SearchResult(origin, float(costs[0]), float(costs[0]), list(first), list(costs))
    best_index = int(np.argmin(costs))
    best_unit = space.to_unit(first[best_index])
    result.best_log_factors, result.best_cost = first[best_index], float(costs[best_index])
    seen = {tuple(np.round(x, 9)) for x in first}
    order_rng = np.random.default_rng(seed + 1)
    step = initial_step
    while result.evaluations < budget and step > 1e-6:
        batch: list[np.ndarray] = []
        for i in order_rng.permutation(d):
            for sign in (1.0, -1.0):
                unit = best_unit.copy()
                unit[i] = min(1.0, max(0.0, unit[i] + sign * step))
                candidate = space.to_log_factors(unit)
                key = tuple(np.round(candidate, 9))
                if key not in seen:
                    seen.add(key)
                    batch.append(candidate)
        batch = batch[: budget - result.evaluations]
        if not batch:
            step /= 2.0
            continue
        batch_costs = evaluate_batch(batch)
        result.candidates += batch
        result.costs += [float(c) for c in batch_costs]
        k = int(np.argmin(batch_costs))
        if batch_costs[k] < result.best_cost:
            result.best_log_factors, result.best_cost = batch[k], float(batch_costs[k])
            best_unit = space.to_unit(batch[k])
        else:
            step /= 2.0
    return result


# --- the cost ------------------------------------------------------------------------


@dataclass(frozen=True)
class CostWeights:
    xte_scale_m: float = 0.15
    height_scale_m: float = 0.10
    recovery_weight: float = 0.5
    recovery_peak_scale_m: float = 0.25
    saturation_weight: float = 2.0
    divergence_cost: float = 100.0


WEIGHTS = CostWeights()


def mission_cost(
    metrics: dict[str, Any],
    *,
    flown_s: float,
    duration_s: float,
    event_window_s: float,
    diverged: str | None,
    weights: CostWeights = WEIGHTS,
) -> float:
    """The tuning cost of one run (module docstring), from its spray-quality metrics."""
    flown = min(max(flown_s / duration_s, 0.0), 1.0) if duration_s > 0 else 0.0
    quality = metrics.get("spray_quality") or {}
    xte, height = quality.get("xte_p95_m"), quality.get("height_error_p95_m")
    if diverged is not None or xte is None or height is None:
        return weights.divergence_cost * (2.0 - flown)
    if not (math.isfinite(xte) and math.isfinite(height)):
        return weights.divergence_cost * (2.0 - flown)
    cost = xte / weights.xte_scale_m + height / weights.height_scale_m
    events = quality.get("recovery") or []
    if events:
        terms = []
        for event in events:
            settle = event["time_to_within_tolerance_s"]
            settled = 1.0 if settle is None else min(settle / event_window_s, 1.0)
            terms.append(
                0.5 * event["peak_error_m"] / weights.recovery_peak_scale_m + 0.5 * settled
            )
        cost += weights.recovery_weight * float(np.mean(terms))
    saturated = quality.get("saturated_time_s") or 0.0
    cost += weights.saturation_weight * saturated / max(flown_s, 1e-9)
    return float(cost)


# --- the tuning missions -------------------------------------------------------------

TUNING_MISSIONS = ("tune_spray", "tune_spray_low_fill", "tune_spray_windy")


def tuning_field(quick: bool = False) -> Any:
    """The tuning field: two lines along +y west of the start, starting at the first
    line's run-up on its heading (no transit), 3 m up, 4.5 m/s."""
    from offboard.missions.spray_pass import SprayPassConfig

    heading, spacing, speed, accel = math.pi / 2, 5.0, 4.5, 1.5
    origin = np.array([-12.0, 6.0])
    u = np.array([math.cos(heading), math.sin(heading)])
    w = np.array([-u[1], u[0]])
    run_up = speed**2 / (2 * accel) + 1.0  # SprayPass's run-up (1 m headland margin)
    start = origin + w * (0.5 * spacing) - u * run_up
    return SprayPassConfig(
        origin_enu_m=(float(origin[0]), float(origin[1])), width_m=2 * spacing,
        length_m=16.0 if quick else 24.0, heading_rad=heading, line_spacing_m=spacing,
        speed_mps=speed, altitude_m=3.0, start_enu_m=(float(start[0]), float(start[1]), 3.0),
        initial_yaw_rad=heading, max_accel_mps2=accel, hold_s=1.0,
    )  # fmt: skip


Vector3 = tuple[float, float, float]


def _with_wind(scenario: Scenario, steady: Vector3, gust: Vector3, tau: float) -> Scenario:
    from vehicle_mock.plant.vehicle_config import WindParams

    wind = WindParams(steady_enu_mps=steady, gust_std_enu_mps=gust, gust_time_constant_s=tau)
    vehicle = scenario.vehicle.model_copy(update={"wind": wind})
    return replace(
        scenario, vehicle=vehicle, metadata={**scenario.metadata, "wind": wind.model_dump()}
    )


# What every tuning mission also holds, of the kinds the evaluation holds but with
# other values: a link delay each way (the offboard controllers know its round trip,
# as the field measures it) and a force step across the second line.
TUNING_LATENCY_S = 0.02
TUNING_FORCE_STEP_N = 18.0
TUNING_FORCE_STEP_INTO_LINE_S = 1.5
TUNING_FORCE_STEP_HOLD_S = 3.0


def tuning_mission(name: str, quick: bool = False) -> Scenario:
    """One tuning mission by name (:data:`TUNING_MISSIONS`)."""
    from vehicle_mock.study.campaign.mission import ForceStep
    from vehicle_mock.study.scenario_catalogue import spray_pass_scenario

    config = tuning_field(quick)
    seeds = {"tune_spray": 211, "tune_spray_low_fill": 212, "tune_spray_windy": 213}
    if name not in seeds:
        raise ValueError(f"unknown tuning mission {name!r}; choose from {TUNING_MISSIONS}")
    scenario: Scenario = spray_pass_scenario(config, name=name, seed=seeds[name], windy=False)
    start = InitialState(
        position_enu_m=config.start_enu_m, euler_rad=(0.0, 0.0, config.heading_rad)
    )
    scenario = replace(scenario, initial_state=start)
    if name == "tune_spray_windy":
        scenario = _with_wind(scenario, (-4.0, -3.0, 0.0), (1.5, 1.5, 0.4), 2.5)
    else:
        scenario = _with_wind(scenario, (-1.0, 1.5, 0.0), (1.0, 1.0, 0.3), 3.0)
    if name == "tune_spray_low_fill":
        scenario = replace(scenario, initial_state=replace(start, liquid_mass_kg=3.0))
    # the force step pushes across the second line (its pump-on switch is the third)
    step_s = scenario.mass_event_times_s[2] + TUNING_FORCE_STEP_INTO_LINE_S
    across = (-math.sin(config.heading_rad), math.cos(config.heading_rad), 0.0)
    force = tuple(TUNING_FORCE_STEP_N * c for c in across)
    scenario = replace(
        scenario,
        loads=ForceStep(step_s, TUNING_FORCE_STEP_HOLD_S, force),  # type: ignore[arg-type]
        mass_event_times_s=tuple(sorted((*scenario.mass_event_times_s, step_s))),
    )
    description = f"Tuning mission {name} (kept apart from the evaluation): {scenario.description}"
    return replace(scenario, description=description)


def tuning_missions(quick: bool = False) -> list[Scenario]:
    return [tuning_mission(name, quick) for name in TUNING_MISSIONS]


# --- gains under study on the setpoint path ------------------------------------------

DEFAULT_PROFILE = Path(__file__).resolve().parents[2] / "configs" / "sim-px4.toml"

# The control step's optional stages (offboard/app/step.py), chosen per controller
# after its gains: each offboard controller flies its tuned gains through every
# combination on the tuning missions and keeps the cheapest. The cascade closes on
# board and has none.
STAGE_CHOICES: tuple[dict[str, str], ...] = tuple(
    {"attitude_lag": lag, "shaper": shaper}
    for lag in ("off", "identified")
    for shaper in ("off", "notch", "zv")
)


def staged_profile(profile: Profile, stages: dict[str, str] | None) -> Profile:
    """``profile`` with the control step's stages set (validated as a profile is)."""
    if not stages:
        return profile
    control = type(profile.control).model_validate({**profile.control.model_dump(), **stages})
    staged = profile.model_copy(update={"control": control})
    return type(profile).model_validate(staged.model_dump())


def default_gains(controller: str, directory: Path = TUNED_GAINS_DIR) -> Any:
    """The gains the search starts from: the hand defaults ``<controller>-default.toml``
    of the vehicle's gain folder; for the cascade the PX4 parameter defaults. Not the
    profile's gains: those are the tuned files this search writes, and a search starting
    from its own result would not repeat."""
    if controller == CASCADE:
        from vehicle_mock.autopilot.cascade import CascadeGains

        return CascadeGains()
    path = default_gains_path(controller, directory)
    return make_controller(controller, path).gains  # type: ignore[attr-defined]


def cascade_configurer(gains: Any, space: SearchSpace | None = None) -> Callable[[Any], None]:
    """A ``configure_autopilot`` hook setting the cascade's tuned position/velocity
    gains as PX4 parameters (PARAM_SET, as a ground station would)."""
    space = space or search_spaces()[CASCADE]
    values = {
        param: float(getattr(gains, name))
        for knob in space.knobs
        for name, param in zip(knob.fields, knob.px4_params, strict=True)
    }

    def configure(autopilot: Any) -> None:
        params = autopilot.params
        for param, value in values.items():
            if param not in params:
                raise ValueError(f"the autopilot has no parameter {param} (PX4 personality only)")
            params.set(param, value, persist=False)

    return configure


def px4_params(gains: Any) -> dict[str, float]:
    space = search_spaces()[CASCADE]
    return {
        param: float(getattr(gains, name))
        for knob in space.knobs
        for name, param in zip(knob.fields, knob.px4_params, strict=True)
    }


def setpoint_kwargs(controller: str, gains: Any, profile: Profile) -> dict[str, Any]:
    """Fresh ``simulate_setpoint`` keyword arguments flying ``gains`` (a control law is
    stateful: call this once per run)."""
    if controller == CASCADE:
        return {"configure_autopilot": cascade_configurer(gains)}
    with tempfile.TemporaryDirectory() as folder:
        # through the gain-file loader, exactly as a profile's gain file is flown
        path = Path(folder) / "gains.toml"
        path.write_text(tomlio.dumps({"gains": gains.model_dump(mode="json", exclude_none=True)}))
        controller_object = make_controller(controller, path)
    return {"law": controller_object}


@dataclass(frozen=True)
class MissionRun:
    cost: float
    diverged: str | None
    metrics: dict[str, Any]


def fly_mission(
    controller: str,
    gains: Any,
    mission: str,
    *,
    quick: bool = False,
    profile: Path | None = None,
    duration_s: float | None = None,
    stages: dict[str, str] | None = None,
) -> MissionRun:
    """One tuning mission flown with ``gains`` (its first ``duration_s`` only, if
    given) through the control step's ``stages``: its cost and spray metrics."""
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    loaded = staged_profile(load_profile(profile or DEFAULT_PROFILE), stages)
    if controller != CASCADE:  # the cascade closes on board: no link inside its loop
        control = loaded.control.model_copy(update={"link_delay_s": 2 * TUNING_LATENCY_S})
        loaded = loaded.model_copy(update={"control": control})
    scenario = tuning_mission(mission, quick)
    duration = scenario.duration_s if duration_s is None else duration_s
    result = simulate_setpoint(
        scenario, controller, profile=loaded, duration_s=duration,
        observation_delay_s=TUNING_LATENCY_S, command_delay_s=TUNING_LATENCY_S,
        **setpoint_kwargs(controller, gains, loaded),
    )  # fmt: skip
    cost = mission_cost(
        result.metrics, flown_s=result.sim_time_s, duration_s=duration,
        event_window_s=scenario.event_window_s, diverged=result.diverged,
    )  # fmt: skip
    quality = result.metrics.get("spray_quality") or {}
    summary = {
        key: quality.get(key)
        for key in ("xte_p95_m", "xte_rms_m", "height_error_p95_m", "saturated_time_s")
    }
    return MissionRun(cost, result.diverged, summary)


EvaluationTask = tuple[str, dict[str, float], str, bool, str | None, dict[str, str] | None]


def evaluation_task(args: EvaluationTask) -> MissionRun:
    """Pool entry point: ``(controller, factors, mission, quick, profile, stages)`` ->
    run. Everything is rebuilt from names in the worker (nothing unpicklable crosses)."""
    controller, factors, mission, quick, profile, stages = args
    space = search_spaces()[controller]
    gains = space.apply(default_gains(controller), factors)
    return fly_mission(
        controller, gains, mission, quick=quick, profile=Path(profile) if profile else None,
        stages=stages,
    )  # fmt: skip


# --- tuned gain files ----------------------------------------------------------------


def tuned_path(out: Path, controller: str) -> Path:
    return flown_gains_path(controller, out)


def write_tuned(out: Path, controller: str, gains: Any, info: dict[str, Any]) -> Path:
    """``<controller>.toml``: ``[gains]`` (a gain file the profile's
    ``control.gains.<kind>`` takes as is; for the cascade a CascadeGains table and the
    PX4 parameters under ``[tuning.px4_params]``) and ``[tuning]`` (cost, budget,
    missions, the command that produced it)."""
    from vehicle_mock.study.report import json_safe

    path = tuned_path(out, controller)
    header = (
        f"Tuned {controller} gains on the setpoint path, by benchmarks/tune_campaign.py on "
        f"{datetime.date.today().isoformat()}:\n"
        f"{info['evaluations']} evaluations (budget {info['budget']}, seed {info['seed']}) on "
        f"{', '.join(info['missions'])} (kept apart from the evaluation),\n"
        f"cost {info['default_cost']:.4g} (defaults) -> {info['cost']:.4g}.\n"
        f"Command: {info['command']}\n"
        "Regenerate with that command; do not edit by hand. Procedure: docs/study.md."
    )
    tuning = dict(info)
    if controller == CASCADE:
        tuning["px4_params"] = px4_params(gains)
    data = {"gains": gains.model_dump(mode="json", exclude_none=True), "tuning": tuning}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomlio.dumps(json_safe(data), header=header))
    return path


def load_stages(path: Path) -> dict[str, str]:
    """The control-step stages a tuned file chose (none for the cascade or older files)."""
    from offboard.configuration import read_toml

    stages = read_toml(path).get("tuning", {}).get("stages") or {}
    return {str(k): str(v) for k, v in stages.items()}


def load_tuned(path: Path) -> tuple[str, Any]:
    """``(controller, gains)`` from a tuned file, validated by the gains model (the
    field's gain-file loader; CascadeGains for the cascade)."""
    from offboard.configuration import ConfigError, load_config, read_toml

    data = read_toml(path)
    controller = data.get("tuning", {}).get("controller")
    if controller not in search_spaces():
        raise ConfigError(f"{path}: tuning.controller: unknown controller {controller!r}")
    if controller == CASCADE:
        from vehicle_mock.autopilot.cascade import CascadeGains

        return controller, load_config(CascadeGains, path, section="gains")
    return controller, make_controller(controller, Path(path)).gains  # type: ignore[attr-defined]
