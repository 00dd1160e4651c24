"""The campaign's grid: perturbation cells, their stable keys, the full and quick grids.

A :class:`Cell` is one combination of perturbations; a run is ``(controller, cell,
seed)``. Pure: no plant, no I/O.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, fields

FILLS = (1.0, 0.5, 0.1, 0.03)  # initial liquid, fraction of the tank's capacity
MASS_BIASES = (-0.2, 0.0, 0.2)  # controller's total-mass estimate scaled by 1 + bias
INERTIA_SCALES = (0.7, 1.0, 1.3)  # plant airframe inertia (controllers do not know)
ATTITUDE_GAINS = (0.5, 1.0, 1.5)  # autopilot's attitude P gains scaled
LATENCIES_S = (0.01, 0.03, 0.05)  # one-way link latency (telemetry and command leg each)
WINDS_MPS = (0.0, 3.0, 6.0)  # steady wind speed (gusts scale with it)
FULL_SEEDS = 10
QUICK_SEEDS = 3


@dataclass(frozen=True, order=True)
class Cell:
    """One point of the perturbation grid (nominal values by default)."""

    fill: float = 1.0
    mass_bias: float = 0.0
    inertia_scale: float = 1.0
    attitude_gain: float = 1.0
    latency_s: float = 0.01
    wind_mps: float = 0.0

    @property
    def key(self) -> str:
        """Stable, human-readable key (e.g. ``fill=0.5|mass_bias=-0.2|...``)."""
        return "|".join(f"{f.name}={getattr(self, f.name):g}" for f in fields(self))

    @classmethod
    def from_key(cls, key: str) -> Cell:
        values = dict(part.split("=", 1) for part in key.split("|"))
        names = {f.name for f in fields(cls)}
        if set(values) != names:
            raise ValueError(f"cell key {key!r} does not name exactly {sorted(names)}")
        return cls(**{name: float(value) for name, value in values.items()})

    @property
    def perturbation(self) -> str:
        """The key without fill and wind (the heat map's other axis)."""
        nominal = Cell()
        parts = [
            f"{name}={getattr(self, name):g}"
            for name in ("mass_bias", "inertia_scale", "attitude_gain", "latency_s")
            if getattr(self, name) != getattr(nominal, name)
        ]
        return ",".join(parts) or "nominal"

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def expand(
    fills: Iterable[float] = FILLS,
    mass_biases: Iterable[float] = MASS_BIASES,
    inertia_scales: Iterable[float] = INERTIA_SCALES,
    attitude_gains: Iterable[float] = ATTITUDE_GAINS,
    latencies_s: Iterable[float] = LATENCIES_S,
    winds_mps: Iterable[float] = WINDS_MPS,
) -> list[Cell]:
    """The Cartesian product of the axes, in a fixed order."""
    axes = [
        tuple(a)
        for a in (fills, mass_biases, inertia_scales, attitude_gains, latencies_s, winds_mps)
    ]
    return [Cell(*values) for values in itertools.product(*axes)]


def full_grid() -> list[Cell]:
    """Every combination: 4 x 3 x 3 x 3 x 3 x 3 = 972 cells (for a cluster)."""
    return expand()


# the quick grid's perturbation corners: (mass_bias, inertia_scale, attitude_gain, latency)
QUICK_CORNERS = (
    # sluggish: mass under-estimated, heavy inertia, soft autopilot, slow link
    (-0.2, 1.3, 0.5, 0.05),
    # twitchy: mass over-estimated, light inertia, stiff autopilot, fast link
    (0.2, 0.7, 1.5, 0.01),
)


def quick_grid() -> list[Cell]:
    """8 cells: every fill in still air (nominal) and in 6 m/s gusty wind, the windy
    cells at a perturbation corner (sluggish at fills 100 % and 10 %, twitchy at 50 %
    and 3 %). Sized for 10 minutes on 2 cores with 4 controllers and 3 seeds (one
    ~38 s mission took 8-13 s of one core then, 1-4 s now)."""
    cells = []
    for index, fill in enumerate(FILLS):
        cells.append(Cell(fill=fill, wind_mps=0.0))
        bias, inertia, gain, latency = QUICK_CORNERS[index % 2]
        cells.append(Cell(fill, bias, inertia, gain, latency, 6.0))
    return cells


@dataclass(frozen=True)
class RunSpec:
    """One run: a controller on a cell with a seed."""

    controller: str
    cell: Cell
    seed: int


def runs(controllers: Iterable[str], cells: Iterable[Cell], seeds: int) -> Iterator[RunSpec]:
    """Every (controller, cell, seed), cells outermost so a partial table is balanced."""
    names = tuple(controllers)
    for cell in cells:
        for seed in range(seeds):
            for name in names:
                yield RunSpec(name, cell, seed)
