"""Scripted events on a firmware-flown plant, keyed to the first pump start (pure).

In process the campaign knows its mission clock; over real firmware the plant
does not (offboard takes off, climbs and transits first). The spray pass
switches the pump on at the start of the first field line; from there the
mission's timeline is the reference's, so the plant plays the campaign's events
where the in-process mission has them (``vehicle_mock.study.campaign.mission``),
at the reference's offsets from the first line's start, whether or not the pump
runs then (a 10 % tank runs dry on the second line); the campaign
(``vehicle_mock.study.campaign.firmware``) passes the times, the fraction and the
force (``vehicle_mock.firmware.cli --dump-at / --gust-at``):

* the liquid dump: ``DUMP_FRACTION`` of the liquid leaves at once
  ``DUMP_INTO_LINE_S`` after the second line's start;
* the gust step: a world force ``GUST_STEP_N`` to the left of the first line's
  heading from ``GUST_INTO_LINE_S`` after the third line's start, held
  ``GUST_HOLD_S``.

The campaign's ``line_events`` finds the same times in a flight record from the
reference's pump flag (``pump_ref``), so the metrics' event times and the
plant's agree to within the link's delay.
"""

from __future__ import annotations

PUMP_ON_FRACTION = 0.05  # a pump output above this is on
MIN_OFF_S = 1.0


class FieldEventScript:
    """Plays the dump and the gust step on the plant from the first line's pump start.

    ``update(t_s, pump_fraction)`` each plant step returns the liquid fraction to dump
    now (0 almost always) and the extra world force for this step.
    """

    def __init__(
        self,
        dump_after_s: float,
        dump_fraction: float,
        gust_after_s: float,
        gust_hold_s: float,
        force_world_n: tuple[float, float, float],
        min_off_s: float = MIN_OFF_S,
    ) -> None:
        if not 0.0 <= dump_fraction <= 1.0:
            raise ValueError(f"dump_fraction must be within 0..1, got {dump_fraction!r}")
        if dump_after_s < 0.0 or gust_after_s < 0.0 or gust_hold_s < 0.0:
            raise ValueError("event times must be >= 0")
        self.dump_after_s = dump_after_s
        self.dump_fraction = dump_fraction
        self.gust_after_s = gust_after_s
        self.gust_hold_s = gust_hold_s
        self.force_world_n = force_world_n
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
                    self.dump_at_s = t_s + self.dump_after_s
                    self.gust_at_s = t_s + self.gust_after_s
        elif self._on and not on:
            self._last_off = t_s
        self._on = on
        dump = 0.0
        if self.dump_at_s is not None and not self.dumped and t_s >= self.dump_at_s:
            self.dumped = True
            dump = self.dump_fraction
        force = None
        if self.gust_at_s is not None and self.gust_at_s <= t_s < self.gust_at_s + self.gust_hold_s:
            force = self.force_world_n
        return dump, force
