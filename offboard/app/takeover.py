"""Taking over a vehicle the pilot has flown up: what the autopilot is flying now.

The thrust model must start from the thrust the autopilot holds the vehicle
with, so that our first setpoint asks for the same thrust (bumpless). Sources,
on PX4 the ATTITUDE_TARGET thrust it streams while holding (what it flies at
this moment), then ``MPC_THR_HOVER`` (its hover-thrust estimator starts from
it); on ArduPilot ``MOT_THST_HOVER`` first (it learns it in flight and keeps
it; its ATTITUDE_TARGET thrust need not be a collective thrust), then the
stream.
"""

from __future__ import annotations

import asyncio
import math
import statistics
import time
from dataclasses import dataclass

from offboard.app.mission_factory import ground_height_m, heights_summary
from offboard.app.step import ControlStep
from offboard.autopilot import AutopilotDriver, PrepareReport, TelemetryDecoder
from offboard.frames import quat_to_rotation_matrix
from offboard.profile import Profile

HOVER_PARAMS = {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
# collect the streamed thrust this long (it wobbles with the autopilot's loop)
THRUST_SAMPLE_S = 1.0
# only a vehicle holding still tells its hover thrust
MAX_VERTICAL_SPEED_MPS = 0.5


@dataclass(frozen=True)
class AutopilotHover:
    thrust_norm: float
    tilt_cos: float
    source: str  # "ATTITUDE_TARGET", "MPC_THR_HOVER", ...


async def autopilot_hover(
    driver: AutopilotDriver, decoder: TelemetryDecoder, sample_s: float = THRUST_SAMPLE_S
) -> AutopilotHover | None:
    """The thrust the autopilot hovers with now (None: it tells none)."""
    if driver.name == "ardupilot":
        return await _hover_param(driver) or await _streamed_thrust(decoder, sample_s)
    return await _streamed_thrust(decoder, sample_s) or await _hover_param(driver)


async def _hover_param(driver: AutopilotDriver) -> AutopilotHover | None:
    name = HOVER_PARAMS.get(driver.name)
    if name is None:
        return None
    value = await driver.link.read_param(name, retries=2)
    if value is None or not math.isfinite(value) or not 0.0 < value < 1.0:
        return None
    return AutopilotHover(float(value), 1.0, name)


async def _streamed_thrust(decoder: TelemetryDecoder, sample_s: float) -> AutopilotHover | None:
    samples: list[tuple[float, float]] = []
    last_count = decoder.thrust_target_stamp.count
    deadline = time.monotonic() + sample_s
    while time.monotonic() < deadline:
        await asyncio.sleep(0.02)
        stamp = decoder.thrust_target_stamp
        if stamp.count == last_count or not decoder.has_state:
            continue
        last_count = stamp.count
        state = decoder.state()
        if abs(float(state.velocity_enu_mps[2])) > MAX_VERTICAL_SPEED_MPS:
            continue
        tilt_cos = float(quat_to_rotation_matrix(state.q_body_to_enu)[2, 2])
        samples.append((decoder.thrust_target, tilt_cos))
    if len(samples) < 3:
        return None
    thrust = statistics.median(s[0] for s in samples)
    tilt_cos = statistics.median(s[1] for s in samples)
    return AutopilotHover(thrust, tilt_cos, "ATTITUDE_TARGET")


HOME_WAIT_S = 3.0


async def prepare_takeover(
    profile: Profile,
    driver: AutopilotDriver,
    decoder: TelemetryDecoder,
    step: ControlStep,
    total_mass_kg: float,
    report: PrepareReport,
) -> None:
    """Before the pre-stream: where heights are measured from, and (taking over in the
    air) the thrust model started from the autopilot's hover. Both go in the report."""
    airborne = profile.flight.takeoff == "airborne"
    if airborne:
        deadline = time.monotonic() + HOME_WAIT_S
        while decoder.home_enu_m is None and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
    if decoder.has_state:
        state = decoder.state()
        ground_z = ground_height_m(profile, state, decoder.home_enu_m)
        if not airborne:
            source = "the ground the vehicle stands on"
        elif decoder.home_enu_m is not None:
            source = "home (HOME_POSITION)"
        else:
            source = "the local origin (no HOME_POSITION)"
        detail = heights_summary(profile, ground_z, source)
        if airborne:
            detail += f"; vehicle at {float(state.position_enu_m[2]) - ground_z:.1f} m"
        report.add("heights", True, detail, fatal=False)
    if not airborne:
        return
    hover = await autopilot_hover(driver, decoder)
    model = step.thrust_model
    if hover is not None and model.start_from_hover(
        hover.thrust_norm, total_mass_kg, hover.tilt_cos
    ):
        report.add(
            "hover thrust",
            True,
            f"{hover.thrust_norm:.3f} from {hover.source} "
            f"(thrust model {model.thrust_scale_n:.0f} N at full thrust)",
            fatal=False,
        )
    else:
        why = "none reported" if hover is None else f"{hover.thrust_norm:.3f} implausible"
        report.add(
            "hover thrust",
            False,
            f"{why}; from the profile's sizing ({model.thrust_scale_n:.0f} N at full thrust)",
            fatal=False,
        )
