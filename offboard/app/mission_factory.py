"""The reference a profile's ``[mission]`` asks for, and the flight plan around it."""

from __future__ import annotations

import numpy as np

from offboard.app.plan import FlightPlan
from offboard.configuration import ConfigError
from offboard.missions import CsvReference, HoverReference, PaperTrajectory, Reference, SprayPass
from offboard.profile import Profile
from offboard.state import VehicleState


def build_mission(profile: Profile, start_height_m: float = 0.0) -> Reference:
    """``start_height_m``: where the vehicle is above the take-off ground when the
    mission begins; a spray pass climbs from there (taken over in the air, it must
    not first sink to the ground it starts from on a bench)."""
    mission = profile.mission
    if mission.kind == "hover":
        h = mission.hover
        return HoverReference(
            position_enu_m=np.array(h.position_enu_m),
            yaw_rad=h.yaw_rad,
            duration_s=h.duration_s,
            pump_on=h.pump_on,
        )
    if mission.kind == "paper":
        return PaperTrajectory(duration_s=mission.paper.duration_s)
    if mission.kind == "spray_pass":
        config = mission.spray_pass
        if start_height_m > 0.0:
            x, y, _ = config.start_enu_m
            config = config.model_copy(update={"start_enu_m": (x, y, float(start_height_m))})
        return SprayPass(config)
    if mission.kind == "csv":
        if mission.csv is None:
            raise ConfigError("mission.csv: kind 'csv' needs a [mission.csv] table")
        try:
            return CsvReference(mission.csv.path, default_yaw_rad=mission.csv.default_yaw_rad)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"mission.csv.path: {exc}") from None
    raise ConfigError(f"mission.kind: unknown {mission.kind!r}")


def ground_height_m(profile: Profile, state: VehicleState, home_enu_m: np.ndarray | None) -> float:
    """The take-off ground's height in the local frame, that heights are measured from.

    On the ground it is where the vehicle stands. Taken over in the air it is the
    autopilot's home (HOME_POSITION, set where the pilot armed); without one, the
    local origin (both stacks put it where the EKF started, normally on the ground).
    """
    if profile.flight.takeoff != "airborne":
        return float(state.position_enu_m[2])
    if home_enu_m is not None and np.all(np.isfinite(home_enu_m)):
        return float(home_enu_m[2])
    return 0.0


def build_plan(
    profile: Profile, state: VehicleState, ground_z_m: float
) -> tuple[FlightPlan, Reference]:
    """The flight plan from the vehicle's state at engage: the reference starts at its
    position, velocity and yaw (zero error), and the mission joins from there."""
    airborne = profile.flight.takeoff == "airborne"
    height = float(state.position_enu_m[2]) - ground_z_m
    mission = build_mission(profile, start_height_m=max(height, 0.0) if airborne else 0.0)
    plan = FlightPlan(
        mission,
        state.position_enu_m,
        relative_to_start=profile.mission.relative_to_start,
        climb_speed_mps=profile.mission.climb_speed_mps,
        land_speed_mps=profile.mission.land_speed_mps,
        land=profile.flight.landing == "offboard",
        ground_z_m=ground_z_m,
        start_velocity_enu_mps=state.velocity_enu_mps if airborne else None,
        start_yaw_rad=state.yaw_rad if airborne else None,
    )
    return plan, mission


def heights_summary(profile: Profile, ground_z_m: float, ground_source: str) -> str:
    """What the heights of this flight are measured from, for the pre-flight report."""
    fence = profile.geofence
    parts = [f"above {ground_source} (local z {ground_z_m:+.2f} m)"]
    if profile.mission.kind == "spray_pass":
        parts.append(f"mission {profile.mission.spray_pass.altitude_m:.1f} m")
    if fence.enabled:
        parts.append(
            f"fence floor {fence.min_altitude_m:+.1f} m, ceiling {fence.max_altitude_m:.1f} m"
        )
    else:
        parts.append("fence off")
    return "; ".join(parts)
