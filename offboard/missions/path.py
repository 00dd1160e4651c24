"""A reference made of timed segments: straight lines, circular arcs, turns in place.

Pure. The spray pass and the field coverage plan both build their reference as one
timeline of segments. Every straight or arc segment follows a trapezoidal speed
profile (constant acceleration, cruise, constant deceleration); a rotation in place
follows a cosine yaw profile. The pump is on only on a line's pump window (a
distance range along the line). Sampling past the end holds the final point at
rest.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from offboard.frames import wrap_pi
from offboard.missions.references import ReferenceSample

YawMode = Literal["along_track", "fixed"]


@dataclass(frozen=True)
class Trapezoid:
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
    ) -> Trapezoid:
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
        return Trapezoid(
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
class LineSegment:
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
class ArcSegment:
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
class RotateInPlace:
    position: np.ndarray
    yaw_start_rad: float
    yaw_delta_rad: float
    duration_s: float


@dataclass(frozen=True)
class TimedSegment:
    t_start_s: float
    duration_s: float
    segment: LineSegment | ArcSegment | RotateInPlace
    profile: Trapezoid | None  # None only for a rotation in place


def heading(direction: np.ndarray) -> float:
    return math.atan2(direction[1], direction[0])


class TimedPath:
    """A timeline of segments, appended in order, then sampled by time.

    Subclasses append segments with :meth:`_rotate`, :meth:`_line` and :meth:`_arc`
    and call :meth:`_finish` once. ``yaw_mode`` "along_track" points the nose along
    arcs; "fixed" holds ``fixed_yaw_rad`` on them. ``hold_s`` is the rest at the end.
    """

    def __init__(
        self,
        *,
        max_yaw_rate_radps: float,
        yaw_mode: YawMode = "along_track",
        fixed_yaw_rad: float = 0.0,
        hold_s: float = 0.0,
    ) -> None:
        self.max_yaw_rate_radps = float(max_yaw_rate_radps)
        self.yaw_mode: YawMode = yaw_mode
        self.fixed_yaw_rad = float(fixed_yaw_rad)
        self.hold_s = float(hold_s)
        self._timeline: list[TimedSegment] = []
        self._starts: list[float] = []

    # -- construction ---------------------------------------------------------------
    def _append(
        self,
        segment: LineSegment | ArcSegment | RotateInPlace,
        profile: Trapezoid | None = None,
        duration_s: float | None = None,
    ) -> None:
        t0 = self._timeline[-1].t_start_s + self._timeline[-1].duration_s if self._timeline else 0.0
        if profile is not None:
            duration = profile.duration_s
        elif duration_s is not None:
            duration = float(duration_s)
        else:
            raise TypeError("a segment needs a speed profile or a duration")
        self._timeline.append(TimedSegment(t0, duration, segment, profile))
        self._starts.append(t0)

    def _rotate(self, position: np.ndarray, yaw_from: float, yaw_to: float) -> float:
        delta = wrap_pi(yaw_to - yaw_from)
        if abs(delta) > 1e-6:
            # cosine profile: peak rate = delta * pi / (2 T)
            duration = math.pi * abs(delta) / (2 * self.max_yaw_rate_radps)
            self._append(
                RotateInPlace(position.copy(), yaw_from, delta, duration), duration_s=duration
            )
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
        line = LineSegment(start.copy(), direction, length, yaw, pump_window)
        self._append(line, Trapezoid.build(length, v0, v1, vmax, accel))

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
        arc = ArcSegment(center, radius, math.atan2(offset[1], offset[0]), sense, radius * sweep)
        self._append(arc, Trapezoid.build(arc.length_m, speed, speed, speed, 1.0))
        angle = arc.angle0_rad + sense * sweep
        end: np.ndarray = center + radius * np.array([math.cos(angle), math.sin(angle), 0.0])
        return end

    def _finish(self) -> None:
        final = self._timeline[-1]
        end_state = self._evaluate(final, final.duration_s)
        self._final_position = end_state[0]
        self._final_yaw = end_state[3]
        self._motion_end_s = final.t_start_s + final.duration_s

    # -- sampling ---------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        return self._motion_end_s + self.hold_s

    def _evaluate(
        self, timed: TimedSegment, tau: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, bool]:
        """(position, velocity, acceleration, yaw, yaw_rate, yaw_accel, pump_on)."""
        seg = timed.segment
        if isinstance(seg, RotateInPlace):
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
        if isinstance(seg, LineSegment):
            yaw, yaw_rate, yaw_accel = seg.yaw_rad, 0.0, 0.0
            window = seg.pump_window_m
            pump = window is not None and window[0] - 1e-9 <= s <= window[1] + 1e-9
        else:
            if self.yaw_mode == "along_track":
                yaw = heading(tangent)
                yaw_rate, yaw_accel = yaw_rate_per_v * v, yaw_rate_per_v * a_t
            else:
                yaw, yaw_rate, yaw_accel = self.fixed_yaw_rad, 0.0, 0.0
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

    def segments(self) -> list[TimedSegment]:
        """The timeline, in order (read-only use)."""
        return list(self._timeline)
