"""Hold a lockstep simulation to at most N times real time (no I/O beyond sleeping)."""

from __future__ import annotations

import math
import time


class RunPace:
    """How a bridged run keeps pace with the wall clock: when its first frame went out
    and the (sim s, wall s) of each phase mark ("ready", "armed"). Both bridges are
    one; their ``sim_time_s`` is the plant's clock."""

    def __init__(self) -> None:
        self.wall_started: float | None = None
        self.marks: dict[str, tuple[float, float]] = {}
        # set once the firmware is ready to fly: from then until the first arming the
        # plant runs at real time, so a companion's start-up (imports, parameter reads)
        # does not cost it seconds of vehicle time
        self.awaiting_companion = False

    @property
    def sim_time_s(self) -> float:
        """The plant's clock (each bridge's own)."""
        raise NotImplementedError

    def mark(self, phase: str) -> None:
        self.marks[phase] = (self.sim_time_s, time.monotonic())

    def mark_ready(self) -> None:
        self.awaiting_companion = True
        self.marks.setdefault("ready", (self.sim_time_s, time.monotonic()))

    def real_time_factor(self, since: str | None = None) -> float:
        """Sim seconds per wall second over the whole run, or from a phase mark on."""
        if self.wall_started is None:
            return math.nan
        sim0, wall0 = (0.0, self.wall_started) if since is None else self.marks.get(since, (0, 0))
        if since is not None and since not in self.marks:
            return math.nan
        wall = time.monotonic() - wall0
        return (self.sim_time_s - sim0) / wall if wall > 0 else math.nan


class Pacer:
    """``pace(sim_t)`` sleeps until the wall clock has caught up with ``sim_t / speedup``.

    ``speedup=None`` never sleeps: the simulation runs as fast as its partners answer.
    """

    def __init__(self, speedup: float | None) -> None:
        if speedup is not None and not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = speedup
        self._wall0: float | None = None
        self._sim0 = 0.0

    def set_speedup(self, speedup: float | None) -> None:
        if speedup != self.speedup:
            self.speedup = speedup
            self._wall0 = None

    def pace(self, sim_t_s: float) -> None:
        if self.speedup is None:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0, self._sim0 = now, sim_t_s
            return
        ahead = (sim_t_s - self._sim0) / self.speedup - (now - self._wall0)
        if ahead > 0.002:
            time.sleep(ahead)
        elif ahead < -0.5:
            # fell far behind (a stall): do not sprint to catch up
            self._wall0, self._sim0 = now, sim_t_s


def phase_speedup(
    ready: bool, armed_once: bool, speedup: float | None, boot_speedup: float | None = None
) -> float | None:
    """The pace for where the run is.

    Booting (no companion can fly yet): ``boot_speedup`` (default: as fast as the
    firmware goes). Ready but never armed: real time, so that a companion's start-up
    (imports, parameter reads) costs it no vehicle seconds. Armed once: ``speedup``.
    """
    if armed_once:
        return speedup
    if ready:
        return 1.0
    return boot_speedup
