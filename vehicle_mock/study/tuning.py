"""Reproducible gain tuning on the nominal (non-evaluation) scenarios.

Every controller is tuned the same way: a few *log-scale multipliers* on groups of
its default gains (so the search is small and the result stays near a sane design) —
for the PID, the reference controller and AIPI-SMC a bandwidth scaling per channel
group (translational, rotational) that scales every gain by the power of the
bandwidth its unit carries, plus a few shape multipliers; for the PX4 cascade one
multiplier per loop — searched by a deterministic coordinate search:

1. start at all multipliers = 1 (the library defaults);
2. line search: for each coordinate in a seeded-random order try the current value
   times 1/16, 1/8, 1/4, 1/2, 2, 4, 8, 16 and keep the best (a default that is far
   off — e.g. too stiff for the motor lag — is found this way, where a local search
   from an unstable start sees only unstable neighbours);
3. refinement: for each coordinate (seeded order) try ``x * step`` and ``x / step``
   with ``step = sqrt(2)``, keep an improvement; after a sweep without one,
   ``step = sqrt(step)``; stop below 1.1 or when the evaluation budget is spent.

Cost: ``sum of IAE over the six subsystems`` (the paper's metric, equal weights),
summed over the nominal scenarios of the vehicle (``nominal_scenarios``: two starts
for the Table-1 vehicle, full and nearly empty tank for the sprayer). A run that
diverges costs ``1e6 * (2 - t_diverged / T)`` so that surviving longer is still
progress. The same budget, start rule and cost apply to every controller: no
baseline is tuned less than the others.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np
from pydantic import BaseModel

from vehicle_mock.study.registry import make_factory
from vehicle_mock.study.runner import run_study
from vehicle_mock.study.scenario import Scenario
from vehicle_mock.study.trace import SUBSYSTEMS

if TYPE_CHECKING:
    from offboard.control.aipi_smc import AipiSmcGains
    from vehicle_mock.autopilot.cascade import CascadeGains
    from vehicle_mock.study.runner import StudyResult

GainsT = TypeVar("GainsT", bound=BaseModel)


def _scaled(values: Sequence[float], factor: float, indices: Sequence[int]) -> tuple[float, ...]:
    out = list(values)
    for i in indices:
        out[i] = float(out[i]) * factor
    return tuple(out)


TRANS, ROT = (0, 1, 2), (3, 4, 5)
# phase-1 line search: multipliers of the current value tried along each coordinate
COARSE_FACTORS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 2.0, 4.0, 8.0, 16.0)


@dataclass(frozen=True)
class Parametrisation(Generic[GainsT]):
    """Named multipliers and how they turn the default gains into a gain set."""

    names: tuple[str, ...]
    default: Callable[[], GainsT]
    apply: Callable[[GainsT, dict[str, float]], GainsT]


def _pid_apply(base: GainsT, m: dict[str, float]) -> GainsT:
    """PidGains, or gains with its kp / ki / kd (the reference controller's)."""

    # bandwidth scaling b of a PID on a double integrator: kp ~ b^2, ki ~ b^3, kd ~ b
    def channel_gains(
        key: str, power: int, extra_trans: float, extra_rot: float
    ) -> tuple[float, ...]:
        values = getattr(base, key)
        values = _scaled(values, m["bw_trans"] ** power * extra_trans, TRANS)
        return _scaled(values, m["bw_rot"] ** power * extra_rot, ROT)

    return base.model_copy(
        update={
            "kp": channel_gains("kp", 2, 1.0, 1.0),
            "ki": channel_gains("ki", 3, m["ki_trans"], m["ki_rot"]),
            "kd": channel_gains("kd", 1, m["kd_trans"], m["kd_rot"]),
        }
    )


def _reference_apply(base: GainsT, m: dict[str, float]) -> GainsT:
    # the reference's nominal part is the PID's law: the PID's parametrisation
    return _pid_apply(base, m)


def _cascade_apply(base: CascadeGains, m: dict[str, float]) -> CascadeGains:
    update: dict[str, float] = {}
    for key in ("xy_p", "z_p"):
        update[key] = getattr(base, key) * m["position"]
    for key in ("xy_vel_p", "xy_vel_i", "xy_vel_d", "z_vel_p", "z_vel_i", "z_vel_d"):
        update[key] = getattr(base, key) * m["velocity"]
    for key in ("roll_p", "pitch_p", "yaw_p"):
        update[key] = getattr(base, key) * m["attitude"]
    for axis in ("roll", "pitch", "yaw"):
        for term in ("p", "i", "d"):
            key = f"{axis}_rate_{term}"
            update[key] = getattr(base, key) * m["rate"]
    return base.model_copy(update=update)


def _aipi_apply(base: AipiSmcGains, m: dict[str, float]) -> AipiSmcGains:
    """Bandwidth scaling b per channel group of the adaptive PI nominal
    (``u_o = -s0 Theta (zdot + r1 z + r2 int z)``: rate gain ``s0 Theta ~ b``, ``r1 ~ b``,
    ``r2 ~ b^2``) and of the sliding damping and observer (1/s, ``~ b``); plus the
    switching-gain rate and boundary layer (eq. 29, Remark 4.3)."""

    def by_group(
        values: Sequence[float], power: int, extra_trans: float = 1.0, extra_rot: float = 1.0
    ) -> tuple[float, ...]:
        values = _scaled(values, m["bw_trans"] ** power * extra_trans, TRANS)
        return _scaled(values, m["bw_rot"] ** power * extra_rot, ROT)

    theta = by_group(base.pi_theta_initial, 1)
    return base.model_copy(
        update={
            "pi_theta_initial": theta,
            "pi_theta_max": max(base.pi_theta_max, 2.0 * max(theta)),
            "pi_r1_position": by_group(base.pi_r1_position, 1),
            "pi_r2_position": by_group(base.pi_r2_position, 2),
            "sliding_damping": by_group(base.sliding_damping, 1, m["ks_trans"], m["ks_rot"]),
            "observer_gain": by_group(base.observer_gain, 1, m["observer"], m["observer"]),
            "switching_rate": base.switching_rate * m["switching"],
            "boundary_layer": tuple(v * m["boundary_layer"] for v in base.boundary_layer),
        }
    )


def parametrisations() -> dict[str, Parametrisation[Any]]:
    from offboard.control.aipi_smc import AipiSmcGains
    from offboard.control.pid import PidGains
    from vehicle_mock.autopilot.cascade import CascadeGains
    from vehicle_mock.study.reference_controller import ReferenceGains

    return {
        "pid": Parametrisation(
            ("bw_trans", "bw_rot", "kd_trans", "kd_rot", "ki_trans", "ki_rot"),
            PidGains, _pid_apply,
        ),
        "px4_cascade": Parametrisation(
            ("position", "velocity", "attitude", "rate"), CascadeGains, _cascade_apply
        ),
        "aipi_smc": Parametrisation(
            ("bw_trans", "bw_rot", "ks_trans", "ks_rot", "observer", "switching",
             "boundary_layer"),
            AipiSmcGains, _aipi_apply,
        ),
        "reference": Parametrisation(
            ("bw_trans", "bw_rot", "kd_trans", "kd_rot", "ki_trans", "ki_rot"),
            ReferenceGains, _reference_apply,
        ),
    }  # fmt: skip


def cost_of(result: StudyResult, duration: float) -> float:
    flown = result.sim_time_s
    if result.diverged is not None or not all(
        math.isfinite(result.metrics["iae"][s]) for s in SUBSYSTEMS
    ):
        return 1e6 * (2.0 - min(flown / duration, 1.0))
    return float(sum(result.metrics["iae"][s] for s in SUBSYSTEMS))


@dataclass
class TuningResult:
    controller: str
    scenario: str
    multipliers: dict[str, float]
    gains: BaseModel
    cost: float
    default_cost: float
    evaluations: int
    history: list[dict[str, Any]] = field(default_factory=list)


def tune(
    controller: str,
    scenarios: Scenario | Sequence[Scenario],
    *,
    max_evaluations: int = 80,
    seed: int = 0,
    refine_step: float = math.sqrt(2.0),
    min_step: float = 1.1,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> TuningResult:
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    param = parametrisations()[controller]
    base = param.default()
    rng = np.random.default_rng(seed)
    cache: dict[tuple[float, ...], float] = {}
    history: list[dict[str, Any]] = []

    def evaluate(multipliers: dict[str, float]) -> float:
        key = tuple(round(math.log(multipliers[n]), 6) for n in param.names)
        if key in cache:
            return cache[key]
        gains = param.apply(base, multipliers)
        cost, diverged = 0.0, []
        for scenario in scenarios:
            result = run_study(scenario, make_factory(controller, gains=gains), truth_every=50)
            cost += cost_of(result, scenario.duration_s)
            if result.diverged:
                diverged.append(f"{scenario.name}: {result.diverged}")
        cache[key] = cost
        entry = {"multipliers": dict(multipliers), "cost": cost, "diverged": diverged or None}
        history.append(entry)
        if on_evaluation is not None:
            on_evaluation(entry)
        return cost

    best = {n: 1.0 for n in param.names}
    best_cost = evaluate(best)
    default_cost = best_cost
    # phase 1: a wide line search along each coordinate in turn (seeded order)
    for index in rng.permutation(len(param.names)):
        name = param.names[index]
        line_best, line_cost = best, best_cost
        for factor in COARSE_FACTORS:
            if len(history) >= max_evaluations:
                break
            candidate = dict(best)
            candidate[name] = best[name] * factor
            cost = evaluate(candidate)
            if cost < line_cost:
                line_best, line_cost = candidate, cost
        best, best_cost = line_best, line_cost
    # phase 2: coordinate search with a shrinking step
    step = refine_step
    while step >= min_step and len(history) < max_evaluations:
        improved = False
        for index in rng.permutation(len(param.names)):
            name = param.names[index]
            for factor in (step, 1.0 / step):
                if len(history) >= max_evaluations:
                    break
                candidate = dict(best)
                candidate[name] = best[name] * factor
                cost = evaluate(candidate)
                if cost < best_cost:
                    best, best_cost, improved = candidate, cost, True
                    break
        if not improved:
            step = math.sqrt(step)
    return TuningResult(
        controller=controller,
        scenario="+".join(s.name for s in scenarios),
        multipliers=best,
        gains=param.apply(base, best),
        cost=best_cost,
        default_cost=default_cost,
        evaluations=len(history),
        history=history,
    )
