"""The study's scenarios: ``paper`` (section 5), ``spray`` (a realistic spray pass) and
the ``nominal_*`` scenarios the tuning script uses (never evaluated against).

Each builder returns a :class:`study.scenario.Scenario`; ``SCENARIOS`` maps the CLI
names to them.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from offboard.frames import quat_to_rotation_matrix
from offboard.missions import CsvReference, PaperTrajectory, Reference, ReferenceSample, SprayPass
from vehicle_mock.study.scenario import InitialState, LoadSource, Scenario, TruthSource
from vehicle_mock.study.sensing import TankLevelSensorModel
from vehicle_mock.study.vehicle import tank_estimator_config

if TYPE_CHECKING:
    from offboard.missions.spray_pass import SprayPassConfig
    from vehicle_mock.plant import ExternalLoads, PaperScenarioLoads, PlantState, VehicleParams

# paper section 5.1: xi_r = [0.2, -0.2, 2, 2, 0.2, 0], xi_w = [-0.1, 0, 0.3, 0.2, 0.1, 0.2]
PAPER_INITIAL_XI = np.array([0.2, -0.2, 2.0, 2.0, 0.2, 0.0, -0.1, 0.0, 0.3, 0.2, 0.1, 0.2])
# The paper's slosh is scripted (PaperScenarioLoads): the plant's slosh mode is
# switched off (the liquid still shifts the CoM and changes mass with the steps).
PAPER_TANK = {"slosh_enabled": False}


def _load_vehicle(name: str) -> VehicleParams:
    from vehicle_mock.plant import load_vehicle

    return load_vehicle(name)


def _with_tank(params: VehicleParams, **updates: object) -> VehicleParams:
    return params.model_copy(update={"tank": params.tank.model_copy(update=updates)})


def _with_wind(
    params: VehicleParams,
    steady_enu_mps: tuple[float, float, float],
    gust_std_enu_mps: tuple[float, float, float],
    gust_time_constant_s: float,
) -> VehicleParams:
    from vehicle_mock.plant.vehicle_config import WindParams

    wind = WindParams(
        steady_enu_mps=steady_enu_mps,
        gust_std_enu_mps=gust_std_enu_mps,
        gust_time_constant_s=gust_time_constant_s,
    )
    return params.model_copy(update={"wind": wind})


def _scripted_loads(loads: PaperScenarioLoads) -> LoadSource:
    def source(t_s: float, state: PlantState) -> ExternalLoads:
        return loads.at(t_s)

    return source


def _scripted_slosh_truth(loads: PaperScenarioLoads) -> TruthSource:
    """The paper's slosh is scripted (body-frame loads): report it as the slosh truth."""

    def truth(t_s: float, state: PlantState) -> dict[str, np.ndarray]:
        rotation = quat_to_rotation_matrix(state.q_body_to_enu)
        return {
            "slosh_force_world_n": rotation @ loads.slosh_force_body_n(t_s),
            "slosh_torque_body_nm": loads.slosh_torque_body_nm(t_s),
        }

    return truth


def paper_scenario(duration_s: float = 30.0, seed: int = 1, control_hz: float = 200.0) -> Scenario:
    """Section 5: Table-1 vehicle, printed initial state, references, scripted slosh
    loads, external disturbance schedule and 5 -> 3 -> 1 kg liquid steps."""
    from vehicle_mock.plant import PaperScenarioLoads

    params = _load_vehicle("paper-table1")
    params = _with_tank(params, **PAPER_TANK)
    loads = PaperScenarioLoads()
    liquid0 = loads.liquid_mass_kg(0.0)
    sensor = TankLevelSensorModel(rate_hz=10.0, noise_std_l=0.05, quantisation_l=0.02)
    mass_steps = tuple(t for t, _ in loads.mass_steps_kg[1:])
    return Scenario(
        name="paper",
        description=(
            "Paper section 5: Table 1 vehicle, x_d = cos(0.5 t), y_d 2->1->2 m, z_d = 1 + t, "
            "psi_d = 0.5; scripted body-frame slosh loads, d_r / tau_0 schedule, liquid "
            "5 -> 3 -> 1 kg at 10 s and 25 s; mass from a 10 Hz level sensor"
        ),
        vehicle=params,
        reference=PaperTrajectory(duration_s=duration_s),
        duration_s=duration_s,
        initial_state=InitialState.from_xi(PAPER_INITIAL_XI, liquid_mass_kg=liquid0),
        loads=_scripted_loads(loads),
        liquid_mass_schedule=loads.liquid_mass_kg,
        extra_truth=_scripted_slosh_truth(loads),
        level_sensor=sensor,
        # scripted steps are real level jumps: believe three agreeing readings
        tank_estimator=tank_estimator_config(
            params, sensor, initial_liquid_kg=liquid0, jump_reanchor_count=3
        ),
        mass_event_times_s=mass_steps,
        event_window_s=4.0,
        control_hz=control_hz,
        seed=seed,
        tilt_max_rad=math.radians(45.0),
        metadata={"physical_slosh": False, "mass_steps_s": mass_steps},
    )


def pump_switch_times(reference: Reference, dt_s: float = 0.01) -> tuple[float, ...]:
    times = np.arange(0.0, reference.duration_s, dt_s)
    pump = np.array([reference.sample(t).pump_on for t in times])
    switches = np.nonzero(np.diff(pump.astype(int)))[0] + 1
    return tuple(float(times[i]) for i in switches)


def spray_time_s(reference: Reference, dt_s: float = 0.01) -> float:
    times = np.arange(0.0, reference.duration_s, dt_s)
    return float(sum(reference.sample(t).pump_on for t in times) * dt_s)


def _spray_like(
    name: str,
    description: str,
    reference: Reference,
    params: VehicleParams,
    seed: int,
    control_hz: float,
    duration_s: float | None,
    start_position: tuple[float, float, float],
    initial_yaw: float,
) -> Scenario:
    sensor = TankLevelSensorModel(rate_hz=5.0, noise_std_l=0.15, quantisation_l=0.1)
    spraying_s = spray_time_s(reference)
    capacity_l = params.tank.initial_liquid_l
    # drain full -> empty over the spraying time (2 % margin so it runs dry at the end)
    flow_lpm = min(params.discharge.pump_max_flow_lpm, 1.02 * capacity_l / spraying_s * 60.0)
    duration = reference.duration_s if duration_s is None else duration_s
    return Scenario(
        name=name,
        description=description,
        vehicle=params,
        reference=reference,
        duration_s=duration,
        initial_state=InitialState(
            position_enu_m=start_position, euler_rad=(0.0, 0.0, initial_yaw)
        ),
        pump_flow_lpm=flow_lpm,
        level_sensor=sensor,
        mass_event_times_s=pump_switch_times(reference),
        event_window_s=2.0,
        control_hz=control_hz,
        seed=seed,
        tilt_max_rad=math.radians(35.0),
        metadata={
            "pump_flow_lpm": flow_lpm,
            "spraying_s": spraying_s,
            "wind": params.wind.model_dump(),
            "slosh_damping_ratio": params.tank.slosh_damping_ratio,
        },
    )


def spray_scenario(
    duration_s: float | None = None, seed: int = 2, control_hz: float = 200.0
) -> Scenario:
    """A 62 m x 50 m field in 5 m swaths at 5 m/s (turns at 2.5 m/s), full tank
    drained to empty by the pump, physically modelled slosh, gusty wind."""
    params = _load_vehicle("sprayer-30kg")
    params = _with_wind(params, (2.0, -1.0, 0.0), (1.2, 1.2, 0.4), 2.0)
    reference = SprayPass(
        origin_enu_m=(5.0, 5.0), width_m=50.0, length_m=62.0, heading_rad=0.0,
        line_spacing_m=5.0, speed_mps=5.0, altitude_m=3.0, start_enu_m=(0.0, 0.0, 1.0),
        max_accel_mps2=2.0, max_lateral_accel_mps2=2.5, hold_s=3.0,
    )  # fmt: skip
    return _spray_like(
        "spray",
        "Spray pass: sprayer-30kg, 10 lines x 62 m at 5 m/s with headland turns, "
        "pump drains the full tank to empty, physical slosh, wind 2.2 m/s + gusts",
        reference, params, seed, control_hz, duration_s, (0.0, 0.0, 1.0), 0.0,
    )  # fmt: skip


def spray_pass_scenario(
    config: SprayPassConfig, name: str = "spray_pass", seed: int = 2, windy: bool = True
) -> Scenario:
    """Any ``SprayPassConfig`` on the sprayer, as ``spray`` flies its field (same
    sensor, pump sizing, events; wind 2.2 m/s + gusts unless ``windy`` is off)."""
    params = _load_vehicle("sprayer-30kg")
    if windy:
        params = _with_wind(params, (2.0, -1.0, 0.0), (1.2, 1.2, 0.4), 2.0)
    reference = SprayPass(config)
    return _spray_like(
        name, f"Spray pass {config.width_m:g} m x {config.length_m:g} m at "
        f"{config.speed_mps:g} m/s on sprayer-30kg", reference, params, seed, 200.0, None,
        config.start_enu_m, config.initial_yaw_rad,
    )  # fmt: skip


_NOMINAL_WAYPOINTS = """x,y,z,speed,yaw,pump
0,0,2,1,0,0
0,0,4,1,0,0
8,0,4,2,0,0
8,6,4,2,0.8,1
-4,6,3,3,0.8,1
-4,-2,3,2,0,0
0,0,2,1.5,0,0
"""


# tuning start states: off the reference like the paper's start, with other values
_NOMINAL_OFFSET_XI = np.array([-0.3, 0.3, 0.5, -1.5, 1.6, -0.5, 0.15, 0.0, -0.2, -0.1, -0.2, 0.1])
_AT_TWO_METRES = np.array([0.0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0])


@dataclass(frozen=True)
class _StepSequence:
    """Hover setpoints switched at given times (unsmoothed steps, zero feed-forward)."""

    times_s: tuple[float, ...]
    positions_enu_m: tuple[tuple[float, float, float], ...]
    yaws_rad: tuple[float, ...]
    duration_s: float

    def sample(self, t_s: float) -> ReferenceSample:
        index = max(0, bisect.bisect_right(self.times_s, t_s) - 1)
        zero = np.zeros(3)
        return ReferenceSample(
            np.array(self.positions_enu_m[index]), zero, zero, self.yaws_rad[index], 0.0, False
        )


_NOMINAL_STEPS = _StepSequence(
    times_s=(0.0, 2.0, 6.0, 10.0, 14.0),
    positions_enu_m=((0, 0, 2), (1, 0, 2), (1, -1, 2), (1, -1, 3), (0, 0, 3)),
    yaws_rad=(0.0, 0.0, 0.0, 0.0, 0.4),
    duration_s=18.0,
)


def nominal_scenarios(vehicle: str) -> list[Scenario]:
    """What the tuner minimises the summed cost over: for the Table-1 vehicle a start at
    rest on the reference and one well off it (like the paper's start); for the sprayer
    a full and a nearly empty tank (the slosh mode and the inertia change with fill)."""
    if vehicle == "paper-table1":
        return [
            nominal_scenario(vehicle),
            nominal_scenario(vehicle, variant="offset"),
            nominal_scenario(vehicle, variant="steps"),
        ]
    return [nominal_scenario(vehicle), nominal_scenario(vehicle, variant="low_fill")]


def nominal_scenario(
    vehicle: str, seed: int = 101, duration_s: float | None = None, variant: str = "rest"
) -> Scenario:
    """The tuning scenario: hover, steps and short legs flown from waypoints, its own
    wind/load seed and a short pump run. Shares no trajectory with ``paper``/``spray``.
    ``variant``: ``rest`` (start on the reference), ``offset`` (start off it) and
    ``steps`` (1 m position steps and a yaw step instead of the waypoints), Table-1
    vehicle; ``low_fill`` (sprayer with 3 L left)."""
    params = _load_vehicle(vehicle)
    reference = (
        _NOMINAL_STEPS
        if variant == "steps"
        else CsvReference.from_text(_NOMINAL_WAYPOINTS, name="nominal-waypoints")
    )
    if vehicle == "paper-table1":
        from vehicle_mock.plant import PaperScenarioLoads

        params = _with_tank(params, **PAPER_TANK)
        # same kind of loads as the paper, other amplitudes, phases and timing
        loads = PaperScenarioLoads(
            slosh_force_amplitude_n=(0.1, -0.05),
            slosh_force_frequency_radps=(0.3, 0.5),
            slosh_torque_amplitude_nm=(0.05, -0.06),
            slosh_torque_frequency_radps=(0.5, 0.3),
            d_r_n=(-4.0, 3.0, 0.0),
            tau_0_nm=(0.0, -0.8, 0.2),
            switch_on_y_s=3.0,
            switch_to_bias_s=12.0,
            late_bias_n=-0.5,
            late_bias_nm=0.5,
            mass_steps_kg=((0.0, 4.0), (8.0, 2.5), (16.0, 1.5)),
        )
        sensor = TankLevelSensorModel(rate_hz=10.0, noise_std_l=0.05, quantisation_l=0.02)
        duration = reference.duration_s + 2.0 if duration_s is None else duration_s
        liquid0 = loads.liquid_mass_kg(0.0)
        start = (
            InitialState.from_xi(_NOMINAL_OFFSET_XI + _AT_TWO_METRES, liquid_mass_kg=liquid0)
            if variant == "offset"
            else InitialState(position_enu_m=(0.0, 0.0, 2.0), liquid_mass_kg=liquid0)
        )  # fmt: skip
        return Scenario(
            name="nominal_paper" if variant == "rest" else f"nominal_paper_{variant}",
            description="Tuning scenario for the Table-1 vehicle (waypoint steps, own loads)",
            vehicle=params,
            reference=reference,
            duration_s=duration,
            initial_state=start,
            loads=_scripted_loads(loads),
            liquid_mass_schedule=loads.liquid_mass_kg,
            extra_truth=_scripted_slosh_truth(loads),
            level_sensor=sensor,
            tank_estimator=tank_estimator_config(
                params, sensor, initial_liquid_kg=liquid0, jump_reanchor_count=3
            ),
            mass_event_times_s=(8.0, 16.0),
            seed=seed + {"rest": 0, "offset": 1, "steps": 2}[variant],
            tilt_max_rad=math.radians(45.0),
        )
    params = _with_wind(params, (-1.0, 1.5, 0.0), (1.0, 1.0, 0.3), 3.0)
    scenario = _spray_like(
        "nominal_spray" if variant == "rest" else f"nominal_spray_{variant}",
        "Tuning scenario for the sprayer (waypoint steps, own wind seed)",
        reference, params, seed + (1 if variant == "low_fill" else 0), 200.0, duration_s,
        (0.0, 0.0, 2.0), 0.0,
    )  # fmt: skip
    if variant == "low_fill":
        scenario = replace(scenario, initial_state=replace(scenario.initial_state,
                                                           liquid_mass_kg=3.0))  # fmt: skip
    return scenario


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper": paper_scenario,
    "spray": spray_scenario,
    "nominal_paper": lambda **kw: nominal_scenario("paper-table1", **kw),
    "nominal_spray": lambda **kw: nominal_scenario("sprayer-30kg", **kw),
    "nominal_paper_offset": lambda **kw: nominal_scenario("paper-table1", variant="offset", **kw),
    "nominal_paper_steps": lambda **kw: nominal_scenario("paper-table1", variant="steps", **kw),
    "nominal_spray_low_fill": lambda **kw: nominal_scenario(
        "sprayer-30kg", variant="low_fill", **kw
    ),
}
