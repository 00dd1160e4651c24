"""Compile the control laws' machine code into numba's cache ahead of any flight.

    python -m offboard.control.kernels

``scripts/bootstrap.sh`` runs this at install, so that the first flight on a fresh
machine (or a companion computer's first boot after an install) loads machine code
instead of compiling it for seconds. ``offboard`` compiles again before it connects
whenever the cache is cold, so a missing cache costs time, never a flight.

numba keeps the cache beside the sources (``__pycache__``); where that folder is not
writable (a read-only install) it falls back to the user's cache folder, and
``NUMBA_CACHE_DIR`` moves it anywhere.
"""

from __future__ import annotations

import time

import numpy as np

from offboard.control.aipi_smc import AipiSmc
from offboard.control.common import Channels, ControlInput
from offboard.control.mapping import TiltThrustLimits


def compile_kernels() -> float:
    """Run each compiled control law once per channel layout; seconds taken."""
    started = time.perf_counter()
    limits = TiltThrustLimits(thrust_min_n=1.0, thrust_max_n=100.0, tilt_max_rad=0.5)
    for channels in Channels:
        controller = AipiSmc(channels=channels, limits=limits)
        n = 2 * channels.value
        hover = ControlInput(
            dt_s=0.01,
            xi=np.zeros(n),
            xi_ref=np.zeros(n),
            accel_ref=np.zeros(channels.value),
            mass_kg=2.0,
            mass_rate_kgps=0.0,
            inertia_diag_kgm2=np.ones(3) if channels is Channels.ALL else None,
        )
        controller.step(hover)
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"offboard: control kernels compiled in {compile_kernels():.1f} s")
