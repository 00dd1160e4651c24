"""Compile the plant's machine code into numba's cache ahead of any simulation.

    python -m vehicle_mock.plant.kernels

``scripts/bootstrap.sh`` runs this at install; ``vehicle-mock`` warms up again
before it opens a link, so a cold cache costs seconds of start-up, never a flight.
"""

from __future__ import annotations

import time
from pathlib import Path

from vehicle_mock.plant.plant import QuadrotorPlant
from vehicle_mock.plant.vehicle_config import load_vehicle

SPRAYER = Path(__file__).resolve().parents[2] / "configs" / "vehicles" / "sprayer-30kg.toml"


def compile_kernels() -> float:
    """Step the sprayer once in calm air and once in gusts (two code paths); seconds."""
    started = time.perf_counter()
    calm = load_vehicle(SPRAYER)
    gusty = calm.model_copy(
        update={"wind": calm.wind.model_copy(update={"gust_std_enu_mps": (1.0, 1.0, 0.2)})}
    )
    for params in (calm, gusty):
        QuadrotorPlant(params).warm_up()
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"vehicle-mock: plant kernels compiled in {compile_kernels():.1f} s")
