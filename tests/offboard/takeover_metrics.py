"""What a take-over in the air is judged by, from a flight record."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# a bumpless take-over: the altitude barely moves and the thrust does not step
MAX_EXCURSION_M = 0.3
MAX_THRUST_STEP = 0.05
WINDOW_S = 5.0


@dataclass(frozen=True)
class TakeoverMetrics:
    engage_z_m: float
    excursion_m: float  # max |z - z at engage| over the first WINDOW_S of our control
    lowest_m: float  # lowest z - z at engage over the window (negative: sank)
    thrust_step: float  # largest tick-to-tick change of our thrust, pre-stream to window end
    prestream_thrust: float  # what we sent while the autopilot still flew
    first_thrust: float  # our first thrust in control


def takeover_metrics(record_dir: Path, window_s: float = WINDOW_S) -> TakeoverMetrics:
    with (record_dir / "flight.csv").open() as handle:
        rows = list(csv.DictReader(handle))

    def value(row: dict[str, str], name: str) -> float:
        text = row.get(name, "")
        return float(text) if text not in ("", None) else math.nan

    prestream = [r for r in rows if r["phase"] == "prestream"]
    flying = [r for r in rows if r["phase"] not in ("prestream", "landed")]
    window = [r for r in flying if value(r, "t_s") <= window_s]
    assert prestream and window, "no pre-stream or no flight in the record"
    z0 = value(window[0], "z_m")
    z = np.array([value(r, "z_m") for r in window])
    thrust = np.array([value(r, "thrust_norm") for r in prestream[-20:] + window])
    thrust = thrust[np.isfinite(thrust)]
    return TakeoverMetrics(
        engage_z_m=z0,
        excursion_m=float(np.max(np.abs(z - z0))),
        lowest_m=float(np.min(z - z0)),
        thrust_step=float(np.max(np.abs(np.diff(thrust)))),
        prestream_thrust=value(prestream[-1], "thrust_norm"),
        first_thrust=value(window[0], "thrust_norm"),
    )
