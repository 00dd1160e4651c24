"""The flight tick, table-driven: hand-made states and snapshots on a fake clock, no
vehicle, no event loop. The profile is ``configs/sim-px4`` flying a short hover."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard import wire
from offboard.app.controllers import build_flight_tick, controller_for
from offboard.app.supervisor import DISARM_DELAY_S, Do, EngageStatus, Outcome, Snapshot
from offboard.app.tick import (
    AIRBORNE_HEIGHT_M,
    DT_BOUNDS,
    EMPTY_TANK_L,
    FlightTick,
    TankLevel,
    TickInput,
    TickOutput,
)
from offboard.control import Channels, ControlInput
from offboard.estimation import GRAVITY_MPS2
from offboard.frames import quat_enu_flu_to_ned_frd, quat_from_euler, quat_to_rotation_matrix
from offboard.profile import Profile, apply_overrides, load_profile
from offboard.state import VehicleState
from offboard.wire import ARDUPILOT, PX4, StackTraits

REPO = Path(__file__).resolve().parents[3]

PERIOD_S = 0.01  # sim-px4: control.rate_hz = 100
PRESTREAM_S = 1.5  # sim-px4: autopilot.offboard_prestream_s
CAPACITY_L = 16.0  # sim-px4: tank.capacity_l
# distinct actions, so that a test sees which failsafe answered
SHORT_HOVER = (
    "mission.kind=hover",
    "mission.hover.duration_s=2.0",
    "mission.hover.pump_on=true",
    "failsafe.on_control_fault=hold",
    "failsafe.on_link_degraded=return",
)
IN_FLIGHT = {"armed": True, "engaged": True, "engage": EngageStatus.DONE}


def make_profile(*assignments: str) -> Profile:
    return apply_overrides(load_profile(REPO / "configs" / "sim-px4"), [*SHORT_HOVER, *assignments])


def make_tick(
    profile: Profile | None = None, controller: object = "pid", traits: StackTraits = PX4
) -> FlightTick:
    profile = profile or make_profile()
    law = controller_for(profile, controller) if isinstance(controller, str) else controller
    return build_flight_tick(profile, law, traits)  # type: ignore[arg-type]


def vehicle(z: float = 0.0, vz: float = 0.0, yaw: float = 0.0, t: float = 0.0) -> VehicleState:
    return VehicleState(
        t,
        t,
        np.array([0.0, 0.0, z]),
        np.array([0.0, 0.0, vz]),
        quat_from_euler(0.0, 0.0, yaw),
        np.zeros(3),
        t,
    )


def tick_at(
    tick: FlightTick,
    now: float,
    state: VehicleState | None = None,
    levels: tuple[TankLevel, ...] = (),
    link_problem: str | None = None,
    **fields: object,
) -> TickOutput:
    fields.setdefault("wall_s", now)
    fields.setdefault("armed", False)
    snapshot = Snapshot(now=now, **fields)  # type: ignore[arg-type]
    return tick.update(
        TickInput(snapshot, state or vehicle(t=now), levels, link_problem=link_problem)
    )


def take_off(tick: FlightTick, state: VehicleState | None = None) -> tuple[TickOutput, float]:
    """Pre-stream, engage and take off; the take-off tick's output and its time."""
    state = state or vehicle()
    assert tick_at(tick, 0.0, state).do is Do.PRESTREAM
    assert tick_at(tick, PRESTREAM_S, state).do is Do.START_ENGAGE
    running = tick_at(tick, PRESTREAM_S + PERIOD_S, state, engage=EngageStatus.RUNNING)
    assert running.do is Do.PRESTREAM
    t0 = PRESTREAM_S + 2 * PERIOD_S
    out = tick_at(tick, t0, state, **IN_FLIGHT)
    assert out.do is Do.TAKE_OFF
    return out, t0


class Recorder:
    """A hover force law that keeps what it was handed."""

    channels = Channels.TRANSLATIONAL

    def __init__(self) -> None:
        self.inputs: list[ControlInput] = []

    def reset(self) -> None:
        pass

    def step(self, inp: ControlInput) -> np.ndarray:
        self.inputs.append(inp)
        return inp.mass_kg * np.array([0.0, 0.0, GRAVITY_MPS2])

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return {}


class Answers(Recorder):
    """A law that answers with a fixed force (or raises) once the flight is under way."""

    def __init__(self, force: object) -> None:
        super().__init__()
        self.force = force
        self.armed = False

    def step(self, inp: ControlInput) -> np.ndarray:
        if not self.armed:
            return super().step(inp)
        if isinstance(self.force, Exception):
            raise self.force
        return np.asarray(self.force, dtype=float)


def tilt_rad(q_frd_to_ned: np.ndarray) -> float:
    return math.acos(min(1.0, float(quat_to_rotation_matrix(q_frd_to_ned)[2, 2])))


# --- phases ---------------------------------------------------------------------------


def test_prestream_sends_a_level_idle_target_at_the_first_heading_and_records_it():
    tick = make_tick()
    out = tick_at(tick, 0.0, vehicle(yaw=0.7))
    assert out.do is Do.PRESTREAM and out.phase == "prestream"
    assert out.target is not None and out.command is not None
    assert out.target.thrust == 0.0  # on the ground: no thrust
    level = quat_enu_flu_to_ned_frd(quat_from_euler(0.0, 0.0, 0.7))
    np.testing.assert_allclose(out.target.q_frd_to_ned, level, atol=1e-12)
    assert out.target.type_mask == wire.BODY_RATES_IGNORE
    assert out.row is not None
    assert out.row["phase"] == "prestream" and out.row["t_s"] == 0.0
    assert out.row["thrust_norm"] == 0.0
    assert out.reference is None and not out.took_off
    # the idle heading is the first one seen, not today's
    later = tick_at(tick, 0.5, vehicle(yaw=-0.4))
    assert later.target is not None
    np.testing.assert_allclose(later.target.q_frd_to_ned, level, atol=1e-12)


def test_engage_starts_after_the_prestream_time_and_still_idles():
    tick = make_tick()
    assert tick_at(tick, 0.0).do is Do.PRESTREAM
    assert tick_at(tick, PRESTREAM_S - 0.01).do is Do.PRESTREAM
    out = tick_at(tick, PRESTREAM_S)
    assert out.do is Do.START_ENGAGE
    assert out.target is not None and out.target.thrust == 0.0
    assert out.row is not None and out.row["phase"] == "prestream"


def test_take_off_is_handled_in_its_own_tick_and_flying_follows():
    tick = make_tick()
    out, t0 = take_off(tick)
    assert out.took_off and out.flight_time_s == 0.0
    assert out.reference is not None and out.target is not None and out.command is not None
    assert out.phase == "climb"
    assert any(kind == "engaged" for _, kind, _ in out.events)
    assert out.row is not None and out.row["phase"] == "climb" and out.row["t_s"] == 0.0
    assert tick.plan is not None and tick.plan.ground_z_m == 0.0
    nxt = tick_at(tick, t0 + PERIOD_S, vehicle(t=t0 + PERIOD_S), **IN_FLIGHT)
    assert nxt.do is Do.FLY and not nxt.took_off
    assert nxt.flight_time_s == pytest.approx(PERIOD_S)
    assert nxt.target is not None and nxt.row is not None


def test_the_take_off_ground_is_where_the_vehicle_stands():
    tick = make_tick()
    take_off(tick, vehicle(z=12.0))
    assert tick.plan is not None and tick.plan.ground_z_m == 12.0


# --- the clock ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("gap_s", "dt_s"),
    [
        (PERIOD_S, PERIOD_S),
        (0.5 * PERIOD_S, 0.5 * PERIOD_S),
        (0.001, DT_BOUNDS[0] * PERIOD_S),  # early tick
        (0.0, DT_BOUNDS[0] * PERIOD_S),  # the same clock reading twice
        (0.2, DT_BOUNDS[1] * PERIOD_S),  # late tick
    ],
)
def test_one_bounded_dt_per_tick_from_the_loop_clock(gap_s, dt_s):
    law = Recorder()
    tick = make_tick(controller=law)
    _, t0 = take_off(tick)
    law.inputs.clear()
    out = tick_at(tick, t0 + gap_s, vehicle(), **IN_FLIGHT)
    assert out.do is Do.FLY
    assert len(law.inputs) == 1  # the law runs once per tick
    assert law.inputs[0].dt_s == pytest.approx(dt_s)
    assert tick.dt_s == pytest.approx(dt_s)


def test_the_first_tick_takes_one_period():
    tick = make_tick()
    tick_at(tick, 123.0)
    assert tick.dt_s == PERIOD_S


# --- the pump -------------------------------------------------------------------------


def in_mission(tick: FlightTick, t0: float) -> float:
    assert tick.plan is not None
    return t0 + tick.plan.t_mission_start_s + 0.1


def test_pump_runs_over_the_field_only_while_airborne():
    tick = make_tick()
    _, t0 = take_off(tick)
    assert not tick.pump_on  # the climb does not spray
    t = in_mission(tick, t0)
    out = tick_at(tick, t, vehicle(z=2.5, t=t), **IN_FLIGHT)
    assert out.phase == "mission" and out.reference is not None and out.reference.pump_on
    assert out.pump_on is True and tick.pump_on
    assert any(kind == "pump" for _, kind, _ in out.events)
    # unchanged: nothing to switch
    again = tick_at(tick, t + PERIOD_S, vehicle(z=2.5), **IN_FLIGHT)
    assert again.pump_on is None and tick.pump_on
    low = tick_at(tick, t + 2 * PERIOD_S, vehicle(z=AIRBORNE_HEIGHT_M - 0.01), **IN_FLIGHT)
    assert low.do is Do.FLY and low.pump_on is False and not tick.pump_on
    up = tick_at(tick, t + 3 * PERIOD_S, vehicle(z=AIRBORNE_HEIGHT_M + 0.01), **IN_FLIGHT)
    assert up.pump_on is True


def test_pump_stops_for_good_once_the_tank_is_empty():
    tick = make_tick()
    _, t0 = take_off(tick)
    t = in_mission(tick, t0)
    assert tick_at(tick, t, vehicle(z=2.5), **IN_FLIGHT).pump_on is True
    # the first reading anchors the estimate: nearly dry
    t += PERIOD_S
    out = tick_at(tick, t, vehicle(z=2.5), (TankLevel(t, 0.04, "fuel_status"),), **IN_FLIGHT)
    assert out.mass is not None and out.mass.liquid_volume_l <= EMPTY_TANK_L
    assert out.pump_on is False and not tick.pump_on
    assert out.row is not None and out.row["pump_cmd"] == 0.0
    # the last litres slosh: readings a little above empty must not start it again
    switched = []
    for k, volume_l in enumerate([0.07, 0.09, 0.06, 0.08, 0.1, 0.05]):
        t += PERIOD_S
        out = tick_at(
            tick, t, vehicle(z=2.5), (TankLevel(t, volume_l, "fuel_status"),), **IN_FLIGHT
        )
        assert out.do is Do.FLY, k
        switched.append(out.pump_on)
    assert not tick.pump_on and True not in switched, switched


# --- touchdown ------------------------------------------------------------------------


def test_touchdown_ramps_the_thrust_down_then_lands_disarms_and_completes():
    tick = make_tick()
    _, t0 = take_off(tick)
    plan = tick.plan
    assert plan is not None
    # the last of the descent, flown by the law
    t = t0 + plan.t_land_end_s - 0.05
    flown = tick_at(tick, t, vehicle(z=0.1), **IN_FLIGHT)
    assert flown.do is Do.FLY and flown.phase == "land" and flown.command is not None
    last_thrust = flown.command.thrust_norm
    assert last_thrust > 0.1
    # landed phase of the plan, low and still
    t = t0 + plan.t_land_end_s + 0.01
    out = tick_at(tick, t, vehicle(z=0.05), **IN_FLIGHT)
    assert out.do is Do.TOUCHDOWN and out.phase == "landed"
    assert any(kind == "touchdown" for _, kind, _ in out.events)
    thrusts = []
    dos = []
    while out.do is Do.TOUCHDOWN:
        assert out.target is not None and out.command is not None
        assert np.allclose(out.command.force_world_n, 0.0)  # no control law on the ground
        assert tilt_rad(out.target.q_frd_to_ned) < 1e-6  # level
        thrusts.append(out.target.thrust)
        t += PERIOD_S
        out = tick_at(tick, t, vehicle(z=0.05), **IN_FLIGHT)
    assert thrusts[0] < last_thrust
    assert all(b <= a for a, b in itertools.pairwise(thrusts))
    assert out.do is Do.LANDED and thrusts[-1] < 0.05 * last_thrust
    landed_at = t
    while out.do is Do.LANDED:
        assert out.target is not None and out.target.thrust == 0.0
        t += PERIOD_S
        out = tick_at(tick, t, vehicle(z=0.05), **IN_FLIGHT)
        dos.append(out.do)
    assert out.do is Do.DISARM and t - landed_at > DISARM_DELAY_S
    assert out.target is not None and out.target.thrust == 0.0  # still streaming idle
    out = tick_at(tick, t + PERIOD_S, vehicle(z=0.05), **{**IN_FLIGHT, "armed": False})
    assert out.do is Do.COMPLETE and out.decision.outcome is Outcome.COMPLETED
    assert any(kind == "completed" for _, kind, _ in out.events)


def test_low_and_still_before_the_landing_is_not_a_touchdown():
    tick = make_tick()
    _, t0 = take_off(tick)
    t = in_mission(tick, t0)
    out = tick_at(tick, t, vehicle(z=0.05), **IN_FLIGHT)
    assert out.do is Do.FLY and out.command is not None
    assert np.linalg.norm(out.command.force_world_n) > 0.0


# --- the final guard ------------------------------------------------------------------


@pytest.mark.parametrize(
    "force",
    [
        [math.nan, 0.0, 300.0],
        [0.0, 0.0, math.inf],
        [0.0, 300.0],  # not three channels
        ZeroDivisionError("a bug in the law"),
    ],
    ids=["nan", "inf", "shape", "raises"],
)
def test_a_control_law_fault_hands_back_and_sends_nothing(force):
    law = Answers(force)
    tick = make_tick(controller=law)
    _, t0 = take_off(tick)
    law.armed = True
    out = tick_at(tick, t0 + PERIOD_S, vehicle(z=1.0), **IN_FLIGHT)
    assert out.do is Do.HAND_BACK
    assert out.decision.action == "hold"  # failsafe.on_control_fault
    assert out.decision.outcome is Outcome.HANDED_BACK
    assert out.target is None and out.command is None and out.row is None


@pytest.mark.parametrize(
    "force", [[0.0, 0.0, 1e9], [0.0, 0.0, -1e9], [1e9, 0.0, 0.0], [1e300, 1e300, 1e300]]
)
def test_a_huge_force_is_flown_saturated_within_the_limits(force):
    profile = make_profile()
    law = Answers(force)
    tick = make_tick(profile, law)
    _, t0 = take_off(tick)
    law.armed = True
    out = tick_at(tick, t0 + PERIOD_S, vehicle(z=1.0), **IN_FLIGHT)
    assert out.do is Do.FLY and out.target is not None
    assert profile.limits.min_thrust_norm - 1e-9 <= out.target.thrust
    assert out.target.thrust <= profile.limits.max_thrust_norm + 1e-9
    assert tilt_rad(out.target.q_frd_to_ned) <= profile.limits.max_tilt_rad + 1e-6


class OverdrivenStack(StackTraits):
    """A stack whose thrust meaning triples ours: the guard must catch what comes out."""

    def thrust_to_wire(self, thrust_norm: float) -> float:
        return 3.0 * thrust_norm


def test_the_final_guard_hands_back_an_out_of_limit_setpoint():
    overdriven = OverdrivenStack(**{f: getattr(PX4, f) for f in PX4.__dataclass_fields__})
    tick = make_tick(controller=Recorder(), traits=overdriven)
    out, _ = take_off_guarded(tick)
    assert out.do is Do.HAND_BACK
    assert out.decision.action == "hold" and "setpoint guard" in out.decision.reason
    assert out.target is None and out.command is None and out.row is None


def take_off_guarded(tick: FlightTick) -> tuple[TickOutput, float]:
    state = vehicle()
    tick_at(tick, 0.0, state)
    tick_at(tick, PRESTREAM_S, state)
    t0 = PRESTREAM_S + PERIOD_S
    return tick_at(tick, t0, state, **IN_FLIGHT), t0


def test_idle_hover_thrust_beyond_the_limit_is_never_sent():
    # taking over in the air an underpowered vehicle: its hover thrust is beyond the limit
    profile = make_profile(
        "flight.arming=pilot", "flight.takeoff=airborne", "flight.landing=hold",
        "vehicle.max_thrust_n=300",
    )  # fmt: skip
    tick = make_tick(profile)
    out = tick_at(tick, 0.0, vehicle(z=5.0), armed=True)
    assert out.do is Do.HAND_BACK and out.target is None and out.row is None
    assert "setpoint guard" in out.decision.reason
    # nothing was armed by us: nothing to hand back
    assert out.decision.outcome is Outcome.ABORTED and out.decision.action is None


# --- hand-back ------------------------------------------------------------------------


def test_a_link_problem_in_the_air_hands_back_with_the_link_action():
    tick = make_tick()
    _, t0 = take_off(tick)
    out = tick_at(
        tick, t0 + PERIOD_S, vehicle(z=1.0), link_problem="round trip 900 ms", **IN_FLIGHT
    )
    assert out.do is Do.HAND_BACK
    assert out.decision.action == "return"  # failsafe.on_link_degraded
    assert out.decision.outcome is Outcome.HANDED_BACK
    assert out.decision.reason == "round trip 900 ms"
    assert out.target is None and out.row is None


def test_a_link_problem_before_arming_does_not_end_the_prestream():
    tick = make_tick()
    out = tick_at(tick, 0.0, link_problem="round trip 900 ms")
    assert out.do is Do.PRESTREAM and out.target is not None


@pytest.mark.parametrize("engage", [EngageStatus.NOT_STARTED, EngageStatus.RUNNING])
def test_a_stop_before_arming_aborts_and_hands_nothing_back(engage):
    tick = make_tick()
    tick_at(tick, 0.0)
    if engage is EngageStatus.RUNNING:
        assert tick_at(tick, PRESTREAM_S).do is Do.START_ENGAGE
    out = tick_at(tick, PRESTREAM_S + PERIOD_S, engage=engage, stop_reason="signal SIGINT")
    assert out.do is Do.HAND_BACK
    assert out.decision.outcome is Outcome.ABORTED and out.decision.action is None
    assert out.target is None and out.row is None


def test_a_stop_in_the_air_hands_back_with_the_interrupt_action():
    tick = make_tick()
    _, t0 = take_off(tick)
    out = tick_at(tick, t0 + PERIOD_S, vehicle(z=1.0), stop_reason="signal SIGTERM", **IN_FLIGHT)
    assert out.do is Do.HAND_BACK and out.decision.action == "hold"  # failsafe.on_interrupt
    assert out.decision.outcome is Outcome.HANDED_BACK and out.target is None


# --- the stack's traits ---------------------------------------------------------------

FEED_FORWARD = ("control.attitude_lag=fixed", "control.rate_feedforward=true")


@pytest.mark.parametrize(
    ("traits", "type_mask", "reach"),
    [
        (PX4, wire.BODY_ROLL_RATE_IGNORE | wire.BODY_PITCH_RATE_IGNORE, False),
        (ARDUPILOT, 0, True),
    ],
    ids=["px4", "ardupilot"],
)
def test_rate_feed_forward_goes_out_in_the_stack_type_mask(traits, type_mask, reach):
    profile = make_profile(*FEED_FORWARD)
    tick = make_tick(profile, traits=traits)
    assert tick.step.rates_reach_attitude_loop is reach
    lag = tick.step.lag
    # the stack's attitude loop takes the rates: the lead is the delay alone
    assert tick.step.lead_s() == pytest.approx(
        lag.delay_s if reach else lag.time_constant_s + lag.delay_s
    )
    out, _ = take_off(tick)
    assert out.target is not None and out.target.body_rate_frd_radps is not None
    assert out.target.type_mask == type_mask
    assert out.target.rate_ignore_mask == traits.rate_ignore_mask


@pytest.mark.parametrize("traits", [PX4, ARDUPILOT], ids=["px4", "ardupilot"])
def test_without_feed_forward_every_stack_ignores_the_rates(traits):
    tick = make_tick(traits=traits)
    out, _ = take_off(tick)
    assert out.target is not None and out.target.body_rate_frd_radps is None
    assert out.target.type_mask == wire.BODY_RATES_IGNORE


def test_wire_bits_are_mavlink_attitude_target_typemask():
    assert wire.BODY_ROLL_RATE_IGNORE == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    assert wire.BODY_PITCH_RATE_IGNORE == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    assert wire.BODY_YAW_RATE_IGNORE == mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE


# --- what the law is handed -----------------------------------------------------------


@pytest.mark.parametrize("volume_l", [4.0, 12.0])
def test_fill_fraction_is_liquid_volume_over_tank_capacity(volume_l):
    law = Recorder()
    tick = make_tick(controller=law)
    state = vehicle()
    tick_at(tick, 0.0, state, (TankLevel(0.0, volume_l, "fuel_status"),))
    take_off(tick, state)
    inp = law.inputs[-1]
    estimate = tick.tank_estimator.estimate
    assert inp.fill_fraction == pytest.approx(estimate.liquid_volume_l / CAPACITY_L)
    assert inp.fill_fraction == pytest.approx(volume_l / CAPACITY_L, abs=0.01)
    assert inp.mass_kg == pytest.approx(18.0 + estimate.liquid_mass_kg)  # sim-px4: 18 kg dry


# --- a field's refill stop ------------------------------------------------------------


def test_a_field_tank_running_dry_mid_line_hands_back_with_the_breakpoint(tmp_path):
    from offboard.app.mission_factory import FieldSite, build_plan
    from tests.offboard.app.test_field_mission import _profile
    from tests.offboard.missions.fields.field_files import ORIGIN, write_rect_kml

    write_rect_kml(tmp_path)
    profile = load_profile(_profile(tmp_path, 'kind = "field"\nfield = "rect.kml"\n'))
    coverage = FieldSite(profile).place(ORIGIN, np.zeros(3), start_xy=(0.0, 0.0))
    tick = make_tick(profile)
    tick.plan_for = lambda state, ground_z_m: build_plan(profile, state, ground_z_m, coverage)[0]
    _, t0 = take_off(tick)
    plan = tick.plan
    assert plan is not None and plan.on_empty == "return"
    # spraying, a second into a line and a second from its end, 40 s into the lines
    spraying = [t for t in np.arange(0.0, plan.duration_s, 0.1) if plan.sample(t).pump_on]
    third = next(
        t
        for t in spraying
        if t > spraying[0] + 40.0 and plan.sample(t - 1.0).pump_on and plan.sample(t + 1.0).pump_on
    )
    here = plan.sample(third).position_enu_m
    state = vehicle(z=3.0, t=t0 + third)
    state.position_enu_m[:] = here
    out = tick_at(tick, t0 + third, state, **IN_FLIGHT)
    assert out.do is Do.FLY and tick.pump_on
    t = t0 + third + PERIOD_S
    out = tick_at(tick, t, state, (TankLevel(t, 0.04, "fuel_status"),), **IN_FLIGHT)
    assert out.do is Do.HAND_BACK
    assert out.decision.action == "return"
    assert "tank empty at line" in out.decision.reason and "--resume" in out.decision.reason
    assert not tick.pump_on
    assert out.breakpoint is not None
    line, along = out.breakpoint
    piece = coverage.pieces[line]
    assert along == pytest.approx(float(np.dot(here[:2] - piece.start, piece.direction)), abs=0.05)
    assert any(kind == "breakpoint" for _, kind, _ in out.events)
