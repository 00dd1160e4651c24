"""Hold a lockstep simulation to at most N times real time (no I/O beyond sleeping)."""

from __future__ import annotations

import time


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
