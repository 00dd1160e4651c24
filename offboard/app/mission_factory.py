"""The reference a profile's ``[mission]`` asks for, and the flight plan around it."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from offboard.app.plan import FlightPlan
from offboard.configuration import ConfigError
from offboard.missions import CsvReference, HoverReference, PaperTrajectory, Reference, SprayPass
from offboard.missions.fields import Field, FieldError, load_field
from offboard.missions.fields.coverage import (
    CoveragePlan,
    CoverageReference,
    SprayPiece,
    plan_coverage,
)
from offboard.missions.fields.fence import FenceVertex, PolygonFence, fence_vertices, polygon_ring
from offboard.profile import Profile
from offboard.state import VehicleState

# the plan is sampled this often to check it against the fence before take-off
PLAN_CHECK_STEP_S = 0.1


class FieldSite:
    """A profile's field (``mission.field``), read once; placed in the autopilot's local
    frame once its home position is known (:meth:`place`)."""

    def __init__(self, profile: Profile) -> None:
        config = profile.mission.field
        if config is None:
            raise ConfigError("mission.field: kind 'field' needs a field file")
        self.profile = profile
        self.config = config
        try:
            self.field: Field = load_field(config.path)
            # plan once in the field's own frame: a field that cannot be covered is a
            # configuration error found before the link opens
            self.own_plan = plan_coverage(self.field.local(), config, profile.limits.max_tilt_rad)
        except FieldError as exc:
            raise ConfigError(f"mission.field.path: {exc}") from None

    def place(
        self,
        home_lat_lon_deg: tuple[float, float],
        home_enu_m: np.ndarray,
        start_xy: tuple[float, float] | None = None,
        lines_lat_lon: list[list[float]] | None = None,
    ) -> CoveragePlan:
        """The coverage in the autopilot's local frame: the field projected around its
        home (``home_lat_lon_deg``) and shifted to where home is in that frame.
        ``lines_lat_lon``: fly these lines (lat0, lon0, lat1, lon1, row), the ones a
        refill stop left (:func:`resume_lines`), instead of the whole plan's."""
        offset = (float(home_enu_m[0]), float(home_enu_m[1]))
        try:
            local = self.field.local(origin=home_lat_lon_deg, offset_en_m=offset)
            plan = plan_coverage(
                local, self.config, self.profile.limits.max_tilt_rad, start_xy=start_xy
            )
        except (FieldError, ValueError) as exc:
            raise ConfigError(f"mission.field.path: {exc}") from None
        if lines_lat_lon is None:
            return plan
        pieces = []
        for lat0, lon0, lat1, lon1, row in lines_lat_lon:
            east, north = local.projection.to_local([lat0, lat1], [lon0, lon1])
            start = np.array([east[0] + offset[0], north[0] + offset[1]])
            end = np.array([east[1] + offset[0], north[1] + offset[1]])
            pieces.append(SprayPiece(int(row), start, end))
        if not pieces:
            raise ConfigError("--resume: the record has no lines left to spray")
        return dataclasses.replace(plan, pieces=tuple(pieces))


def resume_lines(record: Path) -> list[list[float]]:
    """The lines a flight record's refill stop left (``summary.json`` ``breakpoint``)."""
    path = record / "summary.json" if record.is_dir() else record
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume {record}: not a flight record ({exc})") from None
    breakpoint_ = summary.get("breakpoint") if isinstance(summary, dict) else None
    if not isinstance(breakpoint_, dict) or not breakpoint_.get("remaining_lines_lat_lon_deg"):
        raise ConfigError(
            f"--resume {record}: the flight has no breakpoint (its tank did not run dry)"
        )
    lines = breakpoint_["remaining_lines_lat_lon_deg"]
    return [[float(v) for v in line] for line in lines]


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
    if mission.kind == "field":
        # the field in its own frame, from its first corner: what build_plan flies once
        # the field is placed at the autopilot's home
        site = FieldSite(profile)
        corner = np.append(np.asarray(site.own_plan.field.boundary.exterior.coords[0]), 0.0)
        try:
            return CoverageReference(
                site.own_plan,
                corner,
                site.config.altitude_m,
                climb_speed_mps=mission.climb_speed_mps,
            )
        except FieldError as exc:
            raise ConfigError(f"mission.field.path: {exc}") from None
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
    profile: Profile,
    state: VehicleState,
    ground_z_m: float,
    coverage: CoveragePlan | None = None,
) -> tuple[FlightPlan, Reference]:
    """The flight plan from the vehicle's state at engage: the reference starts at its
    position, velocity and yaw (zero error), and the mission joins from there.
    ``coverage``: a field mission's plan, placed in the local frame (:class:`FieldSite`)."""
    airborne = profile.flight.takeoff == "airborne"
    if profile.mission.kind == "field":
        return _field_plan(profile, state, ground_z_m, coverage)
    height = float(state.position_enu_m[2]) - ground_z_m
    mission = build_mission(profile, start_height_m=max(height, 0.0) if airborne else 0.0)
    plan = _flight_plan(
        profile, mission, state, ground_z_m, relative_to_start=profile.mission.relative_to_start
    )
    return plan, mission


def _flight_plan(
    profile: Profile,
    mission: Reference,
    state: VehicleState,
    ground_z_m: float,
    *,
    relative_to_start: bool,
    fence: PolygonFence | None = None,
    on_empty: str | None = None,
) -> FlightPlan:
    """The plan around ``mission`` from where the vehicle is, with the profile's
    climb, landing and (airborne take-over) the vehicle's own velocity and yaw."""
    airborne = profile.flight.takeoff == "airborne"
    return FlightPlan(
        mission,
        state.position_enu_m,
        relative_to_start=relative_to_start,
        climb_speed_mps=profile.mission.climb_speed_mps,
        land_speed_mps=profile.mission.land_speed_mps,
        land=profile.flight.landing == "offboard",
        ground_z_m=ground_z_m,
        start_velocity_enu_mps=state.velocity_enu_mps if airborne else None,
        start_yaw_rad=state.yaw_rad if airborne else None,
        fence=fence,
        on_empty=on_empty,
    )


def _field_plan(
    profile: Profile, state: VehicleState, ground_z_m: float, coverage: CoveragePlan | None
) -> tuple[FlightPlan, Reference]:
    if coverage is None:
        raise ConfigError(
            "mission.field: the field is placed by the autopilot's home position "
            "(HOME_POSITION with latitude and longitude), which has not come"
        )
    config = coverage.config
    try:
        mission = CoverageReference(
            coverage,
            state.position_enu_m,
            ground_z_m + config.altitude_m,
            initial_yaw_rad=state.yaw_rad,
            climb_speed_mps=profile.mission.climb_speed_mps,
        )
    except FieldError as exc:
        raise ConfigError(f"mission.field: {exc}") from None
    plan = _flight_plan(
        profile,
        mission,
        state,
        ground_z_m,
        relative_to_start=False,
        fence=PolygonFence(coverage.fence, f"field {coverage.field.name!r} fence"),
        on_empty=None if config.on_empty == "continue" else config.on_empty,
    )
    return plan, mission


def check_field_plan(
    profile: Profile, plan: FlightPlan, coverage: CoveragePlan, liquid_aboard_l: float
) -> list[tuple[str, bool, str]]:
    """Before take-off: (name, ok, detail) of the field's checks. The whole flight stays
    inside the fence and the height band; the liquid the plan sprays is aboard."""
    checks: list[tuple[str, bool, str]] = []
    fence = plan.fence
    assert fence is not None
    times = np.arange(0.0, plan.duration_s + PLAN_CHECK_STEP_S, PLAN_CHECK_STEP_S)
    worst, worst_t, pump_s = 0.0, 0.0, 0.0
    for t in times:
        sample = plan.sample(float(t))
        outside = fence.outside_m(float(sample.position_enu_m[0]), float(sample.position_enu_m[1]))
        if outside > worst:
            worst, worst_t = outside, float(t)
        if sample.pump_on:
            pump_s += PLAN_CHECK_STEP_S
    if worst > 0.0:
        checks.append(
            (
                "field fence",
                False,
                f"the plan leaves the {fence.name} by {worst:.1f} m at {worst_t:.0f} s",
            )
        )
    else:
        checks.append(
            ("field fence", True, f"{plan.duration_s:.0f} s plan inside the {fence.name} "
             f"(boundary + {coverage.config.fence_margin_m:g} m)")
        )  # fmt: skip
    band = profile.geofence
    top = coverage.config.altitude_m
    if band.enabled and top > band.max_altitude_m:
        checks.append(
            ("field height", False, f"spray height {top:g} m is above the fence ceiling "
             f"{band.max_altitude_m:g} m (geofence.max_altitude_m)")
        )  # fmt: skip
    needed_l = pump_s * profile.tank.pump_flow_lpm / 60.0
    detail = (
        f"{len(coverage.pieces)} lines, {coverage.spray_length_m:.0f} m sprayed: "
        f"{needed_l:.1f} L at {profile.tank.pump_flow_lpm:g} L/min, {liquid_aboard_l:.1f} L aboard"
    )
    if needed_l > liquid_aboard_l + 1e-6:
        if coverage.config.on_empty == "continue":
            checks.append(("field liquid", False, detail + "; the field needs a refill stop "
                           "(mission.field.on_empty = 'continue' makes none)"))  # fmt: skip
        else:
            loads = math.ceil(needed_l / max(profile.tank.capacity_l, 1e-9))
            checks.append(
                ("field liquid", True, detail + f"; about {loads} tank loads: a refill stop "
                 f"({coverage.config.on_empty}) when it runs dry, then offboard --resume")
            )  # fmt: skip
    else:
        checks.append(("field liquid", True, detail))
    return checks


def fence_for_autopilot(site: FieldSite, coverage: CoveragePlan) -> list[FenceVertex]:
    """The fence the autopilot gets: the field's fence (boundary + margin) as the
    inclusion polygon and the exclusion zones as drawn, in lat / lon."""
    ring = polygon_ring(coverage.fence)
    lat, lon = coverage.field.to_geodetic([p[0] for p in ring], [p[1] for p in ring])
    inclusion = [(float(a), float(o)) for a, o in zip(lat, lon, strict=True)]
    try:
        return fence_vertices(inclusion, site.field.exclusions)
    except ValueError as exc:
        raise ConfigError(f"mission.field: {exc}") from None


def field_summary(site: FieldSite, coverage: CoveragePlan) -> dict[str, object]:
    """The field and its plan for the flight record (rings in lat / lon degrees; the
    local frame is the autopilot's: ``origin_lat_lon_deg`` at ``origin_enu_m``)."""
    local = coverage.field
    sprayable = coverage.sprayable
    return {
        "name": site.field.name,
        "file": str(site.config.path),
        "boundary_lat_lon_deg": [list(p) for p in site.field.boundary],
        "exclusions_lat_lon_deg": [[list(p) for p in zone] for zone in site.field.exclusions],
        "origin_lat_lon_deg": [local.projection.origin_lat_deg, local.projection.origin_lon_deg],
        "origin_enu_m": list(local.offset_en_m),
        "area_m2": round(local.area_m2, 2),
        "sprayable_m2": round(float(sprayable.area), 2),
        "planned_coverage_m2": round(float(coverage.coverage().intersection(sprayable).area), 2),
        "heading_deg": round(math.degrees(coverage.heading_rad), 3),
        "swath_m": coverage.config.swath_m,
        "lines": [[round(float(v), 3) for v in (*p.start, *p.end)] for p in coverage.pieces],
        "spray_length_m": round(coverage.spray_length_m, 2),
        "fence_margin_m": coverage.config.fence_margin_m,
    }


def heights_summary(profile: Profile, ground_z_m: float, ground_source: str) -> str:
    """What the heights of this flight are measured from, for the pre-flight report."""
    fence = profile.geofence
    parts = [f"above {ground_source} (local z {ground_z_m:+.2f} m)"]
    if profile.mission.kind == "spray_pass":
        parts.append(f"mission {profile.mission.spray_pass.altitude_m:.1f} m")
    if profile.mission.field is not None:
        parts.append(f"field {profile.mission.field.altitude_m:.1f} m")
    if fence.enabled:
        parts.append(
            f"fence floor {fence.min_altitude_m:+.1f} m, ceiling {fence.max_altitude_m:.1f} m"
        )
    else:
        parts.append("fence off")
    return "; ".join(parts)
