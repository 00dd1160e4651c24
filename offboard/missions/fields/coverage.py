"""Coverage of a field: parallel spray lines inside it and the reference that flies them.

Pure (shapely geometry over local metres; no I/O).

Planning (:func:`plan_coverage`):

* the sprayable area is the boundary shrunk by ``headland_m`` minus the exclusion
  zones grown by ``exclusion_buffer_m``;
* spray lines run along ``heading_deg`` (degrees from east, counter-clockwise;
  None: along the boundary's longest edge), ``swath_m`` apart, centred across the
  area; each is clipped to the area and, beside an exclusion zone, to where its
  whole swath keeps ``exclusion_buffer_m`` from the zone (the zone grown by the
  buffer and swept half a swath either side across the lines); so a line that meets
  an exclusion zone is split and neither it nor its swath passes over the zone;
  pieces shorter than ``min_line_m`` are dropped;
* the pieces are flown back and forth (boustrophedon), row by row.

Flying (:class:`CoverageReference`, the same timed segments as the spray pass):

* each piece is extended by a run-in / run-out (pump off) long enough to change
  between the turn speed and the spray speed, so the field is crossed at
  ``speed_mps``; the extensions stop short of exclusion zones and the fence (the
  vehicle then slows while still spraying);
* between rows a U-turn when it fits: a semicircle of radius half the row spacing
  at ``v_turn = min(speed, sqrt(a_lat r))`` with ``a_lat = g tan(turn_tilt)`` (the
  tilt the vehicle may spend on turning, from its tilt limit), inside the fence and
  clear of the exclusion zones; otherwise (and between pieces of one row, around an
  exclusion zone) a stop-and-turn: stop, fly the shortest way around the grown
  exclusion zones inside the fence (straight legs, rest at each corner, turning in
  place), turn onto the next line.

The pump is on over the pieces, ``pump_lead_s`` early (at the spray speed) so that
the lag of the pump reaching the nozzles is centred on the line ends.
"""

from __future__ import annotations

import bisect
import dataclasses
import heapq
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import shapely
from pydantic import Field as PydanticField
from shapely import affinity
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.geometry.base import BaseGeometry

from offboard.configuration import StrictModel
from offboard.missions.fields.as_applied import NozzlePattern
from offboard.missions.fields.field import FieldError, LocalField
from offboard.missions.path import TimedPath, heading

GRAVITY_MPS2 = 9.80665
# a turn slower than this is no turn: stop and turn in place instead
MIN_TURN_SPEED_MPS = 0.5
# transit legs keep this much farther from the exclusion zones than the line ends
_CLEAR_M = 0.25


class FieldMission(StrictModel):
    """``[mission.field]``: fly the coverage of a field drawn in a file."""

    path: Path  # .kml, .geojson / .json, QGroundControl .plan (relative to the profile)
    swath_m: float = PydanticField(5.0, gt=0.5, le=50.0)  # the spray boom's effective swath
    heading_deg: float | None = PydanticField(None, ge=-360.0, le=360.0)  # None: longest edge
    headland_m: float = PydanticField(1.0, ge=0.0, le=100.0)  # no line closer to the boundary
    exclusion_buffer_m: float = PydanticField(2.0, ge=0.5, le=100.0)  # kept from exclusions
    fence_margin_m: float = PydanticField(10.0, ge=1.0, le=200.0)  # fence: boundary + margin
    speed_mps: float = PydanticField(4.0, gt=0.0, le=15.0)
    altitude_m: float = PydanticField(3.0, gt=0.0, le=100.0)  # above the take-off ground
    transit_speed_mps: float | None = PydanticField(None, gt=0.0, le=15.0)
    max_accel_mps2: float = PydanticField(1.5, gt=0.0, le=10.0)
    max_yaw_rate_radps: float = PydanticField(0.6, gt=0.0, le=5.0)
    # share of limits.max_tilt_deg a turn may use (the rest is the controller's margin)
    turn_tilt_fraction: float = PydanticField(0.5, gt=0.0, le=1.0)
    turns: Literal["auto", "stop"] = "auto"  # auto: U-turns where they fit
    min_line_m: float = PydanticField(1.0, ge=0.0, le=100.0)
    # switch the pump this early (on and off) for the lag of pump and boom to reach the
    # nozzles: a first-order lag tau reaches half its flow (and half of it is left)
    # tau ln 2 after the switch, so a lead of tau ln 2 puts those points on the line ends
    pump_lead_s: float = PydanticField(0.0, ge=0.0, le=3.0)
    # the tank runs dry mid-field: hand back (return / hold) with the breakpoint recorded,
    # for `offboard --resume RECORD` after the refill; continue: fly on, pump off
    on_empty: Literal["return", "hold", "continue"] = "return"
    # a resumed line starts this far before the breakpoint (the last of the tank thins out)
    resume_overlap_m: float = PydanticField(1.0, ge=0.0, le=20.0)
    # upload the fence (boundary + margin, exclusion zones) to the autopilot before take-off
    upload_fence: bool = True
    # the boom's lateral pattern (as_applied.py) and the as-applied map's cell
    nozzle_pattern: NozzlePattern = "trapezoid"
    as_applied_cell_m: float = PydanticField(0.5, ge=0.1, le=10.0)
    hold_s: float = PydanticField(2.0, ge=0.0, le=600.0)


@dataclass(frozen=True)
class SprayPiece:
    """One straight stretch sprayed, in travel order: ``start`` -> ``end`` (x, y m)."""

    row: int
    start: np.ndarray
    end: np.ndarray

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def direction(self) -> np.ndarray:
        d: np.ndarray = (self.end - self.start) / self.length_m
        return d


@dataclass(frozen=True)
class CoveragePlan:
    """What :func:`plan_coverage` decided, in the field's local metres."""

    field: LocalField
    config: FieldMission
    heading_rad: float
    pieces: tuple[SprayPiece, ...]
    sprayable: Polygon | MultiPolygon
    fence: Polygon
    keep_out: Polygon | MultiPolygon  # the grown exclusion zones, never flown over
    max_lateral_accel_mps2: float

    @property
    def spray_length_m(self) -> float:
        return sum(p.length_m for p in self.pieces)

    def coverage(self) -> BaseGeometry:
        """The ground the swaths of the pieces cover (flat-ended rectangles, merged)."""
        half = self.config.swath_m / 2
        strips = [LineString([p.start, p.end]).buffer(half, cap_style="flat") for p in self.pieces]
        return shapely.union_all(strips)

    def remaining(self, piece_index: int, along_m: float) -> CoveragePlan:
        """The plan from ``along_m`` into piece ``piece_index`` on (a breakpoint),
        ``config.resume_overlap_m`` earlier."""
        if not 0 <= piece_index < len(self.pieces):
            raise FieldError(f"breakpoint: line {piece_index + 1} is not in the plan")
        piece = self.pieces[piece_index]
        along = min(max(along_m - self.config.resume_overlap_m, 0.0), piece.length_m)
        rest = list(self.pieces[piece_index + 1 :])
        if piece.length_m - along >= max(self.config.min_line_m, 1e-3):
            cut = SprayPiece(piece.row, piece.start + piece.direction * along, piece.end)
            rest.insert(0, cut)
        if not rest:
            raise FieldError("breakpoint: nothing of the field is left to spray")
        return dataclasses.replace(self, pieces=tuple(rest))

    def spray_time_s(self) -> float:
        """Time with the pump on, at the spray speed (the pieces are crossed at it)."""
        return self.spray_length_m / self.config.speed_mps


def longest_edge_heading(boundary: Polygon) -> float:
    """Heading (rad from east) of the boundary's longest edge, in [0, pi)."""
    xy = np.asarray(boundary.exterior.coords)
    edges = np.diff(xy, axis=0)
    k = int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))
    return math.atan2(edges[k, 1], edges[k, 0]) % math.pi


def plan_coverage(
    field: LocalField,
    config: FieldMission,
    max_tilt_rad: float,
    start_xy: tuple[float, float] | None = None,
) -> CoveragePlan:
    """The spray lines over ``field`` (see the module docstring). ``start_xy``: where
    the vehicle takes off; the coverage begins at the corner nearest to it."""
    area = field.sprayable(config.headland_m, config.exclusion_buffer_m)
    if config.heading_deg is None:
        heading_rad = longest_edge_heading(field.boundary)
    else:
        heading_rad = math.radians(config.heading_deg)
    # in the rotated frame the lines run along +x'
    rotated = affinity.rotate(area, -heading_rad, origin=(0.0, 0.0), use_radians=True)
    x0, y0, x1, y1 = rotated.bounds
    swath = config.swath_m
    # where a line may run: its whole swath (half a swath either side, across) keeps
    # the buffer from the exclusion zones; along the line the boom lays nothing ahead
    zones = affinity.rotate(
        field.keep_out(config.exclusion_buffer_m), -heading_rad, origin=(0.0, 0.0), use_radians=True
    )
    lanes: BaseGeometry = affinity.rotate(
        field.boundary.buffer(-config.headland_m, join_style="mitre"),
        -heading_rad,
        origin=(0.0, 0.0),
        use_radians=True,
    )
    if not zones.is_empty:
        swept = shapely.union_all(
            [affinity.translate(zones, 0.0, swath / 2 * f) for f in np.linspace(-1.0, 1.0, 17)]
        )
        lanes = lanes.difference(swept)
    rows = max(1, math.ceil((y1 - y0) / swath - 1e-6))
    first = y0 + ((y1 - y0) - rows * swath) / 2 + swath / 2
    cos_h, sin_h = math.cos(heading_rad), math.sin(heading_rad)

    def unrotate(x: float, y: float) -> np.ndarray:
        return np.array([x * cos_h - y * sin_h, x * sin_h + y * cos_h])

    row_spans: list[tuple[float, list[tuple[float, float]]]] = []
    for k in range(rows):
        y = first + k * swath
        cut = LineString([(x0 - 1.0, y), (x1 + 1.0, y)]).intersection(lanes)
        spans = sorted(
            (min(c[0] for c in g.coords), max(c[0] for c in g.coords))
            for g in getattr(cut, "geoms", [cut])
            if isinstance(g, LineString) and not g.is_empty
        )
        spans = [s for s in spans if s[1] - s[0] >= max(config.min_line_m, 1e-6)]
        if spans:
            row_spans.append((y, spans))
    best: list[SprayPiece] = []
    best_distance = math.inf
    # four ways to fly the rows: from the first or the last row, first line forwards or
    # backwards; the one that starts nearest the take-off point
    for rows_reversed in (False, True):
        for first_forward in (True, False):
            order = list(reversed(row_spans)) if rows_reversed else row_spans
            pieces: list[SprayPiece] = []
            for row_index, (y, spans) in enumerate(order):
                forward = (row_index % 2 == 0) == first_forward
                ordered = spans if forward else list(reversed(spans))
                for a, b in ordered:
                    ends = (unrotate(a, y), unrotate(b, y))
                    start, end = ends if forward else ends[::-1]
                    pieces.append(SprayPiece(row_index, start, end))
            if not pieces:
                break
            distance = (
                0.0
                if start_xy is None
                else float(np.linalg.norm(pieces[0].start - np.asarray(start_xy, dtype=float)))
            )
            if distance < best_distance - 1e-9:
                best, best_distance = pieces, distance
    pieces = best
    if not pieces:
        raise FieldError(
            f"field {field.name!r}: no spray line of at least {config.min_line_m:g} m fits"
        )
    fence = field.boundary.buffer(config.fence_margin_m, join_style="mitre")
    assert isinstance(fence, Polygon)
    a_lat = GRAVITY_MPS2 * math.tan(config.turn_tilt_fraction * max_tilt_rad)
    return CoveragePlan(
        field,
        config,
        heading_rad,
        tuple(pieces),
        area,
        fence,
        field.keep_out(config.exclusion_buffer_m - _CLEAR_M),
        a_lat,
    )


class _Router:
    """Shortest ways between points inside the fence around the grown exclusion zones
    (a visibility graph over the zones' corners)."""

    def __init__(self, fence: Polygon, keep_out: Polygon | MultiPolygon) -> None:
        self._fence = fence
        self.keep_out = keep_out
        corners: list[np.ndarray] = []
        if not keep_out.is_empty:
            grown = keep_out.buffer(_CLEAR_M + 0.05, quad_segs=2, join_style="mitre")
            for poly in getattr(grown, "geoms", [grown]):
                corners.extend(np.asarray(poly.exterior.coords)[:-1])
        self.corners = [c for c in corners if fence.contains(Point(c))]

    def clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        if float(np.linalg.norm(b - a)) < 1e-9:
            return True
        leg = LineString([a, b])
        if not self._fence.covers(leg):
            return False
        return self.keep_out.is_empty or not leg.intersects(self.keep_out)

    def route(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """Waypoints from ``a`` to ``b`` (both included)."""
        if self.clear(a, b):
            return [a, b]
        nodes = [a, b, *self.corners]
        dist = {0: 0.0}
        previous: dict[int, int] = {}
        queue = [(0.0, 0)]
        done: set[int] = set()
        while queue:
            d, i = heapq.heappop(queue)
            if i in done:
                continue
            done.add(i)
            if i == 1:
                break
            for j in range(1, len(nodes)):
                if j in done or not self.clear(nodes[i], nodes[j]):
                    continue
                nd = d + float(np.linalg.norm(nodes[j] - nodes[i]))
                if nd < dist.get(j, math.inf):
                    dist[j] = nd
                    previous[j] = i
                    heapq.heappush(queue, (nd, j))
        if 1 not in done:
            raise FieldError(
                "no way between two spray lines inside the fence that keeps clear of the "
                "exclusion zones (a wider fence margin or a smaller exclusion buffer?)"
            )
        path = [b]
        i = 1
        while i != 0:
            i = previous[i]
            path.append(nodes[i])
        return list(reversed(path))

    def free_length(self, start: np.ndarray, direction: np.ndarray, wanted: float) -> float:
        """How far (up to ``wanted``) one may fly straight on from ``start``."""
        if wanted <= 0.0:
            return 0.0
        ray = LineString([start, start + direction * wanted])
        outside = box(*ray.buffer(1.0).bounds).difference(self._fence)
        blocked = outside if self.keep_out.is_empty else outside.union(self.keep_out)
        hit = ray.intersection(blocked)
        if hit.is_empty:
            return wanted
        nearest = min(ray.project(Point(c)) for c in shapely.get_coordinates(hit))
        return max(0.0, nearest - 0.3)


class CoverageReference(TimedPath):
    """The flight over a :class:`CoveragePlan`, from ``start_enu_m`` (where the vehicle
    stands or hovers) at ``altitude_z_m`` (local z of the spray height)."""

    def __init__(
        self,
        plan: CoveragePlan,
        start_enu_m: np.ndarray,
        altitude_z_m: float,
        *,
        initial_yaw_rad: float = 0.0,
        climb_speed_mps: float = 1.0,
    ) -> None:
        cfg = plan.config
        super().__init__(max_yaw_rate_radps=cfg.max_yaw_rate_radps, hold_s=cfg.hold_s)
        self.plan = plan
        self.config = cfg
        self.altitude_z_m = float(altitude_z_m)
        self._router = _Router(plan.fence, plan.keep_out)
        start = np.asarray(start_enu_m, dtype=float)
        if not plan.fence.contains(Point(start[:2])):
            raise FieldError(
                f"field {plan.field.name!r}: the take-off point ({start[0]:.1f}, {start[1]:.1f}) m "
                f"is outside the fence (boundary + {cfg.fence_margin_m:g} m)"
            )
        self.turns: list[str] = []  # "u" or "stop" between consecutive pieces
        self._segment_piece: dict[int, int] = {}  # timeline index -> piece index
        self._build(start, float(initial_yaw_rad), climb_speed_mps)

    def _at(self, xy: np.ndarray) -> np.ndarray:
        return np.array([xy[0], xy[1], self.altitude_z_m])

    def _fly_route(self, points: list[np.ndarray], yaw: float) -> float:
        """Straight legs at the transit speed, at rest at each corner, nose along each."""
        cfg = self.config
        speed = cfg.transit_speed_mps or cfg.speed_mps
        for a, b in itertools.pairwise(points):
            if float(np.linalg.norm(b - a)) < 1e-3:
                continue
            leg_yaw = heading(np.append(b - a, 0.0))
            yaw = self._rotate(self._at(a), yaw, leg_yaw)
            self._line(self._at(a), self._at(b), 0.0, 0.0, speed, cfg.max_accel_mps2, yaw)
        return yaw

    def _u_turn(
        self, piece: SprayPiece, nxt: SprayPiece, v_turn: float, run_turn: float
    ) -> tuple[float, float, float] | None:
        """(run-out of ``piece``, run-in of ``nxt``, radius) of a U-turn, or None."""
        d = piece.direction
        if float(np.dot(d, nxt.direction)) > -0.999:
            return None
        lateral = np.array([-d[1], d[0]])
        spacing = float(np.dot(nxt.start - piece.end, lateral))
        radius = abs(spacing) / 2
        if radius < 0.5:
            return None
        along_end = float(np.dot(piece.end, d))
        along_next = float(np.dot(nxt.start, d))
        turn_at = max(along_end, along_next) + run_turn
        out_len, in_len = turn_at - along_end, turn_at - along_next
        p_turn = piece.end + d * out_len
        sense = 1.0 if spacing > 0 else -1.0
        centre = p_turn + sense * lateral * radius
        angles = np.linspace(0.0, math.pi, 24)
        radial0 = p_turn - centre
        arc = [
            centre
            + np.array(
                [
                    radial0[0] * math.cos(sense * t) - radial0[1] * math.sin(sense * t),
                    radial0[0] * math.sin(sense * t) + radial0[1] * math.cos(sense * t),
                ]
            )
            for t in angles
        ]
        path = LineString([piece.end, *arc, nxt.start])
        router = self._router
        if not router._fence.covers(path):
            return None
        if not router.keep_out.is_empty and path.intersects(router.keep_out):
            return None
        return out_len, in_len, radius

    def _build(self, start: np.ndarray, yaw: float, climb_speed_mps: float) -> None:
        cfg, plan = self.config, self.plan
        speed, accel = cfg.speed_mps, cfg.max_accel_mps2
        run_stop = speed**2 / (2 * accel)
        pieces = plan.pieces
        # the climb, holding the yaw
        top = np.array([start[0], start[1], self.altitude_z_m])
        self._line(start, top, 0.0, 0.0, climb_speed_mps, min(accel, 1.0), yaw)
        # decide every junction first: how each piece is entered and left
        n = len(pieces)
        turn_plan: list[tuple[float, float, float] | None] = [None] * max(n - 1, 0)
        v_turns = [0.0] * max(n - 1, 0)
        for k in range(n - 1):
            a, b = pieces[k], pieces[k + 1]
            if cfg.turns != "auto" or a.row == b.row:
                continue
            radius = abs(float(np.dot(b.start - a.end, [-a.direction[1], a.direction[0]]))) / 2
            v_turn = min(speed, math.sqrt(plan.max_lateral_accel_mps2 * radius))
            if v_turn < MIN_TURN_SPEED_MPS:
                continue
            run_turn = (speed**2 - v_turn**2) / (2 * accel)
            turn_plan[k] = self._u_turn(a, b, v_turn, run_turn)
            v_turns[k] = v_turn
        self.turns = ["u" if t is not None else "stop" for t in turn_plan]
        for k, piece in enumerate(pieces):
            d = piece.direction
            d3 = np.append(d, 0.0)
            line_yaw = heading(d3)
            entering = turn_plan[k - 1] if k > 0 else None
            leaving = turn_plan[k] if k < n - 1 else None
            v0 = v_turns[k - 1] if entering is not None else 0.0
            v1 = v_turns[k] if leaving is not None else 0.0
            run_in = (
                entering[1]
                if entering is not None
                else self._router.free_length(piece.start, -d, run_stop)
            )
            run_out = (
                leaving[0]
                if leaving is not None
                else self._router.free_length(piece.end, d, run_stop)
            )
            line_start = piece.start - d * run_in
            line_end = piece.end + d * run_out
            if entering is None:
                # stop-and-turn into this line: route from where we are, turn onto it
                here = self._timeline[-1]
                position = self._evaluate(here, here.duration_s)[0]
                route = self._router.route(position[:2], line_start)
                yaw = self._fly_route(route, yaw)
                yaw = self._rotate(self._at(line_start), yaw, line_yaw)
            lead = min(cfg.pump_lead_s * speed, run_in)
            window = (run_in - lead, run_in + piece.length_m - lead)
            self._segment_piece[len(self._timeline)] = k
            self._line(
                self._at(line_start),
                self._at(line_end),
                v0,
                v1,
                speed,
                accel,
                line_yaw,
                window,
            )
            yaw = line_yaw
            if leaving is not None:
                nxt = pieces[k + 1]
                radius = leaving[2]
                lateral = np.array([-d[1], d[0]])
                sense = 1.0 if float(np.dot(nxt.start - piece.end, lateral)) > 0 else -1.0
                self._arc(self._at(line_end), d3, sense, radius, math.pi, v_turns[k])
                yaw = heading(-d3)
        self._finish()

    def breakpoint(self, t_s: float, xy_m: np.ndarray) -> tuple[int, float]:
        """(piece index, metres along it) where spraying stopped: the line being flown
        at ``t_s`` (or the last one before it), the vehicle at ``xy_m`` projected on it."""
        index = max(0, bisect.bisect_right(self._starts, max(t_s, 0.0)) - 1)
        while index > 0 and index not in self._segment_piece:
            index -= 1
        k = self._segment_piece.get(index, 0)
        piece = self.plan.pieces[k]
        along = float(np.dot(np.asarray(xy_m, dtype=float)[:2] - piece.start, piece.direction))
        return k, min(max(along, 0.0), piece.length_m)

    @property
    def spray_line_count(self) -> int:
        return len(self.plan.pieces)
