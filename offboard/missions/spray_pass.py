"""A lawnmower spray pass over a rectangular field, as a pure reference.

Geometry (world ENU): the field is a rectangle with one corner at ``origin_enu_m``,
its *length* axis along ``heading_rad`` (0 = east, counter-clockwise) and its
*width* axis 90 deg to the left of it. Spray lines run along the length axis,
``line_spacing_m`` apart (the swath width), the first one half a spacing in from
the edge, alternating direction. Between lines the vehicle turns in the headland
outside the field: a semicircle of radius ``line_spacing_m / 2`` or, for a smaller
``turn_radius_m``, quarter arc + straight + quarter arc.

Timing: every straight segment follows a trapezoidal speed profile (constant
acceleration ``max_accel_mps2``), every turn runs at constant speed
``v_turn = min(speed, sqrt(max_lateral_accel * r))``. Each line is extended by a
run-in/run-out in the headland long enough to change between the turn speed and
the spray speed, so the vehicle crosses the whole field at ``speed_mps``.
Velocity is continuous everywhere; acceleration is bounded (it is piecewise
constant along the path, so it may jump where a profile phase or curvature
changes — by at most ``max_accel_mps2`` or ``max_lateral_accel_mps2``).

The pump is on exactly while the reference is on a spray line inside the field
rectangle, and off in the take-off climb, the transit, the headland and turns.

Take-off/approach: vertical climb from ``start_enu_m`` to ``altitude_m``, an
in-place yaw rotation (smooth, rate-limited), a straight transit to the first
line's run-in start, another in-place rotation onto the line heading, the lines,
then a hold at the end of the last run-out for ``hold_s``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from offboard.configuration import StrictModel, validate_config
from offboard.frames import wrap_pi
from offboard.missions.references import ReferenceSample

_EPS = 1e-9


class SprayPassConfig(StrictModel):
    """Parameters of a :class:`SprayPass` (also loadable from a TOML table)."""

    origin_enu_m: tuple[float, float] = (0.0, 0.0)
    width_m: float = Field(default=20.0, gt=0.0, le=5000.0)
    length_m: float = Field(default=40.0, gt=0.0, le=5000.0)
    heading_rad: float = Field(default=0.0, ge=-2 * math.pi, le=2 * math.pi)
    line_spacing_m: float = Field(default=5.0, gt=0.5, le=100.0)
    # agricultural spraying is typically flown at 3-6 m/s; the library allows more
    speed_mps: float = Field(default=4.0, gt=0.0, le=15.0)
    altitude_m: float = Field(default=3.0, gt=0.0, le=200.0)
    turn_radius_m: float | None = Field(default=None, gt=0.0)
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_yaw_rad: float = 0.0
    climb_speed_mps: float = Field(default=1.5, gt=0.0, le=10.0)
    transit_speed_mps: float | None = Field(default=None, gt=0.0, le=15.0)
    max_accel_mps2: float = Field(default=1.5, gt=0.0, le=10.0)
    max_lateral_accel_mps2: float = Field(default=2.5, gt=0.0, le=10.0)
    max_yaw_rate_radps: float = Field(default=0.6, gt=0.0, le=5.0)
    headland_margin_m: float = Field(default=1.0, ge=0.0, le=100.0)
    yaw_mode: Literal["along_track", "fixed"] = "along_track"
    hold_s: float = Field(default=2.0, ge=0.0, le=600.0)

    @model_validator(mode="after")
    def _turn_fits(self) -> SprayPassConfig:
        if self.turn_radius_m is not None and self.turn_radius_m > self.line_spacing_m / 2 + _EPS:
            raise ValueError(
                f"turn_radius_m ({self.turn_radius_m}) must be at most line_spacing_m / 2 "
                f"({self.line_spacing_m / 2}); wider turns would need skipped lines"
            )
        if self.width_m < self.line_spacing_m - _EPS:
            raise ValueError(
                f"width_m ({self.width_m}) must be at least line_spacing_m ({self.line_spacing_m})"
            )
        return self


@dataclass(frozen=True)
class _Trapezoid:
    """Speed along a segment: accelerate, cruise, decelerate with constant |a|."""

    length_m: float
    v_start: float
    v_end: float
    v_peak: float
    accel: float
    t_accel: float
    t_cruise: float
    t_decel: float

    @staticmethod
    def build(
        length_m: float, v_start: float, v_end: float, v_max: float, accel: float
    ) -> _Trapezoid:
        if v_max <= 0 or length_m <= 0:
            raise ValueError("segment needs positive length and speed")
        d_accel = (v_max**2 - v_start**2) / (2 * accel)
        d_decel = (v_max**2 - v_end**2) / (2 * accel)
        if d_accel + d_decel <= length_m:
            v_peak = v_max
        else:
            v_peak = math.sqrt((2 * accel * length_m + v_start**2 + v_end**2) / 2)
            if v_peak < max(v_start, v_end) - 1e-6:
                raise ValueError(
                    f"a {length_m:.2f} m segment cannot change speed from {v_start:.2f} to "
                    f"{v_end:.2f} m/s at {accel} m/s^2"
                )
            v_peak = max(v_peak, v_start, v_end)
            d_accel = (v_peak**2 - v_start**2) / (2 * accel)
            d_decel = (v_peak**2 - v_end**2) / (2 * accel)
        d_cruise = max(0.0, length_m - d_accel - d_decel)
        return _Trapezoid(
            length_m,
            v_start,
            v_end,
            v_peak,
            accel,
            (v_peak - v_start) / accel,
            d_cruise / v_peak,
            (v_peak - v_end) / accel,
        )

    @property
    def duration_s(self) -> float:
        return self.t_accel + self.t_cruise + self.t_decel

    def at(self, tau: float) -> tuple[float, float, float]:
        """(distance along, speed, tangential acceleration) ``tau`` s into the segment."""
        tau = min(max(tau, 0.0), self.duration_s)
        if tau < self.t_accel:
            return (
                self.v_start * tau + 0.5 * self.accel * tau**2,
                self.v_start + self.accel * tau,
                self.accel,
            )
        s1 = (self.v_start + self.v_peak) / 2 * self.t_accel
        tau -= self.t_accel
        if tau < self.t_cruise:
            return s1 + self.v_peak * tau, self.v_peak, 0.0
        s2 = s1 + self.v_peak * self.t_cruise
        tau -= self.t_cruise
        if tau < self.t_decel:
            return (
                s2 + self.v_peak * tau - 0.5 * self.accel * tau**2,
                self.v_peak - self.accel * tau,
                -self.accel,
            )
        return self.length_m, self.v_end, 0.0


@dataclass(frozen=True)
class _Line:
    start: np.ndarray  # (3,)
    direction: np.ndarray  # unit (3,)
    length_m: float
    yaw_rad: float
    # pump window along the segment (distance range inside the field), or None
    pump_window_m: tuple[float, float] | None

    def geometry(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Position, unit tangent, centripetal direction per unit speed^2, yaw rate per
        unit speed at arc length ``s``."""
        return self.start + self.direction * s, self.direction, np.zeros(3), 0.0


@dataclass(frozen=True)
class _Arc:
    center: np.ndarray  # (3,), at the flight altitude
    radius_m: float
    angle0_rad: float
    sense: float  # +1 counter-clockwise, -1 clockwise (seen from above)
    length_m: float

    def geometry(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        angle = self.angle0_rad + self.sense * s / self.radius_m
        radial = np.array([math.cos(angle), math.sin(angle), 0.0])
        tangent = self.sense * np.array([-math.sin(angle), math.cos(angle), 0.0])
        # centripetal direction per unit speed^2; curvature 1/r, yaw rate sense * v / r
        return (
            self.center + self.radius_m * radial,
            tangent,
            -radial / self.radius_m,
            self.sense / self.radius_m,
        )


@dataclass(frozen=True)
class _Rotate:
    position: np.ndarray
    yaw_start_rad: float
    yaw_delta_rad: float
    duration_s: float


@dataclass(frozen=True)
class _Timed:
    t_start_s: float
    duration_s: float
    segment: _Line | _Arc | _Rotate
    profile: _Trapezoid | None  # None only for a rotation in place


def _heading(direction: np.ndarray) -> float:
    return math.atan2(direction[1], direction[0])


class SprayPass:
    """Lawnmower spray pass reference (see module docstring for the geometry)."""

    def __init__(self, config: SprayPassConfig | None = None, **kwargs: Any) -> None:
        if config is None:
            config = validate_config(SprayPassConfig, kwargs, "SprayPass")
        elif kwargs:
            raise TypeError("pass either a SprayPassConfig or keyword parameters, not both")
        self.config = config
        self._timeline: list[_Timed] = []
        self._starts: list[float] = []
        self._build()

    # -- construction ---------------------------------------------------------------
    @property
    def turn_radius_m(self) -> float:
        cfg = self.config
        return cfg.turn_radius_m if cfg.turn_radius_m is not None else cfg.line_spacing_m / 2

    @property
    def turn_speed_mps(self) -> float:
        cfg = self.config
        return min(cfg.speed_mps, math.sqrt(cfg.max_lateral_accel_mps2 * self.turn_radius_m))

    @property
    def line_count(self) -> int:
        cfg = self.config
        return max(1, math.floor(cfg.width_m / cfg.line_spacing_m + 1e-9))

    def _append(
        self,
        segment: _Line | _Arc | _Rotate,
        profile: _Trapezoid | None = None,
        duration_s: float | None = None,
    ) -> None:
        t0 = self._timeline[-1].t_start_s + self._timeline[-1].duration_s if self._timeline else 0.0
        if profile is not None:
            duration = profile.duration_s
        elif duration_s is not None:
            duration = float(duration_s)
        else:
            raise TypeError("a segment needs a speed profile or a duration")
        self._timeline.append(_Timed(t0, duration, segment, profile))
        self._starts.append(t0)

    def _rotate(self, position: np.ndarray, yaw_from: float, yaw_to: float) -> float:
        delta = wrap_pi(yaw_to - yaw_from)
        if abs(delta) > 1e-6:
            # cosine profile: peak rate = delta * pi / (2 T)
            duration = math.pi * abs(delta) / (2 * self.config.max_yaw_rate_radps)
            self._append(_Rotate(position.copy(), yaw_from, delta, duration), duration_s=duration)
        return yaw_from + delta

    def _line(
        self,
        start: np.ndarray,
        end: np.ndarray,
        v0: float,
        v1: float,
        vmax: float,
        accel: float,
        yaw: float,
        pump_window: tuple[float, float] | None = None,
    ) -> None:
        vector = end - start
        length = float(np.linalg.norm(vector))
        if length < 1e-6:
            return
        direction = vector / length
        line = _Line(start.copy(), direction, length, yaw, pump_window)
        self._append(line, _Trapezoid.build(length, v0, v1, vmax, accel))

    def _arc(
        self,
        start: np.ndarray,
        direction: np.ndarray,
        sense: float,
        radius: float,
        sweep: float,
        speed: float,
    ) -> np.ndarray:
        left = np.array([-direction[1], direction[0], 0.0])
        center = start + sense * radius * left
        offset = start - center
        arc = _Arc(center, radius, math.atan2(offset[1], offset[0]), sense, radius * sweep)
        self._append(arc, _Trapezoid.build(arc.length_m, speed, speed, speed, 1.0))
        angle = arc.angle0_rad + sense * sweep
        end: np.ndarray = center + radius * np.array([math.cos(angle), math.sin(angle), 0.0])
        return end

    def _build(self) -> None:
        cfg = self.config
        u = np.array([math.cos(cfg.heading_rad), math.sin(cfg.heading_rad), 0.0])
        w = np.array([-u[1], u[0], 0.0])
        origin = np.array([cfg.origin_enu_m[0], cfg.origin_enu_m[1], cfg.altitude_m])
        speed, accel = cfg.speed_mps, cfg.max_accel_mps2
        v_turn = self.turn_speed_mps
        run_turn = (speed**2 - v_turn**2) / (2 * accel) + cfg.headland_margin_m
        run_stop = speed**2 / (2 * accel) + cfg.headland_margin_m
        n_lines = self.line_count

        def line_yaw(direction: np.ndarray) -> float:
            return _heading(direction) if cfg.yaw_mode == "along_track" else cfg.heading_rad

        # take-off: vertical climb holding the initial yaw
        start = np.array(cfg.start_enu_m, dtype=float)
        top = np.array([start[0], start[1], cfg.altitude_m])
        yaw = cfg.initial_yaw_rad
        climb_accel = min(accel, 1.0)
        self._line(start, top, 0.0, 0.0, cfg.climb_speed_mps, climb_accel, yaw)

        first_direction = u
        first_start = origin + w * (0.5 * cfg.line_spacing_m) - u * run_stop
        transit = first_start - top
        if float(np.linalg.norm(transit)) > 0.01:
            transit_yaw = line_yaw(transit / np.linalg.norm(transit))
            yaw = self._rotate(top, yaw, transit_yaw)
            transit_speed = cfg.transit_speed_mps or speed
            self._line(top, first_start, 0.0, 0.0, transit_speed, accel, yaw)
        yaw = self._rotate(first_start, yaw, line_yaw(first_direction))

        for k in range(n_lines):
            direction = u if k % 2 == 0 else -u
            offset = (k + 0.5) * cfg.line_spacing_m
            first, last = k == 0, k == n_lines - 1
            run_in = run_stop if first else run_turn
            run_out = run_stop if last else run_turn
            if k % 2 == 0:
                a, b = -run_in, cfg.length_m + run_out
            else:
                a, b = cfg.length_m + run_in, -run_out
            p_start = origin + w * offset + u * a
            p_end = origin + w * offset + u * b
            pump_window = (run_in, run_in + cfg.length_m)
            v0 = 0.0 if first else v_turn
            v1 = 0.0 if last else v_turn
            self._line(p_start, p_end, v0, v1, speed, accel, line_yaw(direction), pump_window)
            if last:
                break
            # headland turn towards +w (the next line)
            sense = 1.0 if k % 2 == 0 else -1.0
            radius = self.turn_radius_m
            if abs(2 * radius - cfg.line_spacing_m) < 1e-6:
                self._arc(p_end, direction, sense, radius, math.pi, v_turn)
            else:
                q = self._arc(p_end, direction, sense, radius, math.pi / 2, v_turn)
                straight = cfg.line_spacing_m - 2 * radius
                q_end = q + w * straight
                self._line(q, q_end, v_turn, v_turn, v_turn, accel, line_yaw(w))
                self._arc(q_end, w, sense, radius, math.pi / 2, v_turn)

        final = self._timeline[-1]
        end_state = self._evaluate(final, final.duration_s)
        self._final_position = end_state[0]
        self._final_yaw = end_state[3]
        self._motion_end_s = final.t_start_s + final.duration_s

    # -- sampling ---------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        return self._motion_end_s + self.config.hold_s

    def _evaluate(
        self, timed: _Timed, tau: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, bool]:
        """(position, velocity, acceleration, yaw, yaw_rate, yaw_accel, pump_on)."""
        seg = timed.segment
        if isinstance(seg, _Rotate):
            x = min(max(tau / seg.duration_s, 0.0), 1.0)
            yaw = seg.yaw_start_rad + seg.yaw_delta_rad * (1 - math.cos(math.pi * x)) / 2
            scale = math.pi / seg.duration_s
            rate = seg.yaw_delta_rad * math.sin(math.pi * x) * scale / 2
            yaw_accel = seg.yaw_delta_rad * math.cos(math.pi * x) * scale**2 / 2
            zero = np.zeros(3)
            return seg.position.copy(), zero, zero, yaw, rate, yaw_accel, False
        profile = timed.profile
        assert profile is not None  # every segment but a rotation in place has one
        s, v, a_t = profile.at(tau)
        position, tangent, normal_per_v2, yaw_rate_per_v = seg.geometry(s)
        velocity = tangent * v
        acceleration = tangent * a_t + normal_per_v2 * v * v
        if isinstance(seg, _Line):
            yaw, yaw_rate, yaw_accel = seg.yaw_rad, 0.0, 0.0
            window = seg.pump_window_m
            pump = window is not None and window[0] - 1e-9 <= s <= window[1] + 1e-9
        else:
            if self.config.yaw_mode == "along_track":
                yaw = _heading(tangent)
                yaw_rate, yaw_accel = yaw_rate_per_v * v, yaw_rate_per_v * a_t
            else:
                yaw, yaw_rate, yaw_accel = self.config.heading_rad, 0.0, 0.0
            pump = False
        return position, velocity, acceleration, yaw, yaw_rate, yaw_accel, pump

    def sample(self, t_s: float) -> ReferenceSample:
        t = max(float(t_s), 0.0)
        if t >= self._motion_end_s:
            zero = np.zeros(3)
            return ReferenceSample(
                self._final_position, zero, zero, wrap_pi(self._final_yaw), 0.0, False
            )
        index = bisect.bisect_right(self._starts, t) - 1
        timed = self._timeline[index]
        position, velocity, acceleration, yaw, rate, yaw_accel, pump = self._evaluate(
            timed, t - timed.t_start_s
        )
        return ReferenceSample(
            position, velocity, acceleration, wrap_pi(yaw), rate, pump, yaw_accel
        )

    def segment_boundaries_s(self) -> list[float]:
        """Start times of every segment (acceleration may jump there)."""
        return list(self._starts)

    def spray_line_count(self) -> int:
        return self.line_count
