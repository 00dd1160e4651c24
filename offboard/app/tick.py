"""One tick of the flight, pure: what the vehicle did in, what to do about it out.

PX4 keeps ``PositionControl`` apart from the module that feeds it; this is our
``PositionControl`` for the whole tick. The field process (:mod:`offboard.app.flight`),
the study's setpoint loop and so the campaign and the fair tuning all drive the same
:class:`FlightTick` with the same profile: they differ only in where the state comes
from and where the command goes. One call per tick::

    TickInput (clock, state, telemetry ages, heartbeat, side tasks, tank readings)
      -> one dt
      -> heights against the take-off ground, offset from the start
      -> FlightSupervisor.step (once)        phases, failsafes, take-over, touchdown
      -> tank readings + pump model          the mass estimate
      -> pump policy                         on over the field, off in turns, at empty
      -> ControlStep.learn, then .compute    the law's attitude + thrust
      -> the stack's traits                  the wire's frames, thrust and type_mask
      -> check_setpoint                      the final guard
    TickOutput (decision, the target to send, pump switch, record row, events)

No asyncio, no I/O, no clock of its own: the table tests in
``tests/offboard/app/test_tick.py`` hold every transition.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.app.mission_factory import ground_height_m
from offboard.app.plan import FlightPlan, finite
from offboard.app.step import Command, ControlFault, ControlStep
from offboard.app.supervisor import Decision, Do, FlightSupervisor, Outcome, Snapshot
from offboard.control.excitation import ExcitationProgram, program_from
from offboard.estimation import MassEstimate, TankFault, TankMassEstimator
from offboard.frames import body_z_up, euler_from_quat, quat_from_euler
from offboard.missions import ReferenceSample
from offboard.profile import Profile
from offboard.state import VehicleState
from offboard.wire import AttitudeTarget, StackTraits, attitude_target, check_setpoint

# below this the tank counts as empty: the pump stops for good
EMPTY_TANK_L = 0.05
# above this height over the take-off ground the vehicle counts as airborne (the pump
# may run, the thrust map may learn)
AIRBORNE_HEIGHT_M = 0.3
# a round trip below this: the last setpoint sent is the one the autopilot flies
QUICK_LINK_S = 0.1
# the tick's dt stays within these multiples of the nominal period (a late or early
# tick must not make a derivative or an integrator jump)
DT_BOUNDS = (0.2, 5.0)


@dataclass(frozen=True)
class TankLevel:
    """One tank-level reading as it reached the flight (MAVLink or MQTT)."""

    stamp_s: float
    volume_l: float
    source: str


@dataclass(frozen=True)
class TickInput:
    """What the edge knows at one tick. ``snapshot`` carries the clock, the telemetry
    and heartbeat ages and the side tasks' progress; the tick adds the plan's part."""

    snapshot: Snapshot
    state: VehicleState
    tank_levels: Sequence[TankLevel] = ()
    home_enu_m: np.ndarray | None = None
    # the link's quality, judged at the edge (None: good enough)
    link_problem: str | None = None
    # the edge's own measure of the loop period, for the record (None: not known)
    period_s: float | None = None
    # the link's last measured round trip (control.link_delay_s = "measured" uses it)
    round_trip_s: float = math.nan
    # the attitude the autopilot reports it is flying (ATTITUDE_TARGET, ENU/FLU), if
    # fresh: what the envelope judges the attitude against (None: not reported)
    autopilot_attitude_target: np.ndarray | None = None


@dataclass
class TickOutput:
    """What the edge is to do after one tick."""

    decision: Decision
    flight_time_s: float
    phase: str  # the plan's phase in flight, else the supervisor's
    mass: MassEstimate | None = None
    reference: ReferenceSample | None = None
    command: Command | None = None
    # the setpoint to send (checked); None: send nothing this tick
    target: AttitudeTarget | None = None
    # the autopilot's own position loop flies this reference (no control law)
    position_target: ReferenceSample | None = None
    pump_on: bool | None = None  # switch the pump to this (None: leave it)
    took_off: bool = False
    lift_off_m: float | None = None  # position targets on the ground: climb this high first
    # the tank ran dry mid-field: (line index, metres along it) where spraying stopped
    breakpoint: tuple[int, float] | None = None
    row: dict[str, Any] | None = None
    events: list[tuple[float, str, str]] = field(default_factory=list)

    @property
    def do(self) -> Do:
        return self.decision.do


class FlightTick:
    """One flight's tick: :meth:`update` once per loop period."""

    def __init__(
        self,
        profile: Profile,
        step: ControlStep,
        tank_estimator: TankMassEstimator,
        traits: StackTraits,
        supervisor: FlightSupervisor,
        plan_for: Callable[[VehicleState, float], FlightPlan],
        pump_flow_lpm: Callable[[bool, float], float] | None = None,
        *,
        position_targets: bool = False,
    ) -> None:
        """``plan_for(state, ground_z_m)`` places the mission at take-off.
        ``pump_flow_lpm(on, ground_speed_mps)`` is the flow the stack's pump delivers for
        our command (the tank model's input; default: the profile's flow while on).
        ``position_targets``: the autopilot's own position controller flies (needs
        ``step.controller is None``)."""
        self.profile = profile
        self.step = step
        self.tank_estimator = tank_estimator
        self.traits = traits
        self.supervisor = supervisor
        self.plan_for = plan_for
        self.pump_flow_lpm = pump_flow_lpm or self._profile_pump_flow
        self.position_targets = position_targets
        self.period_s = 1.0 / profile.control.rate_hz
        self.plan: FlightPlan | None = None
        self.pump_on = False
        self.dt_s = self.period_s
        self.flight_time_s = 0.0
        self.tank_reported_l = math.nan
        self._last_now: float | None = None
        self._q_idle: np.ndarray | None = None
        self._stalled = False
        self._tank_ran_dry = False
        # the envelope's references: the last attitude setpoint sent and the last
        # reference position flown (None: none yet)
        self._q_sent: np.ndarray | None = None
        self._ref_position: np.ndarray | None = None
        # estimator resets taken out of the position (None: none yet), and the last
        # fresh sample the next one is judged against
        self.position_shift_enu_m: np.ndarray | None = None
        self._last_sample: VehicleState | None = None
        self._pending_events: list[tuple[str, str]] = []
        ex = profile.excitation
        self.excitation: ExcitationProgram | None = (
            None if ex is None else program_from(ex.starts_s, ex.amplitude_deg, ex.hold_s, ex.axes)
        )

    def _profile_pump_flow(self, on: bool, ground_speed_mps: float) -> float:
        return self.profile.tank.pump_flow_lpm if on else 0.0

    # --- the tick -------------------------------------------------------------------------

    def update(self, inp: TickInput) -> TickOutput:
        reset = self._reanchor(inp) if inp.snapshot.telemetry_fresh else None
        if self.position_shift_enu_m is not None:
            shifted = inp.state.position_enu_m - self.position_shift_enu_m
            inp = dataclasses.replace(
                inp, state=dataclasses.replace(inp.state, position_enu_m=shifted)
            )
        snap, state = inp.snapshot, inp.state
        supervisor = self.supervisor
        if reset is not None:
            action = self.profile.failsafe.on_position_reset
            if action == "reanchor":
                self._pending_events.append(("position_reset", f"{reset}: re-anchored"))
            else:
                self._pending_events.append(("position_reset", reset))
                reason = f"estimator reset: {reset}"
                out = self._hand_back(action, reason, outcome=Outcome.VEHICLE_NAVIGATION)
                self._events(out, self._take_pending())
                return out
        if snap.telemetry_fresh:
            self._advance_clock(snap.now)
        self.flight_time_s = supervisor.flight_time_s(snap.now)
        for level in inp.tank_levels:
            self.tank_reported_l = level.volume_l
        self.step.set_link_delay(inp.round_trip_s)
        if inp.link_problem is not None and supervisor.armed_once:
            return self._hand_back(self.profile.failsafe.on_link_degraded, inp.link_problem)
        plan = self.plan
        mass: MassEstimate | None = None
        if plan is not None and snap.telemetry_fresh:
            # in flight the supervisor judges the tank on this tick's estimate
            mass = self._update_mass(inp)
            snap = self._with_plan(snap, inp, plan, mass)
        decision = supervisor.step(snap)
        out = TickOutput(decision, self.flight_time_s, supervisor.phase.value, mass)
        self._events(out, self._take_pending())
        self._events(out, decision.events)
        do = decision.do
        if do in (Do.SKIP, Do.HAND_BACK):
            return out
        if self._q_idle is None:
            self._q_idle = quat_from_euler(0.0, 0.0, state.yaw_rad)
        if do is Do.RESTART_PRESTREAM:
            if not self._stalled:  # one event per stall, however many ticks it lasts
                self._event(out, "prestream", f"restarted: {decision.reason}")
            self._stalled = True
            out.phase = "prestream"
            idle = self.step.idle(quat_from_euler(0.0, 0.0, state.yaw_rad))
            return self._send(out, idle, inp, row=False)
        self._stalled = False
        if mass is None:
            mass = out.mass = self._update_mass(inp)
        if do in (Do.PRESTREAM, Do.START_ENGAGE):
            return self._prestream(out, mass, inp)
        if do is Do.TAKE_OFF:
            self._take_off(out, state, inp.home_enu_m, snap.mode_name)
        plan = self.plan
        assert plan is not None
        flight_t = self.flight_time_s
        out.phase = plan.phase(flight_t)
        ref = out.reference = plan.sample(flight_t)
        self._ref_position = ref.position_enu_m
        airborne = float(state.position_enu_m[2]) - plan.ground_z_m > AIRBORNE_HEIGHT_M
        was_dry = self._tank_ran_dry
        self._pump_policy(out, ref, mass, airborne)
        refill = self._tank_ran_dry and not was_dry and plan.on_empty is not None
        if refill and out.phase == "mission" and do is Do.FLY:
            return self._refill_stop(out, plan, state, flight_t)
        if do in (Do.TOUCHDOWN, Do.LANDED, Do.DISARM, Do.COMPLETE):
            hold_s = self.profile.flight.touchdown_hold_s
            out.phase = "landed"
            if do is Do.COMPLETE:
                self._event(out, "completed", decision.reason)
            return self._send(out, self.step.ground(self.dt_s, state.yaw_rad, hold_s), inp)
        self.step.learn(self.dt_s, state, mass, airborne)
        if self.step.controller is None:
            if not (finite(ref.position_enu_m) and finite(ref.velocity_enu_mps)):
                return self._hand_back(
                    self.profile.failsafe.on_control_fault, "non-finite position setpoint", out
                )
            out.position_target = ref
            out.row = self._row(out, inp)
            return out
        try:
            command = self.step.compute(self.dt_s, state, ref, mass)
        except ControlFault as exc:
            return self._hand_back(self.profile.failsafe.on_control_fault, str(exc), out)
        if self.excitation is not None and out.phase == "mission":
            mission_t = flight_t - plan.t_mission_start_s
            excited = self.excitation.apply(command.q_body_to_enu, mission_t)
            command = dataclasses.replace(command, q_body_to_enu=excited)
        return self._send(out, command, inp)

    def start_airborne(self, now: float, state: VehicleState, ground_z_m: float) -> None:
        """The vehicle is ours and in the air at ``now``: the plan starts here. The study
        starts its runs this way; a field flight always goes through the pre-stream and
        the engage, which the supervisor owns."""
        self.supervisor.begin_in_flight(now)
        self.plan = self.plan_for(state, ground_z_m)
        self.step.reset(state.q_body_to_enu)
        self.flight_time_s = 0.0

    # --- pieces -----------------------------------------------------------------------

    def _reanchor(self, inp: TickInput) -> str | None:
        """An estimator reset: the position (as reported) stepped by more than
        ``failsafe.position_jump_m`` beyond what the velocity explains since the last
        sample. The step goes into :attr:`position_shift_enu_m` (the flight goes on in
        the frame it had: the reference stays where it was over the ground, no lunge);
        returns what happened, for the record."""
        state, last = inp.state, self._last_sample
        if last is not None and state.vehicle_time_s == last.vehicle_time_s:
            return None  # the same sample again
        self._last_sample = state
        if last is None or not self.supervisor.flying:
            return None
        dt = state.vehicle_time_s - last.vehicle_time_s
        if not (math.isfinite(dt) and 0.0 < dt < 1.0):
            return None  # a gap the telemetry timeout judges
        # in floats, the same arithmetic as the arrays' (numpy's per-call overhead is
        # most of what 3-vectors cost): position step less the mean velocity's travel
        p, p0 = state.position_enu_m.tolist(), last.position_enu_m.tolist()
        v, v0 = state.velocity_enu_mps.tolist(), last.velocity_enu_mps.tolist()
        moved = [(p[i] - p0[i]) - (0.5 * (v[i] + v0[i])) * dt for i in range(3)]
        jump = math.sqrt(moved[0] * moved[0] + moved[1] * moved[1] + moved[2] * moved[2])
        if not (math.isfinite(jump) and jump > self.profile.failsafe.position_jump_m):
            return None
        step = np.array(moved)
        shift = np.zeros(3) if self.position_shift_enu_m is None else self.position_shift_enu_m
        self.position_shift_enu_m = shift + step
        e, n, u = (float(v) for v in step)
        return f"position stepped {jump:.2f} m (E {e:+.2f}, N {n:+.2f}, U {u:+.2f})"

    def _take_pending(self) -> list[tuple[str, str]]:
        events, self._pending_events = self._pending_events, []
        return events

    def _advance_clock(self, now: float) -> None:
        """The one dt of this tick, from the loop clock, bounded around the period."""
        if self._last_now is None:
            dt = self.period_s
        else:
            low, high = DT_BOUNDS
            dt = min(max(now - self._last_now, low * self.period_s), high * self.period_s)
        self.dt_s = dt
        self._last_now = now

    def _with_plan(
        self, snap: Snapshot, inp: TickInput, plan: FlightPlan, mass: MassEstimate
    ) -> Snapshot:
        """The snapshot with where the vehicle stands against the plan and the tank."""
        state = inp.state
        x, y, z = state.position_enu_m.tolist()
        x0, y0, z0 = plan.start_enu_m.tolist()
        tank_fault = None
        if (
            not mass.healthy
            and mass.fault is not TankFault.NO_DATA
            and self.profile.tank.source != "none"
        ):
            tank_fault = mass.fault
        fence_outside_m = None
        if plan.fence is not None:
            fence_outside_m = plan.fence.outside_m(x, y)
        return _with_changes(
            snap,
            fence_outside_m=fence_outside_m,
            fence_name="" if plan.fence is None else plan.fence.name,
            plan_phase=plan.phase(self.supervisor.flight_time_s(snap.now)),
            height_above_ground_m=z - plan.ground_z_m,
            vertical_speed_mps=float(state.velocity_enu_mps[2]),
            distance_from_start_m=math.hypot(x - x0, y - y0),
            height_above_start_m=z - z0,
            tank_fault=tank_fault,
            **self._envelope(inp),
        )

    def _envelope(self, inp: TickInput) -> dict[str, Any]:
        """What the supervisor judges the flight envelope on: the measured tilt, the
        attitude against the setpoint, the position against the last reference.

        The setpoint is the one the autopilot reports flying (ATTITUDE_TARGET); without
        that, the last one sent, but only over a quick link (a setpoint a second late on
        the wire is not one the vehicle could be following yet)."""
        state = inp.state
        q = state.q_body_to_enu
        tilt = math.acos(min(1.0, max(-1.0, body_z_up(q))))
        asked_q = inp.autopilot_attitude_target
        quick = math.isfinite(inp.round_trip_s) and inp.round_trip_s < QUICK_LINK_S
        if asked_q is None and quick:
            asked_q = self._q_sent
        attitude_error = None
        if asked_q is not None and not self.position_targets:
            # between the thrust axes (the tilt the setpoint asked for and the one flown):
            # the yaw is the autopilot's to settle and no danger
            ax, ay, az = _thrust_axis_entries(asked_q)
            fx, fy, fz = _thrust_axis_entries(q)
            cosine = ax * fx + ay * fy + az * fz
            attitude_error = math.acos(min(1.0, max(-1.0, cosine)))
        tracking_error = None
        if self._ref_position is not None:
            tracking_error = _norm3(state.position_enu_m - self._ref_position)
        return {
            "tilt_rad": tilt if math.isfinite(tilt) else math.pi,
            "attitude_error_rad": attitude_error,
            "tracking_error_m": tracking_error,
        }

    def _update_mass(self, inp: TickInput) -> MassEstimate:
        est = self.tank_estimator
        for level in inp.tank_levels:
            est.update_level(level.stamp_s, level.volume_l, level.source)
        velocity = inp.state.velocity_enu_mps
        ground_speed = math.hypot(float(velocity[0]), float(velocity[1]))
        est.predict(self.dt_s, self.pump_flow_lpm(self.pump_on, ground_speed))
        return est.estimate

    def _prestream(self, out: TickOutput, mass: MassEstimate, inp: TickInput) -> TickOutput:
        """Idle setpoints before take-off: level at the first heading, no thrust (or hover
        thrust when taking over a vehicle the pilot already flies)."""
        assert self._q_idle is not None
        airborne_start = self.profile.flight.takeoff == "airborne"
        hover = self.step.hover_thrust_norm(mass.total_mass_kg) if airborne_start else 0.0
        out.phase = "prestream"
        return self._send(out, self.step.idle(self._q_idle, hover), inp, row_time_s=0.0)

    def _take_off(
        self,
        out: TickOutput,
        state: VehicleState,
        home_enu_m: np.ndarray | None,
        mode_name: str,
    ) -> None:
        ground_z_m = ground_height_m(self.profile, state, home_enu_m)
        plan = self.plan = self.plan_for(state, ground_z_m)
        if self.position_targets and self.profile.flight.takeoff != "airborne":
            out.lift_off_m = float(
                plan.sample(plan.t_mission_start_s).position_enu_m[2] - ground_z_m
            )
        self.step.reset(state.q_body_to_enu)
        self.flight_time_s = 0.0
        out.flight_time_s = 0.0
        out.took_off = True
        self._event(out, "engaged", f"{mode_name} armed; flying {plan.duration_s:.1f} s plan")

    def _refill_stop(
        self, out: TickOutput, plan: FlightPlan, state: VehicleState, flight_t: float
    ) -> TickOutput:
        """The tank ran dry mid-field: the breakpoint recorded, the vehicle handed back
        for the refill (the pump is already off)."""
        breakpoint_at = getattr(plan.mission, "breakpoint", None)
        if breakpoint_at is not None:
            line, along = breakpoint_at(flight_t - plan.t_mission_start_s, state.position_enu_m)
            out.breakpoint = (int(line), float(along))
            where = f"line {line + 1}, {along:.1f} m along"
        else:
            where = "mid-mission"
        self._event(out, "breakpoint", f"tank empty at {where}")
        assert plan.on_empty is not None
        return self._hand_back(
            plan.on_empty, f"tank empty at {where}: refill, then offboard --resume", out
        )

    def _pump_policy(
        self, out: TickOutput, ref: ReferenceSample, mass: MassEstimate, airborne: bool
    ) -> None:
        """On over the field, off in turns and on the ground, and off for good once empty."""
        if mass.liquid_volume_l <= EMPTY_TANK_L:
            # the level sloshes about empty: a pump that has run dry stays off
            self._tank_ran_dry = True
        want = ref.pump_on and not self._tank_ran_dry and airborne
        if want == self.pump_on:
            return
        self.pump_on = want
        out.pump_on = want
        self._event(out, "pump", "on" if want else f"off ({mass.liquid_volume_l:.2f} L)")

    def _send(
        self,
        out: TickOutput,
        command: Command,
        inp: TickInput,
        *,
        row: bool = True,
        row_time_s: float | None = None,
    ) -> TickOutput:
        """The command in the wire's terms for this stack, through the final guard."""
        limits = self.profile.limits
        try:
            target = attitude_target(
                command.q_body_to_enu,
                self.traits.thrust_to_wire(command.thrust_norm),
                command.body_rate_flu_radps,
                self.traits.rate_ignore_mask,
            )
        except ValueError as exc:
            return self._hand_back(self.profile.failsafe.on_control_fault, str(exc), out)
        problem = check_setpoint(
            target.q_frd_to_ned, target.thrust, limits.max_tilt_rad, limits.max_thrust_norm
        )
        if problem is not None:
            return self._hand_back(
                self.profile.failsafe.on_control_fault, f"setpoint guard: {problem}", out
            )
        out.command = command
        out.target = target
        self._q_sent = command.q_body_to_enu
        if row:
            out.row = self._row(out, inp, row_time_s)
        return out

    def _hand_back(
        self,
        action: str | None,
        reason: str,
        out: TickOutput | None = None,
        outcome: Outcome = Outcome.HANDED_BACK,
    ) -> TickOutput:
        decision = self.supervisor.hand_back(action, reason, outcome)
        self.pump_on = False  # the edge switches it off with the hand-back, whatever it believes
        if out is None:
            return TickOutput(decision, self.flight_time_s, self.supervisor.phase.value)
        # what was decided for this tick is void: nothing is sent, the pump goes off
        out.decision = decision
        out.command = out.target = out.position_target = None
        out.row = None
        return out

    def _events(self, out: TickOutput, events: Sequence[tuple[str, str]]) -> None:
        for kind, text in events:
            self._event(out, kind, text)

    def _event(self, out: TickOutput, kind: str, text: str) -> None:
        out.events.append((self.flight_time_s, kind, text))

    def _row(self, out: TickOutput, inp: TickInput, time_s: float | None = None) -> dict[str, Any]:
        mass = out.mass if out.mass is not None else self.tank_estimator.estimate
        return tick_row(
            self.flight_time_s if time_s is None else time_s,
            out.phase,
            inp.state,
            out.reference,
            mass,
            out.command,
            self.pump_on,
            self.tank_reported_l,
            self.step.thrust_model.thrust_scale_n,
            inp.period_s,
            inp.snapshot.state_age_s,
        )


def _thrust_axis_entries(q: np.ndarray) -> tuple[float, float, float]:
    """The body z axis in the world (ENU), unit, as three floats (numpy's per-call
    overhead is most of what a 3-vector costs)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else (float(v) for v in q)
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


def _norm3(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` of a 1-D float array, to the bit (numpy's norm of a
    real vector is the square root of its dot product), without numpy's dispatch."""
    return math.sqrt(float(v.dot(v)))


def _with_changes(snap: Snapshot, **changes: Any) -> Snapshot:
    """``dataclasses.replace(snap, **changes)`` without its per-field loop: a Snapshot is
    a plain frozen dataclass (no ``__post_init__``, no init-only fields), so the copy of
    its fields with the changes is the same object ``replace`` would build."""
    new = object.__new__(Snapshot)
    fields = new.__dict__
    fields.update(snap.__dict__)
    for name, value in changes.items():
        if name not in fields:
            raise TypeError(f"Snapshot has no field {name!r}")
        fields[name] = value
    return new


def tick_row(
    flight_t: float,
    phase: str,
    state: VehicleState,
    ref: ReferenceSample | None,
    mass: MassEstimate,
    command: Command | None,
    pump_on: bool,
    tank_reported_l: float,
    thrust_scale_n: float,
    period_s: float | None,
    state_age_s: float,
) -> dict[str, Any]:
    """One flight.csv row of the tick's state, reference and command (the edge adds
    the loop's timing and the link's quality)."""
    roll, pitch, yaw = euler_from_quat(state.q_body_to_enu)
    # the arrays' entries as floats once (indexing an array makes a numpy scalar each)
    x, y, z = state.position_enu_m.tolist()
    vx, vy, vz = state.velocity_enu_mps.tolist()
    values: dict[str, Any] = {
        "t_s": flight_t,
        "vehicle_time_s": state.vehicle_time_s,
        "phase": phase,
        "x_m": x,
        "y_m": y,
        "z_m": z,
        "vx_mps": vx,
        "vy_mps": vy,
        "vz_mps": vz,
        "roll_rad": roll,
        "pitch_rad": pitch,
        "yaw_rad": yaw,
        "pump_cmd": float(pump_on),
        "liquid_mass_est_kg": mass.liquid_mass_kg,
        "liquid_mass_rate_est_kgps": mass.liquid_mass_rate_kgps,
        "total_mass_est_kg": mass.total_mass_kg,
        "tank_reported_l": tank_reported_l,
        "tank_est_l": mass.liquid_volume_l,
        "tank_fault": mass.fault.value,
        "thrust_scale_n": thrust_scale_n,
        "period_ms": math.nan if period_s is None else period_s * 1e3,
        "state_age_ms": state_age_s * 1e3,
    }
    if ref is not None:
        x_ref, y_ref, z_ref = ref.position_enu_m.tolist()
        vx_ref, vy_ref, vz_ref = ref.velocity_enu_mps.tolist()
        values.update(
            x_ref_m=x_ref,
            y_ref_m=y_ref,
            z_ref_m=z_ref,
            vx_ref_mps=vx_ref,
            vy_ref_mps=vy_ref,
            vz_ref_mps=vz_ref,
            yaw_ref_rad=ref.yaw_rad,
            pump_ref=float(ref.pump_on),
        )
    if command is not None:
        fx, fy, fz = np.asarray(command.force_world_n, dtype=float).tolist()
        qw, qx, qy, qz = np.asarray(command.q_body_to_enu, dtype=float).tolist()
        values.update(
            force_x_n=fx,
            force_y_n=fy,
            force_z_n=fz,
            thrust_n=command.thrust_n,
            thrust_norm=command.thrust_norm,
            q_sp_w=qw,
            q_sp_x=qx,
            q_sp_y=qy,
            q_sp_z=qz,
            saturated=float(command.saturated),
        )
    return values


__all__ = [
    "EMPTY_TANK_L",
    "FlightTick",
    "Outcome",
    "TankLevel",
    "TickInput",
    "TickOutput",
    "tick_row",
]
