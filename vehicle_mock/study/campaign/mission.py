"""The campaign's evaluation mission: a short spray field with scripted events.

Three 30 m lines 6 m apart on a heading of 0.5 rad (28.6 deg), 4 m/s on the lines,
headland turns of 3 m radius, 2.5 m above ground, about 38 s; the run starts at
the first line's run-up on its heading (no transit). Kept apart from the tuning
missions (``nominal_spray*``: waypoints and steps) and from ``spray`` (a 50 m x 62 m
field at 5 m/s on heading 0).

Events, each with a recovery window of :data:`EVENT_WINDOW_S`:

* the pump switching on and off at every line's ends (``pump``);
* a scripted liquid dump of :data:`DUMP_FRACTION` of the tank 3 s into the second
  line (``mass``: a mass step the level sensor and the estimator see);
* a gust step: a world force of :data:`GUST_STEP_N` across the third line from
  2.5 s into it, held :data:`GUST_HOLD_S` (``gust``; about what a +6 m/s gust adds
  to the drag at 6 m/s steady wind).

The cell's perturbations that act on the plant (fill, inertia, wind) are built
into the scenario here; the ones that act on the controller and the link are
arguments of ``simulate_setpoint`` (:mod:`.run`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.missions import SprayPass
from offboard.missions.spray_pass import SprayPassConfig
from vehicle_mock.study.campaign.grid import Cell
from vehicle_mock.study.scenario import InitialState, Scenario
from vehicle_mock.study.scenario_catalogue import pump_switch_times
from vehicle_mock.study.sensing import TankLevelSensorModel
from vehicle_mock.study.vehicle import tank_estimator_config

if TYPE_CHECKING:
    from vehicle_mock.plant import ExternalLoads, PlantState

VEHICLE = "sprayer-30kg"
HEADING_RAD = 0.5
LINE_SPACING_M = 6.0
LINE_LENGTH_M = 30.0
LINES = 3
SPEED_MPS = 4.0
ALTITUDE_M = 2.5
MAX_ACCEL_MPS2 = 2.0
EVENT_WINDOW_S = 2.0
DUMP_FRACTION = 0.4
DUMP_INTO_LINE_S = 3.0  # into the second line
GUST_STEP_N = 25.0
GUST_INTO_LINE_S = 2.5  # into the third line
GUST_HOLD_S = 4.0
# wind blows towards 100 deg left of the lines' heading (mostly across them)
WIND_DIRECTION_RAD = HEADING_RAD + math.radians(100.0)
GUST_STD_PER_MPS = (0.25, 0.25, 0.08)  # gust std dev per m/s of steady wind, ENU
GUST_TIME_CONSTANT_S = 2.0


def field_config(start_z_m: float = ALTITUDE_M) -> SprayPassConfig:
    u = np.array([math.cos(HEADING_RAD), math.sin(HEADING_RAD)])
    w = np.array([-u[1], u[0]])
    run_up = SPEED_MPS**2 / (2 * MAX_ACCEL_MPS2) + 1.0  # SprayPass's run-up (1 m margin)
    start = w * (0.5 * LINE_SPACING_M) - u * run_up
    return SprayPassConfig(
        origin_enu_m=(0.0, 0.0),
        width_m=LINES * LINE_SPACING_M,
        length_m=LINE_LENGTH_M,
        heading_rad=HEADING_RAD,
        line_spacing_m=LINE_SPACING_M,
        speed_mps=SPEED_MPS,
        altitude_m=ALTITUDE_M,
        start_enu_m=(float(start[0]), float(start[1]), start_z_m),
        initial_yaw_rad=HEADING_RAD,
        max_accel_mps2=MAX_ACCEL_MPS2,
        hold_s=1.0,
    )


@dataclass(frozen=True)
class CampaignEvents:
    pump_s: tuple[float, ...]
    mass_s: float
    gust_s: float
    gust_force_world_n: tuple[float, float, float]

    def by_type(self) -> dict[str, tuple[float, ...]]:
        return {"pump": self.pump_s, "mass": (self.mass_s,), "gust": (self.gust_s,)}

    @property
    def all_s(self) -> tuple[float, ...]:
        return tuple(sorted((*self.pump_s, self.mass_s, self.gust_s)))


def mission_events(reference: SprayPass) -> CampaignEvents:
    switches = pump_switch_times(reference)
    ons = switches[0::2]
    if len(ons) < 3:
        raise ValueError(f"the field has {len(ons)} spray lines, the events need 3")
    # across the third line: its direction is the first line's reversed twice = u
    u = np.array([math.cos(HEADING_RAD), math.sin(HEADING_RAD), 0.0])
    left = np.array([-u[1], u[0], 0.0])
    force = tuple(float(v) for v in GUST_STEP_N * left)
    return CampaignEvents(
        pump_s=tuple(switches),
        mass_s=ons[1] + DUMP_INTO_LINE_S,
        gust_s=ons[2] + GUST_INTO_LINE_S,
        gust_force_world_n=force,  # type: ignore[arg-type]
    )


class ForceStep:
    """World force ``force`` from ``t0`` for ``hold_s`` (a picklable load source)."""

    # depends on time alone: the setpoint loop need not build a fresh plant state for it
    reads_state = False

    def __init__(
        self, t0_s: float, hold_s: float, force_world_n: tuple[float, float, float]
    ) -> None:
        from vehicle_mock.plant import ExternalLoads

        self.t0_s = t0_s
        self.t1_s = t0_s + hold_s
        self.loads = ExternalLoads(force_world_n=np.array(force_world_n))

    def __call__(self, t_s: float, state: PlantState) -> ExternalLoads | None:
        return self.loads if self.t0_s <= t_s < self.t1_s else None


def wind_params(speed_mps: float) -> dict[str, object]:
    steady = (
        speed_mps * math.cos(WIND_DIRECTION_RAD),
        speed_mps * math.sin(WIND_DIRECTION_RAD),
        0.0,
    )
    gust = tuple(s * speed_mps for s in GUST_STD_PER_MPS)
    return {
        "steady_enu_mps": steady,
        "gust_std_enu_mps": gust,
        "gust_time_constant_s": GUST_TIME_CONSTANT_S,
    }


def campaign_vehicle(cell: Cell) -> Any:
    """The sprayer with the cell's plant perturbations: inertia scaled, wind."""
    from vehicle_mock.plant import load_vehicle
    from vehicle_mock.plant.vehicle_config import WindParams

    params = load_vehicle(VEHICLE)
    inertia = np.asarray(params.airframe.inertia_kgm2, dtype=float) * cell.inertia_scale
    airframe = params.airframe.model_copy(update={"inertia_kgm2": inertia.tolist()})
    wind = WindParams(**wind_params(cell.wind_mps))  # type: ignore[arg-type]
    return params.model_copy(update={"airframe": airframe, "wind": wind})


def campaign_scenario(cell: Cell, seed: int, duration_s: float | None = None) -> Scenario:
    """The mission on the cell's plant, its seed driving gusts, sensor noise and slosh."""
    params = campaign_vehicle(cell)
    reference = SprayPass(field_config())
    events = mission_events(reference)
    liquid0 = cell.fill * params.tank.capacity_l * params.tank.liquid_density_kgpm3 / 1000.0
    sensor = TankLevelSensorModel(rate_hz=5.0, noise_std_l=0.15, quantisation_l=0.1)
    cfg = field_config()
    duration = reference.duration_s if duration_s is None else float(duration_s)
    return Scenario(
        name="campaign_field",
        description=(
            "Campaign field: 3 x 30 m lines at 4 m/s, heading 0.5 rad, pump on the lines, "
            f"a {DUMP_FRACTION:.0%} liquid dump and a {GUST_STEP_N:g} N gust step"
        ),
        vehicle=params,
        reference=reference,
        duration_s=duration,
        initial_state=InitialState(
            position_enu_m=cfg.start_enu_m,
            euler_rad=(0.0, 0.0, HEADING_RAD),
            liquid_mass_kg=liquid0,
        ),
        loads=ForceStep(events.gust_s, GUST_HOLD_S, events.gust_force_world_n),
        pump_flow_lpm=params.discharge.pump_max_flow_lpm,
        level_sensor=sensor,
        # the dump is a real level jump: believe three agreeing readings
        tank_estimator=tank_estimator_config(
            params, sensor, initial_liquid_kg=liquid0, jump_reanchor_count=3
        ),
        mass_event_times_s=events.all_s,
        event_window_s=EVENT_WINDOW_S,
        control_hz=200.0,
        seed=seed,
        tilt_max_rad=math.radians(35.0),
        metadata={"events": events, "cell": cell.key},
    )
