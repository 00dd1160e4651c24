"""The as-applied map: the dose (litres per hectare) the flown track laid on each cell
of the field, and how it compares with the plan (pure numpy + shapely).

Deposition: each stretch of track flown with the pump on, from ``a`` to ``b`` (length
``L``), carrying the volume ``dV`` the pump delivered over it, lays ``dV / L * q(d)``
litres per square metre on every point beside it (``0 <= s < L`` along, ``d`` across
the direction of travel), where ``q`` is the boom's lateral pattern, normalised to
``integral q dd = 1``; a cell gets that times the share of its along-track width the
stretch covers (so stretches shorter than a cell leave no stripes). The patterns
are those whose sum over neighbouring lines one ``swath_m`` apart is flat (the
swath is the effective one):

* ``flat``: ``1 / S`` over ``|d| < S / 2``;
* ``trapezoid``: flat over ``|d| < S / 4``, falling linearly to 0 at ``|d| = 3 S / 4``;
* ``triangle``: ``(S - |d|) / S^2`` over ``|d| < S``.

So a straight line flown at ``v`` with flow ``Q`` lays ``Q / (v S)`` across the swath:
the target rate.

Against the plan, over cells whose centre is in the sprayable area:

* **covered**: the cells that got at least half the target rate (``covered_m2``),
  against the sprayable area the planned swaths cover (``planned_m2``);
* **gaps**: sprayable cells below half the target; **overlaps**: cells anywhere
  above 1.5 times it; cells inside the exclusion zones that got more than a tenth;
* **uniformity**: the coefficient of variation (standard deviation / mean) of the
  dose over the sprayable cells (the industry counts a swath effective at CV <= 25 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

NozzlePattern = Literal["flat", "trapezoid", "triangle"]
# stretches of track merged until at least this long (in cells) before depositing
MERGE_CELLS = 0.5
COVERED_FRACTION = 0.5
OVERLAP_FRACTION = 1.5
EXCLUSION_FRACTION = 0.1
M2_PER_HA = 10_000.0


def pattern_half_width_m(pattern: NozzlePattern, swath_m: float) -> float:
    return {"flat": 0.5, "trapezoid": 0.75, "triangle": 1.0}[pattern] * swath_m


def pattern_weight(pattern: NozzlePattern, swath_m: float, d_m: np.ndarray) -> np.ndarray:
    """``q(d)`` (1/m) at lateral offsets ``d_m``; integrates to 1 across."""
    s = float(swath_m)
    d = np.abs(np.asarray(d_m, dtype=float))
    if pattern == "flat":
        flat: np.ndarray = np.where(d < s / 2, 1.0 / s, 0.0)
        return flat
    if pattern == "triangle":
        triangle: np.ndarray = np.clip(s - d, 0.0, None) / s**2
        return triangle
    # trapezoid: top 1/S over S/2, flanks S/2 wide each: area S/2 * 1/S + 2 * (S/2 * 1/S) / 2
    top = 1.0 / s
    weight: np.ndarray = np.where(
        d < s / 4, top, np.clip((0.75 * s - d) / (0.5 * s), 0.0, 1.0) * top
    )
    return weight


@dataclass(frozen=True)
class Grid:
    """Square cells of ``cell_m`` whose lower-left corner is ``(x0, y0)``."""

    x0: float
    y0: float
    cell_m: float
    nx: int
    ny: int

    @staticmethod
    def over(shape: BaseGeometry, cell_m: float, margin_m: float = 0.0) -> Grid:
        x0, y0, x1, y1 = shape.bounds
        x0, y0 = x0 - margin_m, y0 - margin_m
        nx = max(1, math.ceil((x1 + margin_m - x0) / cell_m))
        ny = max(1, math.ceil((y1 + margin_m - y0) / cell_m))
        return Grid(x0, y0, cell_m, nx, ny)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        xs = self.x0 + (np.arange(self.nx) + 0.5) * self.cell_m
        ys = self.y0 + (np.arange(self.ny) + 0.5) * self.cell_m
        gx, gy = np.meshgrid(xs, ys)  # (ny, nx)
        return gx, gy

    def inside(self, shape: BaseGeometry) -> np.ndarray:
        gx, gy = self.centres()
        if shape.is_empty:
            return np.zeros_like(gx, dtype=bool)
        return np.asarray(shapely.contains_xy(shape, gx, gy), dtype=bool)

    def cell_polygon(self, i: int, j: int) -> Polygon:
        x, y = self.x0 + j * self.cell_m, self.y0 + i * self.cell_m
        c = self.cell_m
        return Polygon([(x, y), (x + c, y), (x + c, y + c), (x, y + c)])


def deposit(
    grid: Grid,
    xy_m: np.ndarray,
    volume_l: np.ndarray,
    pattern: NozzlePattern,
    swath_m: float,
) -> np.ndarray:
    """Litres per m^2 on each cell, ``(ny, nx)``: ``volume_l[k]`` delivered while
    flying from ``xy_m[k]`` to ``xy_m[k + 1]`` (``len(volume_l) == len(xy_m) - 1``; 0
    where the pump was off)."""
    xy = np.asarray(xy_m, dtype=float)
    vol = np.asarray(volume_l, dtype=float)
    dose = np.zeros((grid.ny, grid.nx))
    half = pattern_half_width_m(pattern, swath_m)
    merge = MERGE_CELLS * grid.cell_m
    k, n = 0, len(vol)
    while k < n:
        if not vol[k] > 0.0:
            k += 1
            continue
        # merge consecutive pump-on stretches until the piece is long enough
        start, volume, end = xy[k], 0.0, k
        while end < n and vol[end] > 0.0:
            volume += float(vol[end])
            end += 1
            if float(np.linalg.norm(xy[end] - start)) >= merge:
                break
        _lay(dose, grid, start, xy[end], volume, pattern, swath_m, half)
        k = end
    return dose


def _lay(
    dose: np.ndarray,
    grid: Grid,
    a: np.ndarray,
    b: np.ndarray,
    volume_l: float,
    pattern: NozzlePattern,
    swath_m: float,
    half: float,
) -> None:
    vector = b - a
    length = float(np.linalg.norm(vector))
    if length < 1e-6:
        return  # a hover with the pump on is not a field pass
    u = vector / length
    normal = np.array([-u[1], u[0]])
    lo = np.minimum(a, b) - half - grid.cell_m
    hi = np.maximum(a, b) + half + grid.cell_m
    j0 = max(0, int((lo[0] - grid.x0) / grid.cell_m))
    j1 = min(grid.nx, int((hi[0] - grid.x0) / grid.cell_m) + 1)
    i0 = max(0, int((lo[1] - grid.y0) / grid.cell_m))
    i1 = min(grid.ny, int((hi[1] - grid.y0) / grid.cell_m) + 1)
    if j0 >= j1 or i0 >= i1:
        return
    xs = grid.x0 + (np.arange(j0, j1) + 0.5) * grid.cell_m - a[0]
    ys = grid.y0 + (np.arange(i0, i1) + 0.5) * grid.cell_m - a[1]
    gx, gy = np.meshgrid(xs, ys)
    s = gx * u[0] + gy * u[1]
    d = gx * normal[0] + gy * normal[1]
    # the share of each cell's along-track extent the stretch covers (a box filter: the
    # stretches of a track tile it, so every cell gets its whole share once)
    c = grid.cell_m
    along = np.clip(np.minimum(s + c / 2, length) - np.maximum(s - c / 2, 0.0), 0.0, None) / c
    dose[i0:i1, j0:j1] += volume_l / length * along * pattern_weight(pattern, swath_m, d)


@dataclass(frozen=True)
class AsApplied:
    """The as-applied map and its figures (areas in m^2, rates in L/ha)."""

    grid: Grid
    dose_l_per_ha: np.ndarray  # (ny, nx); NaN outside the field's boundary
    sprayable_mask: np.ndarray
    target_l_per_ha: float
    planned_m2: float
    covered_m2: float
    gap_m2: float
    overlap_m2: float
    exclusion_sprayed_m2: float
    applied_l: float  # deposited inside the boundary
    delivered_l: float  # the pump's volume over the whole track
    mean_l_per_ha: float
    cv: float

    def summary(self) -> dict[str, float]:
        return {
            "cell_m": self.grid.cell_m,
            "target_l_per_ha": round(self.target_l_per_ha, 3),
            "mean_l_per_ha": round(self.mean_l_per_ha, 3),
            "cv": round(self.cv, 4),
            "planned_m2": round(self.planned_m2, 2),
            "covered_m2": round(self.covered_m2, 2),
            "covered_vs_planned": round(self.covered_m2 / self.planned_m2, 4)
            if self.planned_m2 > 0
            else math.nan,
            "gap_m2": round(self.gap_m2, 2),
            "overlap_m2": round(self.overlap_m2, 2),
            "exclusion_sprayed_m2": round(self.exclusion_sprayed_m2, 2),
            "applied_l": round(self.applied_l, 3),
            "delivered_l": round(self.delivered_l, 3),
        }


def as_applied(
    boundary: Polygon,
    sprayable: Polygon | MultiPolygon,
    planned_coverage: BaseGeometry,
    exclusions: Polygon | MultiPolygon,
    xy_m: np.ndarray,
    volume_l: np.ndarray,
    *,
    swath_m: float,
    pattern: NozzlePattern,
    target_l_per_ha: float,
    cell_m: float = 0.5,
) -> AsApplied:
    """The map over ``boundary`` from the flown track (see :func:`deposit`)."""
    grid = Grid.over(boundary, cell_m)
    dose = deposit(grid, xy_m, volume_l, pattern, swath_m) * M2_PER_HA
    in_field = grid.inside(boundary)
    in_sprayable = grid.inside(sprayable)
    in_zones = grid.inside(exclusions)
    cell_area = cell_m * cell_m
    sprayed = dose[in_sprayable]
    covered = int(np.count_nonzero(sprayed >= COVERED_FRACTION * target_l_per_ha))
    gaps = int(np.count_nonzero(sprayed < COVERED_FRACTION * target_l_per_ha))
    overlaps = int(np.count_nonzero(dose[in_field] > OVERLAP_FRACTION * target_l_per_ha))
    zone_sprayed = int(np.count_nonzero(dose[in_zones] > EXCLUSION_FRACTION * target_l_per_ha))
    mean = float(np.mean(sprayed)) if sprayed.size else math.nan
    cv = float(np.std(sprayed) / mean) if sprayed.size and mean > 0 else math.nan
    field_dose = np.where(in_field, dose, np.nan)
    return AsApplied(
        grid=grid,
        dose_l_per_ha=field_dose,
        sprayable_mask=in_sprayable,
        target_l_per_ha=float(target_l_per_ha),
        planned_m2=float(planned_coverage.intersection(sprayable).area),
        covered_m2=covered * cell_area,
        gap_m2=gaps * cell_area,
        overlap_m2=overlaps * cell_area,
        exclusion_sprayed_m2=zone_sprayed * cell_area,
        applied_l=float(np.nansum(field_dose)) * cell_area / M2_PER_HA,
        delivered_l=float(np.sum(np.asarray(volume_l, dtype=float))),
        mean_l_per_ha=mean,
        cv=cv,
    )


def target_rate_l_per_ha(flow_lpm: float, speed_mps: float, swath_m: float) -> float:
    """The dose a line flown at ``speed_mps`` with ``flow_lpm`` lays across the swath."""
    return flow_lpm / 60.0 / (speed_mps * swath_m) * M2_PER_HA
