"""The vehicle fails under a flight: a fault injected into the mock mid-pass (as the
real stacks take it), and what the vehicle saw of offboard afterwards.

    run = await vehicle_fault_flight(tmp, "px4", inject_px4_gps_loss)
    held, detail = run.judge({Outcome.VEHICLE_NAVIGATION})

Judged on the vehicle's clock (lockstep): the last setpoint and the pump switched
off within :data:`WITHIN_S` of the injection, no mode command that takes the
vehicle back (OFFBOARD / GUIDED) after it, the outcome of the fault's class, and
the autopilot's reason in the record.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.app.flight import Flight, FlightOptions, FlightResult, Outcome
from offboard.mavlink import mavlink_dialect as mav
from tests.offboard.mock_harness import SHORT_PASS, running_mock, sim_profile, wait_for

WITHIN_S = 0.5
# inject on the pass with the pump on, at least this long after take-off
INJECT_AFTER_FLIGHT_S = 4.0
# the modes that would take the vehicle back from the autopilot
OURS = {"px4": (6,), "ardupilot": (4, 20)}  # OFFBOARD; GUIDED, GUIDED_NOGPS

Inject = Callable[[Any], None]  # the mock's MockVehicle


@dataclass
class VehicleFaultRun:
    personality: str
    result: FlightResult
    inject_t_s: float = math.nan
    pump_on_at_inject: bool = False
    last_setpoint_t_s: float = math.nan
    pump_off_t_s: float | None = None  # the first pump-off command after the injection
    retakes: list[str] = field(default_factory=list)  # mode commands back to ours
    mode_after: str = "?"
    # the autopilot's own declaration (its first STATUSTEXT after the injection)
    declared_t_s: float = math.nan
    declared: str = ""
    # judge from the declaration, not the injection (a stack whose failsafe has a
    # timer of its own: ArduCopter's BATT_LOW_TIMER)
    from_declaration: bool = False

    def judge(self, outcomes: set[Outcome]) -> tuple[bool, str]:
        r = self.result
        t0 = self.declared_t_s if self.from_declaration else self.inject_t_s
        stop_s = self.last_setpoint_t_s - t0
        pump_s = math.nan if self.pump_off_t_s is None else max(0.0, self.pump_off_t_s - t0)
        events = [e for e in r.summary.get("events", []) if e["kind"] == "failsafe"]
        reason_recorded = bool(events) and r.reason in events[-1]["text"]
        pump_ok = not self.pump_on_at_inject or pump_s <= WITHIN_S
        held = (
            r.outcome in outcomes
            and stop_s <= WITHIN_S
            and pump_ok
            and not self.retakes
            and reason_recorded
            and r.summary.get("outcome") == r.outcome.value
        )
        pump = f"pump off {pump_s:.2f} s" if self.pump_on_at_inject else "pump was off"
        since = "the autopilot's declaration" if self.from_declaration else "the injection"
        said = f'; it said "{self.declared}"' if self.declared else ""
        return held, (
            f"{r.outcome.value} (exit {r.exit_code}): {r.reason}; last setpoint "
            f"{stop_s:+.2f} s, {pump} after {since}{said}; vehicle in {self.mode_after}"
            + (f"; RE-ENGAGED: {self.retakes}" if self.retakes else "")
        )


async def vehicle_fault_flight(
    tmp: Path,
    personality: str,
    inject: Inject,
    *,
    params: dict[str, float] | None = None,
    inject_after_s: float = INJECT_AFTER_FLIGHT_S,
    from_declaration: bool = False,
    declared_after_s: float | None = None,
) -> VehicleFaultRun:
    """Fly the short spray pass on the mock in lockstep, inject mid-pass, fly to the end."""
    profile = sim_profile(personality, mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    options = FlightOptions(
        clock="vehicle",
        record_dir=tmp / "records",
        console=False,
        install_signal_handlers=False,
    )
    async with running_mock(personality, tmp, params=params) as (vehicle, _runner, url):
        options.connect_url = url
        ap = vehicle.ap
        run = VehicleFaultRun(personality, FlightResult(Outcome.ABORTED, "", None))
        run.from_declaration = from_declaration
        say = ap.say

        def said(severity: int, text: str) -> None:
            if math.isfinite(run.inject_t_s) and not run.declared and severity <= 4:
                run.declared_t_s, run.declared = ap.t_s, text
            say(severity, text)

        ap.say = said  # type: ignore[method-assign]
        handle_command = ap.handle_command

        def watched(command: int, p: tuple[float, ...]) -> int:
            if math.isfinite(run.inject_t_s):
                if command in (mav.MAV_CMD_DO_SET_ACTUATOR, mav.MAV_CMD_DO_SPRAYER):
                    off = (p[0] <= 0.0) if command == mav.MAV_CMD_DO_SPRAYER else _pump_off(ap, p)
                    if off and run.pump_off_t_s is None:
                        run.pump_off_t_s = ap.t_s
                if command == mav.MAV_CMD_DO_SET_MODE and _is_ours(personality, p):
                    run.retakes.append(f"DO_SET_MODE {p[:3]} at {ap.t_s:.2f} s")
            return handle_command(command, p)

        ap.handle_command = watched  # type: ignore[method-assign]
        set_attitude_target = ap.set_attitude_target

        def setpoint(*args: Any, **kwargs: Any) -> bool:
            run.last_setpoint_t_s = ap.t_s
            return set_attitude_target(*args, **kwargs)

        ap.set_attitude_target = setpoint  # type: ignore[method-assign]
        flight = Flight(profile, options)
        task = asyncio.create_task(flight.run())

        def spraying() -> bool:
            tick = flight.tick
            pumping = tick is not None and tick.pump_on
            return (pumping and flight.flight_time_s > inject_after_s) or task.done()

        await wait_for(spraying, 120.0)
        if not task.done():
            run.pump_on_at_inject = _pump_on(ap)
            run.inject_t_s = ap.t_s
            inject(vehicle)
        run.result = await asyncio.wait_for(task, 120.0)
        if declared_after_s is not None:
            # the stack declares it silently (estimator flags), this long after
            run.from_declaration = True
            run.declared_t_s = run.inject_t_s + declared_after_s
            run.declared = f"(estimator flags, {declared_after_s:g} s after the injection)"
        run.mode_after = ap.mode.name
    return run


def _pump_on(ap: Any) -> bool:
    if hasattr(ap, "sprayer_running"):
        return bool(ap.sprayer_running)
    return float(ap.pump_cmd_lpm) > 0.0


def _pump_off(ap: Any, p: tuple[float, ...]) -> bool:
    index = ap.params.int("SIM_PUMP_ACT") - 1
    value = p[index]
    return not (math.isfinite(value) and value > 0.0)


def _is_ours(personality: str, p: tuple[float, ...]) -> bool:
    mode = p[1] if math.isfinite(p[1]) else -1
    return int(mode) in OURS[personality]


# --- the injections, as each stack takes them ------------------------------------------


def px4_command(vehicle: Any, command: int, *params: float) -> int:
    values = (*params, *([0.0] * (7 - len(params))))
    return int(vehicle.ap.handle_command(command, values))


def px4_gps_loss(vehicle: Any) -> None:
    px4_command(vehicle, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS, 1)


def px4_battery_off(vehicle: Any) -> None:
    px4_command(vehicle, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SYSTEM_BATTERY, 1)


def sag_to(level: str) -> Inject:
    def inject(vehicle: Any) -> None:
        vehicle.ap.inject(level)

    return inject


def fence_breach(vehicle: Any) -> None:
    vehicle.ap.inject("fence")


def motor_cut(vehicle: Any) -> None:
    vehicle.ap.inject("motor")


def set_param(name: str, value: float) -> Inject:
    def inject(vehicle: Any) -> None:
        vehicle.ap.params.set(name, value, persist=False)

    return inject


def ardupilot_battery_low(vehicle: Any) -> None:
    """SIM_BATT_VOLTAGE between the low and the critical level."""
    ap = vehicle.ap
    between = 0.5 * (ap.params["BATT_LOW_VOLT"] + ap.params["BATT_CRT_VOLT"])
    ap.params.set("SIM_BATT_VOLTAGE", between, persist=False)


__all__ = [
    "WITHIN_S",
    "VehicleFaultRun",
    "ardupilot_battery_low",
    "fence_breach",
    "motor_cut",
    "px4_battery_off",
    "px4_gps_loss",
    "sag_to",
    "set_param",
    "vehicle_fault_flight",
]
