"""The flight's state machine: phases, failsafes, pilot takeover, touchdown.

Pure: each control tick the flight hands a :class:`Snapshot` of what it knows
(clock, telemetry ages, heartbeat, the side tasks' progress, where the vehicle
is against the plan) to :meth:`FlightSupervisor.step` and gets a
:class:`Decision` back. No asyncio, no I/O, no clock of its own, so every
transition is a table row in the tests.

Phases::

    PRESTREAM --(stream ran offboard_prestream_s)--> ENGAGING
    ENGAGING  --(mode + arm confirmed)----------------> FLYING
    FLYING    --(ground contact in the landing)-------> TOUCHDOWN
    TOUCHDOWN --(thrust ramped down, still)----------> LANDED
    LANDED    --(disarm confirmed / given up)---------> done (COMPLETE)

Ground contact is the autopilot's land detector (EXTENDED_SYS_STATE on ground,
near the ground) or, without one, the vehicle low and slow. From there the
control law no longer runs (its integrators stop), the attitude goes level and
the thrust ramps down; the flight ends ``completed`` after the disarm. Heights
(touchdown, geofence floor and ceiling) are measured from the take-off ground.
With a hand-back landing (``landing = "hold"``...), the end of the mission hands
the vehicle back in the air: that is the normal end, ``completed``.

Before take-off a stall (telemetry gap, heartbeat gap, our own loop pausing)
starts the pre-stream again, because the autopilot did not see an unbroken
stream; it ends the attempt only once it has lasted
``autopilot.ground_stall_patience_s``. In the air each of them hands the vehicle
back with the profile's failsafe action.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from offboard.app.vehicle_faults import VehicleFault, VehicleFaultMonitor
from offboard.estimation import TankFault
from offboard.profile import Profile
from offboard.state import VehicleHealth

# a heartbeat that says "not ours" for this long (wall) is a takeover, not a glitch
TAKEOVER_GRACE_S = 0.1
# below this height above the take-off ground, with little vertical speed, is touchdown
TOUCHDOWN_HEIGHT_M = 0.25
# the land detector's "on ground" counts only this near the ground (it may misjudge
# a hard-braking descent higher up)
LAND_DETECTOR_HEIGHT_M = 1.0
LAND_DETECTOR_PATIENCE_S = 3.0
# after touchdown: idle this long before asking to disarm
DISARM_DELAY_S = 0.5
# ... and give up waiting for the disarm confirmation after this long
DISARM_CONFIRM_TIMEOUT_S = 10.0


class Outcome(enum.Enum):
    COMPLETED = "completed"
    DRY_RUN_OK = "dry_run_ok"
    REFUSED = "refused"  # pre-flight checks failed; nothing was armed
    HANDED_BACK = "handed_back"  # a failsafe handed the vehicle to the autopilot
    PILOT_TOOK_OVER = "pilot_took_over"
    ABORTED = "aborted"  # stopped before take-off (Ctrl-C while waiting ...)
    # the vehicle left the flight envelope under our control: tilt, attitude not
    # following the setpoint, tracking error (handed back with on_control_fault)
    CONTROL_FAULT = "control_fault"
    # the vehicle itself failed (the autopilot's own failsafes, read from telemetry):
    # one outcome per reason class, each with its own exit code
    VEHICLE_NAVIGATION = "vehicle_navigation"  # GPS lost, EKF / position invalid
    VEHICLE_BATTERY_LOW = "vehicle_battery_low"
    VEHICLE_BATTERY_CRITICAL = "vehicle_battery_critical"
    VEHICLE_RC_LOST = "vehicle_rc_lost"
    VEHICLE_FENCE = "vehicle_fence"  # the autopilot's own geofence
    VEHICLE_MOTOR = "vehicle_motor"
    AUTOPILOT_FAILSAFE = "autopilot_failsafe"  # a failsafe whose reason it did not say

    @property
    def exit_code(self) -> int:
        return {
            Outcome.COMPLETED: 0,
            Outcome.DRY_RUN_OK: 0,
            Outcome.REFUSED: 3,
            Outcome.HANDED_BACK: 4,
            Outcome.PILOT_TOOK_OVER: 4,
            Outcome.ABORTED: 5,
            Outcome.CONTROL_FAULT: 7,
            Outcome.VEHICLE_NAVIGATION: 10,
            Outcome.VEHICLE_BATTERY_LOW: 11,
            Outcome.VEHICLE_BATTERY_CRITICAL: 12,
            Outcome.VEHICLE_RC_LOST: 13,
            Outcome.VEHICLE_FENCE: 14,
            Outcome.VEHICLE_MOTOR: 15,
            Outcome.AUTOPILOT_FAILSAFE: 16,
        }[self]


# each vehicle fault's outcome
FAULT_OUTCOMES = {
    VehicleFault.NAVIGATION: Outcome.VEHICLE_NAVIGATION,
    VehicleFault.BATTERY_LOW: Outcome.VEHICLE_BATTERY_LOW,
    VehicleFault.BATTERY_CRITICAL: Outcome.VEHICLE_BATTERY_CRITICAL,
    VehicleFault.RC_LOST: Outcome.VEHICLE_RC_LOST,
    VehicleFault.FENCE: Outcome.VEHICLE_FENCE,
    VehicleFault.MOTOR: Outcome.VEHICLE_MOTOR,
    VehicleFault.FAILSAFE: Outcome.AUTOPILOT_FAILSAFE,
}


class Phase(enum.Enum):
    PRESTREAM = "prestream"  # idle setpoints, counting the unbroken stream
    ENGAGING = "engaging"  # mode change and arming run as a side task; still idle
    FLYING = "flying"
    TOUCHDOWN = "touchdown"  # ground contact: level, thrust ramping down
    LANDED = "landed"  # on the ground after the plan; idle, then disarm


class EngageStatus(enum.Enum):
    NOT_STARTED = "not_started"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class Do(enum.Enum):
    """What the flight does this tick."""

    SKIP = "skip"  # no new telemetry yet (vehicle clock, nothing started): wait
    PRESTREAM = "prestream"  # send an idle setpoint, record the row
    START_ENGAGE = "start_engage"  # spawn the mode change + arming task (and idle)
    RESTART_PRESTREAM = "restart_prestream"  # cancel any engage task, idle, count again
    TAKE_OFF = "take_off"  # build the plan; the same tick continues in FLYING
    FLY = "fly"  # control step and setpoint
    TOUCHDOWN = "touchdown"  # on the ground: level attitude, thrust ramping down
    LANDED = "landed"  # idle on the ground
    DISARM = "disarm"  # idle on the ground and ask to disarm (once)
    HAND_BACK = "hand_back"  # stop the stream, hand back with ``action``
    COMPLETE = "complete"  # the flight is over, successfully


@dataclass(frozen=True)
class Snapshot:
    """What the flight knows at one tick (times in seconds)."""

    now: float  # the loop clock: vehicle time (lockstep) or wall time
    wall_s: float
    telemetry_fresh: bool = True  # vehicle clock: a new position arrived in time
    state_age_s: float = 0.0  # wall age of the latest position/attitude
    vehicle_age_s: float = 0.0  # how far the state lags the newest vehicle timestamp
    heartbeat_age_s: float = 0.0  # NaN: no heartbeat yet
    loop_gap_s: float = 0.0  # wall time since the previous tick
    armed: bool | None = None  # the autopilot's heartbeat says armed (None: no heartbeat)
    engaged: bool = False  # the autopilot is in our offboard / guided mode
    mode_name: str = "?"  # the autopilot's mode, for the takeover message
    stop_reason: str | None = None  # Ctrl-C / SIGTERM
    abort_reason: str | None = None  # the pilot's abort (RC switch, ground station)
    watchdog_reason: str | None = None  # the setpoint watchdog has already handed back
    engage: EngageStatus = EngageStatus.NOT_STARTED
    engage_error: str | None = None
    # flying only: the plan's phase now, and where the vehicle is against the start
    plan_phase: str | None = None
    height_above_ground_m: float = 0.0
    vertical_speed_mps: float = 0.0
    distance_from_start_m: float = 0.0
    height_above_start_m: float = 0.0
    # a plan with its own fence (a field's): metres outside it (0 inside); None: the
    # circle around the start (geofence.max_radius_m) is the fence
    fence_outside_m: float | None = None
    fence_name: str = ""
    on_ground: bool | None = None  # the autopilot's land detector (None: not reported)
    tank_fault: TankFault | None = None  # a tank-sensor fault the mass estimate reports
    # the flight envelope (flying only): the vehicle's measured tilt from level, the
    # angle between its attitude and the last attitude setpoint sent (None: we send
    # none), its distance from the reference position (None: no reference yet)
    tilt_rad: float = 0.0
    attitude_error_rad: float | None = None
    tracking_error_m: float | None = None
    # what the autopilot reports about itself (None: the study, no telemetry)
    health: VehicleHealth | None = None


@dataclass(frozen=True)
class Decision:
    do: Do
    reason: str = ""
    action: str | None = None  # HAND_BACK: hold / land / return, None: nothing to hand
    outcome: Outcome | None = None  # HAND_BACK / COMPLETE
    events: tuple[tuple[str, str], ...] = ()  # (kind, text) for the flight record


# the decisions without a reason or events, made once (a Decision is immutable): the
# supervisor hands one of these out nearly every tick
_DECISION = {do: Decision(do) for do in Do}


@dataclass
class _Memory:
    phase: Phase = Phase.PRESTREAM
    stream_t0: float | None = None
    t0: float | None = None
    armed_once: bool = False
    not_engaged_since: float | None = None  # wall
    not_engaged_since_now: float = 0.0  # the loop clock, at the same moment
    touchdown_since: float | None = None
    contact_at: float | None = None
    landed_at: float | None = None
    disarm_requested: bool = False
    tank_fault_reported: TankFault | None = None
    # since when (loop clock) each envelope limit has been exceeded
    over_limit_since: dict[str, float] = field(default_factory=dict)
    events: list[tuple[str, str]] = field(default_factory=list)


class FlightSupervisor:
    """One flight's phases and failsafes; ``step`` once per tick."""

    def __init__(
        self, profile: Profile, *, vehicle_clock: bool, vehicle_clock_wall_timeout_s: float = 1.0
    ) -> None:
        self.profile = profile
        self.vehicle_clock = vehicle_clock
        self.vehicle_clock_wall_timeout_s = vehicle_clock_wall_timeout_s
        self._m = _Memory()
        self.vehicle_faults = VehicleFaultMonitor()

    # --- what the flight reads ----------------------------------------------------------

    @property
    def phase(self) -> Phase:
        return self._m.phase

    @property
    def armed_once(self) -> bool:
        """The vehicle was armed in our mode: from here on a failsafe hands it back."""
        return self._m.armed_once

    @property
    def setpoint_gap_limit_s(self) -> float:
        """The longest wall-time pause of the setpoint stream that is not a stall."""
        limit = self.profile.failsafe.setpoint_watchdog_s
        if self.vehicle_clock:
            # ticks follow the telemetry: a simulator that pauses is not our fault, the
            # telemetry timeout covers a stream that stops
            limit = max(limit, self.vehicle_clock_wall_timeout_s + 0.25)
        return limit

    @property
    def flying(self) -> bool:
        return self._m.phase in (Phase.FLYING, Phase.TOUCHDOWN, Phase.LANDED)

    def flight_time_s(self, now: float) -> float:
        """Seconds since take-off on the loop clock (0 before)."""
        return 0.0 if self._m.t0 is None else now - self._m.t0

    def begin_in_flight(self, now: float) -> None:
        """The vehicle is already armed in our mode and flying at ``now`` (the study's
        runs start so); the field always passes through the pre-stream and the engage."""
        m = self._m
        m.phase = Phase.FLYING
        m.armed_once = True
        m.stream_t0 = m.t0 = now

    # --- the step -----------------------------------------------------------------------

    def step(self, snap: Snapshot) -> Decision:
        decision = self._step(snap)
        if self._m.events:
            decision = Decision(
                decision.do,
                decision.reason,
                decision.action,
                decision.outcome,
                tuple(self._m.events) + decision.events,
            )
            self._m.events.clear()
        return decision

    def _step(self, snap: Snapshot) -> Decision:
        m = self._m
        failsafe = self.profile.failsafe
        if not snap.telemetry_fresh:
            if self.flying:
                return self.hand_back(failsafe.on_telemetry_lost, "telemetry lost (no position)")
            if m.phase is Phase.PRESTREAM and m.stream_t0 is None:
                return _DECISION[Do.SKIP]
            return self._ground_stall(snap.state_age_s, "telemetry lost before take-off")
        if m.stream_t0 is None:
            m.stream_t0 = snap.now
        if snap.watchdog_reason is not None:
            return self.hand_back(None, snap.watchdog_reason)  # it has handed back already
        if snap.stop_reason is not None:
            if m.armed_once:
                return self.hand_back(failsafe.on_interrupt, snap.stop_reason)
            return self.hand_back(None, snap.stop_reason, Outcome.ABORTED)
        if snap.abort_reason is not None:
            return self.hand_back(self.profile.engage.on_abort, snap.abort_reason)
        wall_limit_s = failsafe.telemetry_timeout_s
        if self.vehicle_clock:
            wall_limit_s = max(wall_limit_s, self.vehicle_clock_wall_timeout_s)
        stale = snap.state_age_s > wall_limit_s or snap.vehicle_age_s > failsafe.telemetry_timeout_s
        if stale:
            why = f"telemetry stale ({snap.state_age_s * 1e3:.0f} ms)"
            if m.armed_once:
                return self.hand_back(failsafe.on_telemetry_lost, why)
            return self._ground_stall(snap.state_age_s, why)
        if snap.heartbeat_age_s > self.profile.connection.heartbeat_lost_s:
            if m.armed_once:
                return self.hand_back(failsafe.on_heartbeat_lost, "autopilot heartbeat lost")
            return self._ground_stall(snap.heartbeat_age_s, "autopilot heartbeat lost")
        if not self.flying and snap.loop_gap_s > self.setpoint_gap_limit_s:
            # our own loop paused: the autopilot saw a gap in the pre-stream
            return self._restart_prestream(f"setpoint stream paused {snap.loop_gap_s:.2f} s")
        if m.phase is Phase.PRESTREAM:
            if snap.now - m.stream_t0 >= self.profile.autopilot.offboard_prestream_s:
                if self.profile.flight.takeoff == "airborne" and snap.on_ground is True:
                    # engaging would launch a vehicle the pilot has not taken off,
                    # from a pre-stream at hover thrust
                    return self.hand_back(
                        None,
                        "flight.takeoff = airborne, but the autopilot reports the vehicle "
                        "on the ground: take off first",
                        Outcome.REFUSED,
                    )
                m.phase = Phase.ENGAGING
                return Decision(Do.START_ENGAGE)
            return _DECISION[Do.PRESTREAM]
        if m.phase is Phase.ENGAGING:
            if snap.engage is EngageStatus.FAILED:
                return self.hand_back(None, f"engage failed: {snap.engage_error}", Outcome.REFUSED)
            if snap.engage is EngageStatus.DONE:
                m.phase = Phase.FLYING
                m.armed_once = True
                m.t0 = snap.now
                self.vehicle_faults.take_off(snap.health, snap.wall_s)
                return Decision(Do.TAKE_OFF)
            return _DECISION[Do.PRESTREAM]
        return self._in_flight(snap)

    def _in_flight(self, snap: Snapshot) -> Decision:
        m = self._m
        profile = self.profile
        if m.contact_at is not None and m.landed_at is None and snap.armed is False:
            # the autopilot's own land detector confirmed first and disarmed (PX4's
            # COM_DISARM_LAND): on the ground after our touchdown, that is the landing
            return Decision(
                Do.COMPLETE,
                "landed and disarmed",
                outcome=Outcome.COMPLETED,
                events=(("disarmed", "the autopilot disarmed on the ground"),),
            )
        vehicle_fault = self.vehicle_faults.check(snap.health) if m.landed_at is None else None
        if not snap.engaged or snap.armed is False:
            if m.not_engaged_since is None:
                m.not_engaged_since = snap.wall_s
                m.not_engaged_since_now = snap.now
            # a failsafe the heartbeat announces gives its reason a moment to arrive
            # (the mode change comes at once, SYS_STATUS and STATUSTEXT just after)
            unexplained = vehicle_fault is not None and vehicle_fault.fault is VehicleFault.FAILSAFE
            waited_s = max(snap.now - m.not_engaged_since_now, snap.wall_s - m.not_engaged_since)
            if unexplained and waited_s <= TAKEOVER_GRACE_S:
                vehicle_fault = None  # within the grace: flying on, as for a blip
            if vehicle_fault is not None and m.landed_at is None:
                # the autopilot took over for its own reason (no blip to forgive): it has
                # the vehicle, nothing is sent to it (no mode command, no re-engage)
                return self.hand_back(
                    None,
                    f"autopilot took over (mode {snap.mode_name}): {vehicle_fault.reason}",
                    FAULT_OUTCOMES[vehicle_fault.fault],
                )
            if snap.wall_s - m.not_engaged_since > TAKEOVER_GRACE_S and m.landed_at is None:
                return self.hand_back(
                    None,
                    f"pilot or autopilot took over (mode {snap.mode_name})",
                    Outcome.PILOT_TOOK_OVER,
                )
        else:
            m.not_engaged_since = None
            if vehicle_fault is not None:
                # still ours: hand it to the autopilot with the fault's action
                return self.hand_back(
                    self._fault_action(vehicle_fault.fault),
                    vehicle_fault.reason,
                    FAULT_OUTCOMES[vehicle_fault.fault],
                )
        fence = profile.geofence
        if fence.enabled:
            if snap.fence_outside_m is not None:
                if snap.fence_outside_m > 0.0:
                    return self.hand_back(
                        profile.failsafe.on_geofence,
                        f"geofence: {snap.fence_outside_m:.1f} m outside the {snap.fence_name}",
                    )
            elif snap.distance_from_start_m > fence.max_radius_m:
                return self.hand_back(
                    profile.failsafe.on_geofence,
                    f"geofence: {snap.distance_from_start_m:.1f} m from start",
                )
            height = snap.height_above_ground_m
            # the landing descends to the ground on purpose: an estimator that puts the
            # ground a metre off (baro drift over a long flight) is not a fence breach
            landing = snap.plan_phase in ("land", "landed")
            below_floor = height < fence.min_altitude_m and not landing
            if height > fence.max_altitude_m or below_floor:
                return self.hand_back(
                    profile.failsafe.on_geofence, f"geofence: height {height:.1f} m"
                )
        if m.phase is Phase.FLYING and (fault := self._envelope(snap)) is not None:
            return self.hand_back(profile.failsafe.on_control_fault, fault, Outcome.CONTROL_FAULT)
        if snap.plan_phase == "hold" and profile.flight.landing != "offboard":
            return self.hand_back(profile.flight.landing, "mission complete", Outcome.COMPLETED)
        if snap.tank_fault is not None:
            fault = snap.tank_fault
            if m.tank_fault_reported is not fault:
                m.tank_fault_reported = fault
                m.events.append(("tank_fault", f"{fault.value}: mass from the pump model"))
            action = profile.failsafe.on_tank_fault
            if action != "warn":
                return self.hand_back(action, f"tank sensor fault: {fault.value}")
        if snap.plan_phase in ("land", "landed") and m.contact_at is None:
            slow = abs(snap.vertical_speed_mps) < profile.flight.touchdown_speed_mps
            low = snap.height_above_ground_m < TOUCHDOWN_HEIGHT_M
            detected = snap.on_ground is True and (
                snap.height_above_ground_m < LAND_DETECTOR_HEIGHT_M
            )
            # low and still counts once the descent is over (near its end the reference
            # itself is low and slow); the land detector's word counts during it
            settled = low and slow and snap.plan_phase == "landed"
            if detected or settled:
                m.contact_at = snap.now
                m.phase = Phase.TOUCHDOWN
                how = "land detector" if detected else "low and still"
                m.events.append(("touchdown", f"ground contact ({how}); thrust down"))
        if m.contact_at is not None and m.landed_at is None:
            slow = abs(snap.vertical_speed_mps) < profile.flight.touchdown_speed_mps
            down = snap.height_above_ground_m < TOUCHDOWN_HEIGHT_M or snap.on_ground is True
            # a land detector still saying "in air" this long after contact, with the
            # vehicle low and still at no thrust, is wrong or slow: the motion decides
            detector_ok = (
                snap.on_ground is not False or snap.now - m.contact_at > LAND_DETECTOR_PATIENCE_S
            )
            if slow and down and detector_ok:
                if m.touchdown_since is None:
                    m.touchdown_since = snap.now
                if snap.now - m.touchdown_since >= profile.flight.touchdown_hold_s:
                    m.landed_at = snap.now
                    m.phase = Phase.LANDED
                    m.events.append(("landed", "landed; disarming"))
            else:
                m.touchdown_since = None
            if m.landed_at is None:
                return _DECISION[Do.TOUCHDOWN]
        if m.landed_at is None:
            return _DECISION[Do.FLY]
        on_ground_s = snap.now - m.landed_at
        if on_ground_s > DISARM_DELAY_S and snap.armed is False:
            return Decision(
                Do.COMPLETE,
                "landed and disarmed",
                outcome=Outcome.COMPLETED,
                events=(("disarmed", "flight complete"),),
            )
        if on_ground_s > DISARM_CONFIRM_TIMEOUT_S:
            return Decision(Do.COMPLETE, "landed (disarm not confirmed)", outcome=Outcome.COMPLETED)
        if on_ground_s > DISARM_DELAY_S and not m.disarm_requested:
            m.disarm_requested = True
            return Decision(Do.DISARM)
        return Decision(Do.LANDED)

    def _fault_action(self, fault: VehicleFault) -> str:
        failsafe = self.profile.failsafe
        return {
            VehicleFault.NAVIGATION: failsafe.on_vehicle_navigation,
            VehicleFault.BATTERY_LOW: failsafe.on_battery_low,
            VehicleFault.BATTERY_CRITICAL: failsafe.on_battery_critical,
            VehicleFault.RC_LOST: failsafe.on_rc_lost,
            VehicleFault.FENCE: failsafe.on_autopilot_fence,
            VehicleFault.MOTOR: failsafe.on_motor_failure,
            VehicleFault.FAILSAFE: failsafe.on_motor_failure,
        }[fault]

    def _envelope(self, snap: Snapshot) -> str | None:
        """The flight-envelope limit the vehicle has been beyond for its time, if any.

        The setpoint guard bounds what we ask for; this judges what the vehicle does: a
        vehicle rolled past the tilt limit, an attitude that does not follow the setpoint,
        or a position far off the reference is out of our control, whatever we send."""
        failsafe = self.profile.failsafe
        checks = (
            (
                "tilt",
                snap.tilt_rad,
                self.profile.max_vehicle_tilt_rad,
                failsafe.vehicle_tilt_s,
                "vehicle tilt {:.0f} deg beyond {:.0f} deg",
                math.degrees,
            ),
            (
                "attitude",
                snap.attitude_error_rad,
                math.radians(failsafe.max_attitude_error_deg),
                failsafe.attitude_error_s,
                "attitude not following the setpoint: {:.0f} deg off (limit {:.0f} deg)",
                math.degrees,
            ),
            (
                "tracking",
                snap.tracking_error_m,
                failsafe.max_tracking_error_m,
                failsafe.tracking_error_s,
                "tracking error {:.1f} m beyond {:.1f} m",
                float,
            ),
        )
        since = self._m.over_limit_since
        for name, value, limit, hold_s, text, unit in checks:
            # a non-finite measure counts as beyond the limit
            if value is None or (math.isfinite(value) and value <= limit):
                since.pop(name, None)
                continue
            start = since.setdefault(name, snap.now)
            if snap.now - start >= hold_s:
                return "control fault: " + text.format(unit(value), unit(limit))
        return None

    # --- transitions ----------------------------------------------------------------------

    def _ground_stall(self, stalled_s: float, why: str) -> Decision:
        """A gap before take-off: start the pre-stream again, unless it lasts too long."""
        if stalled_s > self.profile.autopilot.ground_stall_patience_s:
            return self.hand_back(None, why, Outcome.ABORTED)
        return self._restart_prestream(why)

    def _restart_prestream(self, why: str) -> Decision:
        m = self._m
        m.phase = Phase.PRESTREAM
        m.stream_t0 = None
        return Decision(Do.RESTART_PRESTREAM, why)

    def hand_back(
        self, action: str | None, reason: str, outcome: Outcome = Outcome.HANDED_BACK
    ) -> Decision:
        """End the flight; the one place that decides what ending means: with nothing
        armed there is nothing to hand back, and the outcome is ABORTED."""
        if outcome is Outcome.HANDED_BACK and not self._m.armed_once:
            outcome = Outcome.ABORTED  # nothing was armed: nothing to hand back
            action = None
        return Decision(Do.HAND_BACK, reason, action, outcome)


__all__ = [
    "DISARM_CONFIRM_TIMEOUT_S",
    "DISARM_DELAY_S",
    "FAULT_OUTCOMES",
    "Decision",
    "Do",
    "EngageStatus",
    "FlightSupervisor",
    "Outcome",
    "Phase",
    "Snapshot",
]
