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

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from offboard.configuration import StrictModel, validate_config
from offboard.missions.path import TimedPath, heading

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


class SprayPass(TimedPath):
    """Lawnmower spray pass reference (see module docstring for the geometry)."""

    def __init__(self, config: SprayPassConfig | None = None, **kwargs: Any) -> None:
        if config is None:
            config = validate_config(SprayPassConfig, kwargs, "SprayPass")
        elif kwargs:
            raise TypeError("pass either a SprayPassConfig or keyword parameters, not both")
        super().__init__(
            max_yaw_rate_radps=config.max_yaw_rate_radps,
            yaw_mode=config.yaw_mode,
            fixed_yaw_rad=config.heading_rad,
            hold_s=config.hold_s,
        )
        self.config = config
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
            return heading(direction) if cfg.yaw_mode == "along_track" else cfg.heading_rad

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

        self._finish()

    def spray_line_count(self) -> int:
        return self.line_count
