"""A reference read from a CSV file: timed setpoints or waypoints with speeds.

Two layouts, told apart by the header row (column names, any order, case
insensitive, ``#`` comment lines and blank lines ignored):

* timed setpoints: ``t`` (s), ``x``, ``y``, ``z`` (m, world ENU), optional ``yaw``
  (rad) and ``pump`` (0/1);
* waypoints: ``x``, ``y``, ``z``, ``speed`` (m/s, the speed to fly *to* this
  waypoint from the previous one; ignored on the first row), optional ``yaw``,
  ``pump``. Times follow from the leg lengths and speeds.

Positions are interpolated by a piecewise cubic Hermite curve through the points
with Catmull-Rom tangents and zero velocity at the first and last point, so
velocity is continuous and acceleration is bounded (piecewise linear). Yaw is
interpolated linearly on the unwrapped angles. ``pump`` holds the value of the
row that starts the current leg.

Any problem raises :class:`CsvReferenceError` naming the file and the line.
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path

import numpy as np

from offboard.frames import wrap_pi
from offboard.missions.references import ReferenceSample


class CsvReferenceError(ValueError):
    """A CSV reference that cannot be used; the message names file and line."""


_ALIASES = {
    "t_s": "t",
    "time": "t",
    "time_s": "t",
    "x_m": "x",
    "y_m": "y",
    "z_m": "z",
    "yaw_rad": "yaw",
    "speed_mps": "speed",
    "pump_on": "pump",
}


class CsvReference:
    def __init__(self, path: str | Path, default_yaw_rad: float = 0.0) -> None:
        self.path = Path(path)
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            raise CsvReferenceError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise CsvReferenceError(f"{self.path}: cannot read: {exc}") from None
        self._load(text, default_yaw_rad)

    @classmethod
    def from_text(
        cls, text: str, name: str = "<csv>", default_yaw_rad: float = 0.0
    ) -> CsvReference:
        self = cls.__new__(cls)
        self.path = Path(name)
        self._load(text, default_yaw_rad)
        return self

    def _fail(self, line: int | None, message: str) -> CsvReferenceError:
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        return CsvReferenceError(f"{where}: {message}")

    def _load(self, text: str, default_yaw_rad: float) -> None:
        rows: list[tuple[int, list[str]]] = []
        for number, fields in enumerate(csv.reader(text.splitlines()), start=1):
            if (
                not fields
                or all(not f.strip() for f in fields)
                or fields[0].lstrip().startswith("#")
            ):
                continue
            rows.append((number, [f.strip() for f in fields]))
        if not rows:
            raise self._fail(None, "empty CSV, expected a header row")
        header_line, header = rows[0]
        names = [_ALIASES.get(h.lower(), h.lower()) for h in header]
        known = {"t", "x", "y", "z", "yaw", "pump", "speed"}
        for name, original in zip(names, header, strict=True):
            if name not in known:
                raise self._fail(
                    header_line, f"unknown column {original!r} (expected {sorted(known)})"
                )
        if len(set(names)) != len(names):
            raise self._fail(header_line, "duplicate column names")
        for required in ("x", "y", "z"):
            if required not in names:
                raise self._fail(header_line, f"missing column {required!r}")
        timed = "t" in names
        if timed == ("speed" in names):
            raise self._fail(
                header_line,
                "need exactly one of a 't' column (timed) or a 'speed' column (waypoints)",
            )
        column = {name: i for i, name in enumerate(names)}
        data = []
        for number, fields in rows[1:]:
            if len(fields) != len(names):
                raise self._fail(number, f"expected {len(names)} values, got {len(fields)}")
            values = {}
            for name, i in column.items():
                try:
                    value = float(fields[i])
                except ValueError:
                    raise self._fail(number, f"{header[i]}: not a number: {fields[i]!r}") from None
                if not math.isfinite(value):
                    raise self._fail(number, f"{header[i]}: not finite: {fields[i]!r}")
                values[name] = value
            data.append((number, values))
        if len(data) < 2:
            raise self._fail(header_line, "need at least two setpoint rows")

        points = np.array([[v["x"], v["y"], v["z"]] for _, v in data])
        if timed:
            times = np.array([v["t"] for _, v in data])
            for (number, _), dt in zip(data[1:], np.diff(times), strict=True):
                if dt <= 0:
                    raise self._fail(number, "time must increase strictly from row to row")
        else:
            knots = [0.0]
            for (number, values), leg in zip(
                data[1:], np.linalg.norm(np.diff(points, axis=0), axis=1), strict=True
            ):
                if values["speed"] <= 0:
                    raise self._fail(number, f"speed must be positive, got {values['speed']}")
                if leg < 1e-9:
                    raise self._fail(number, "waypoint repeats the previous one")
                # a Hermite leg that starts/ends at rest peaks at 1.5x its mean speed;
                # the time is set from the mean so the leg takes leg/speed seconds
                knots.append(knots[-1] + leg / values["speed"])
            times = np.array(knots)
        self._times = times
        self._points = points
        yaws = np.array([v.get("yaw", default_yaw_rad) for _, v in data])
        self._yaws = np.unwrap(yaws)
        self._pump = [bool(v.get("pump", 0.0) >= 0.5) for _, v in data]
        tangents = np.zeros_like(points)
        for i in range(1, len(points) - 1):
            tangents[i] = (points[i + 1] - points[i - 1]) / (times[i + 1] - times[i - 1])
        self._tangents = tangents
        self._t0 = float(times[0])

    @property
    def duration_s(self) -> float:
        return float(self._times[-1] - self._times[0])

    @property
    def times_s(self) -> np.ndarray:
        """Knot times relative to the start of the reference."""
        relative: np.ndarray = self._times - self._t0
        return relative

    def sample(self, t_s: float) -> ReferenceSample:
        t = min(max(float(t_s) + self._t0, self._times[0]), self._times[-1])
        i = min(bisect.bisect_right(self._times, t) - 1, len(self._times) - 2)
        t0, t1 = self._times[i], self._times[i + 1]
        h = t1 - t0
        s = (t - t0) / h
        p0, p1 = self._points[i], self._points[i + 1]
        m0, m1 = self._tangents[i] * h, self._tangents[i + 1] * h
        # cubic Hermite basis and its derivatives with respect to s
        h00, h10, h01, h11 = (
            2 * s**3 - 3 * s**2 + 1,
            s**3 - 2 * s**2 + s,
            -2 * s**3 + 3 * s**2,
            s**3 - s**2,
        )
        d00, d10, d01, d11 = (
            6 * s**2 - 6 * s,
            3 * s**2 - 4 * s + 1,
            -6 * s**2 + 6 * s,
            3 * s**2 - 2 * s,
        )
        a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        position = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
        velocity = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h
        acceleration = (a00 * p0 + a10 * m0 + a01 * p1 + a11 * m1) / h**2
        yaw_rate = (self._yaws[i + 1] - self._yaws[i]) / h
        yaw = self._yaws[i] + yaw_rate * s * h
        if float(t_s) + self._t0 >= self._times[-1]:
            velocity, acceleration, yaw_rate = np.zeros(3), np.zeros(3), 0.0
        return ReferenceSample(
            position, velocity, acceleration, wrap_pi(yaw), yaw_rate, self._pump[i]
        )
