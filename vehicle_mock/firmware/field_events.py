"""The campaign's scripted events on a firmware-flown plant, keyed to the pump (pure).

In process the campaign knows its mission clock; over real firmware the plant
does not (offboard takes off, climbs and transits first). The spray pass
switches the pump on at the start of the first field line; from there the
mission's timeline is the reference's, so the plant plays the campaign's events
where the in-process mission has them (``vehicle_mock.study.campaign.mission``),
at the reference's offsets of the later lines from the first
(:func:`line_offsets_s`), whether or not the pump runs then (a 10 % tank runs
dry on the second line):

* the liquid dump: ``DUMP_FRACTION`` of the liquid leaves at once
  ``DUMP_INTO_LINE_S`` after the second line's start;
* the gust step: a world force ``GUST_STEP_N`` to the left of the first line's
  heading from ``GUST_INTO_LINE_S`` after the third line's start, held
  ``GUST_HOLD_S``.

:func:`line_events` finds the same times in a flight record from the
reference's pump flag (``pump_ref``), so the metrics' event times and the
plant's agree to within the link's delay.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vehicle_mock.study.campaign.mission import (
    DUMP_FRACTION,
    DUMP_INTO_LINE_S,
    GUST_HOLD_S,
    GUST_INTO_LINE_S,
    GUST_STEP_N,
    HEADING_RAD,
)

PUMP_ON_FRACTION = 0.05  # a pump output above this is on
MIN_OFF_S = 1.0


@functools.cache
def line_offsets_s() -> tuple[float, float]:
    """The second and third lines' starts after the first's, on the campaign field."""
    from offboard.missions import SprayPass
    from vehicle_mock.study.campaign.mission import field_config
    from vehicle_mock.study.scenario_catalogue import pump_switch_times

    ons = pump_switch_times(SprayPass(field_config()))[0::2]
    return (ons[1] - ons[0], ons[2] - ons[0])


def gust_force_world_n(heading_rad: float = HEADING_RAD) -> tuple[float, float, float]:
    """The gust step's force: across the lines, to the left of the first one's heading."""
    return (-GUST_STEP_N * math.sin(heading_rad), GUST_STEP_N * math.cos(heading_rad), 0.0)


@dataclass(frozen=True)
class LineEvents:
    """Event times (s, on the clock of the samples they were found in)."""

    pump_s: tuple[float, ...]
    mass_s: float | None
    gust_s: float | None

    def by_type(self) -> dict[str, tuple[float, ...]]:
        return {
            "pump": self.pump_s,
            "mass": () if self.mass_s is None else (self.mass_s,),
            "gust": () if self.gust_s is None else (self.gust_s,),
        }

    @property
    def all_s(self) -> tuple[float, ...]:
        return tuple(sorted(t for times in self.by_type().values() for t in times))


def line_events(
    t_s: Sequence[float], pump_on: Sequence[bool], min_off_s: float = MIN_OFF_S
) -> LineEvents:
    """Pump switch times and the dump / gust times the plant plays, from samples."""
    t = np.asarray(t_s, dtype=float)
    on = np.asarray(pump_on, dtype=bool)
    switches: list[float] = []
    line_starts: list[float] = []
    last_off: float | None = None
    state = False
    for time_s, now in zip(t, on, strict=True):
        if now and not state:
            if last_off is None or time_s - last_off >= min_off_s:
                line_starts.append(float(time_s))
            switches.append(float(time_s))
        elif state and not now:
            switches.append(float(time_s))
            last_off = float(time_s)
        state = bool(now)
    mass = line_starts[1] + DUMP_INTO_LINE_S if len(line_starts) >= 2 else None
    gust = line_starts[2] + GUST_INTO_LINE_S if len(line_starts) >= 3 else None
    return LineEvents(tuple(switches), mass, gust)


class FieldEventScript:
    """Plays the dump and the gust step on the plant from the first line's pump start.

    ``update(t_s, pump_fraction)`` each plant step returns the liquid fraction to dump
    now (0 almost always) and the extra world force for this step.
    """

    def __init__(
        self,
        dump_fraction: float = DUMP_FRACTION,
        force_world_n: tuple[float, float, float] | None = None,
        min_off_s: float = MIN_OFF_S,
    ) -> None:
        self.dump_fraction = dump_fraction
        self.force_world_n = force_world_n or gust_force_world_n()
        self.min_off_s = min_off_s
        self.lines = 0
        self._on = False
        self._last_off: float | None = None
        self.dump_at_s: float | None = None
        self.gust_at_s: float | None = None
        self.dumped = False

    def update(
        self, t_s: float, pump_fraction: float
    ) -> tuple[float, tuple[float, float, float] | None]:
        on = pump_fraction > PUMP_ON_FRACTION
        if on and not self._on:
            if self._last_off is None or t_s - self._last_off >= self.min_off_s:
                self.lines += 1
                if self.lines == 1:
                    second, third = line_offsets_s()
                    self.dump_at_s = t_s + second + DUMP_INTO_LINE_S
                    self.gust_at_s = t_s + third + GUST_INTO_LINE_S
        elif self._on and not on:
            self._last_off = t_s
        self._on = on
        dump = 0.0
        if self.dump_at_s is not None and not self.dumped and t_s >= self.dump_at_s:
            self.dumped = True
            dump = self.dump_fraction
        force = None
        if self.gust_at_s is not None and self.gust_at_s <= t_s < self.gust_at_s + GUST_HOLD_S:
            force = self.force_world_n
        return dump, force
