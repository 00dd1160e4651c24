"""The campaign's report: per controller the median and the worst case of every
metric, paired CIs of AIPI-SMC against each baseline, the goal check, a heat map
and a printed table. Pure except :func:`write_figure`."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vehicle_mock.study.campaign.grid import Cell
from vehicle_mock.study.campaign.run import EVENT_TYPES, METRIC_COLUMNS
from vehicle_mock.study.campaign.stats import paired_mean_diff_ci, worst_case_cis, worst_cell

SUBJECT = "aipi_smc"
GOAL_WIND_MPS = 6.0
GOAL_XTE_P95_M = 0.15
GOAL_HEIGHT_P95_M = 0.10
GOAL_REDUCTION = {"pid": 0.40, "px4_cascade": 0.60}
NUMERIC_METRICS = tuple(m for m in METRIC_COLUMNS if m != "diverged")
# controller -> metric -> (cells, seeds) values
Data = dict[str, dict[str, np.ndarray]]


def _clean(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), 6)


def matrix(
    rows: Sequence[Mapping[str, Any]],
    controller: str,
    metric: str,
    cells: Sequence[str],
    seeds: Sequence[int],
) -> np.ndarray:
    """(cells, seeds) array of one controller's metric; NaN where no run is."""
    out = np.full((len(cells), len(seeds)), np.nan)
    where = {c: i for i, c in enumerate(cells)}
    column = {s: j for j, s in enumerate(seeds)}
    for row in rows:
        if row["controller"] == controller and row["cell"] in where and row["seed"] in column:
            out[where[row["cell"]], column[row["seed"]]] = float(row[metric])
    return out


def _subset(
    cells: Sequence[str], wind: float | None = None, fill: float | None = None
) -> list[int]:
    chosen = []
    for i, key in enumerate(cells):
        cell = Cell.from_key(key)
        if (wind is None or cell.wind_mps == wind) and (fill is None or cell.fill == fill):
            chosen.append(i)
    return chosen


def summarise(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    *,
    resamples: int = 2000,
) -> dict[str, Any]:
    """The report's JSON (see docs/campaign.md)."""
    cells = sorted({str(r["cell"]) for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    present = [c for c in controllers if any(r["controller"] == c for r in rows)]
    data = {c: {m: matrix(rows, c, m, cells, seeds) for m in NUMERIC_METRICS} for c in present}
    report: dict[str, Any] = {
        "controllers": {},
        "runs": len(rows),
        "seeds": len(seeds),
        "cells": len(cells),
        "worst_case": "the worst cell, each cell the mean over its seeds",
    }
    for name in present:
        entry: dict[str, Any] = {}
        for metric, values in data[name].items():
            finite = values[np.isfinite(values)]
            entry[f"{metric}_median"] = _clean(
                float(np.median(finite)) if finite.size else math.nan
            )
            entry[f"{metric}_worst"] = _clean(worst_cell(values))
            entry[f"{metric}_max"] = _clean(float(np.max(finite)) if finite.size else math.nan)
        entry["recovery_s_worst"] = _clean(
            max(entry[f"recovery_{e}_s_worst"] or 0.0 for e in EVENT_TYPES)
        )
        entry["recovery_peak_m_worst"] = _clean(
            max(entry[f"recovery_{e}_peak_m_worst"] or 0.0 for e in EVENT_TYPES)
        )
        mine = [r for r in rows if r["controller"] == name]
        entry["runs"] = len(mine)
        entry["diverged_runs"] = sum(bool(r["diverged"]) for r in mine)
        cpu = [float(r["cpu_time_s"]) for r in mine if "cpu_time_s" in r]
        entry["cpu_time_s_median"] = _clean(float(np.median(cpu))) if cpu else None
        report["controllers"][name] = entry
    cpu = [float(r["cpu_time_s"]) for r in rows if "cpu_time_s" in r]
    report["cpu_time_s_total"] = round(sum(cpu), 1)
    report["paired"] = _paired(data, cells, present, resamples)
    report["goal"] = _goal(data, cells, present, report["paired"])
    return report


def _paired(data: Data, cells: list[str], present: list[str], resamples: int) -> dict[str, Any]:
    if SUBJECT not in present:
        return {}
    windy = _subset(cells, wind=GOAL_WIND_MPS)
    out: dict[str, Any] = {}
    for base in present:
        if base == SUBJECT:
            continue
        entry: dict[str, Any] = {}
        for metric in (
            "xte_p95_m",
            "xte_rms_m",
            "height_err_p95_m",
            "recovery_gust_peak_m",
            "recovery_mass_peak_m",
        ):
            a, b = data[SUBJECT][metric], data[base][metric]
            entry[f"{metric}_mean_diff"] = paired_mean_diff_ci(a, b, resamples=resamples).as_dict()
            worst = worst_case_cis(a, b, resamples=resamples)
            entry[f"{metric}_worst"] = {k: v.as_dict() for k, v in worst.items()}
            if windy:
                worst6 = worst_case_cis(a[windy], b[windy], resamples=resamples)
                entry[f"{metric}_worst_wind{GOAL_WIND_MPS:g}"] = {
                    k: v.as_dict() for k, v in worst6.items()
                }
        out[base] = entry
    return out


def _goal(
    data: Data, cells: list[str], present: list[str], paired: dict[str, Any]
) -> dict[str, Any]:
    if SUBJECT not in present:
        return {"met": None, "note": f"{SUBJECT} not in the table"}
    xte = data[SUBJECT]["xte_p95_m"]
    by_fill: dict[str, Any] = {}
    for fill in sorted({Cell.from_key(c).fill for c in cells}, reverse=True):
        chosen = _subset(cells, wind=GOAL_WIND_MPS, fill=fill)
        if chosen:
            worst = worst_cell(xte[chosen])
            by_fill[f"{fill:g}"] = {
                "xte_p95_m_worst": _clean(worst),
                "met": bool(worst <= GOAL_XTE_P95_M),
            }
    goal: dict[str, Any] = {
        f"xte_p95_m_worst_at_{GOAL_WIND_MPS:g}mps_by_fill": by_fill,
        "xte_p95_limit_m": GOAL_XTE_P95_M,
    }
    checks = [v["met"] for v in by_fill.values()]
    height = worst_cell(data[SUBJECT]["height_err_p95_m"])
    goal["height_err_p95_m_worst"] = _clean(height)
    goal["height_met"] = bool(height <= GOAL_HEIGHT_P95_M)  # NaN (no line): not met
    checks.append(goal["height_met"])
    key = f"xte_p95_m_worst_wind{GOAL_WIND_MPS:g}"
    for base, wanted in GOAL_REDUCTION.items():
        if base not in paired or key not in paired[base]:
            goal[f"vs_{base}"] = {"met": None, "note": f"{base} not in the table"}
            continue
        cis = paired[base][key]
        reduction = cis["reduction"]["estimate"]
        if reduction is None or cis["a"]["high"] is None or cis["b"]["low"] is None:
            goal[f"vs_{base}"] = {"met": None, "note": "no sprayed line in the runs"}
            checks.append(False)
            continue
        separate = cis["a"]["high"] < cis["b"]["low"]
        met = bool(reduction >= wanted and separate)
        goal[f"vs_{base}"] = {
            "reduction": _clean(reduction),
            "wanted": wanted,
            "cis_separate": bool(separate),
            "met": met,
            "short_by": _clean(max(0.0, wanted - reduction)),
        }
        checks.append(met)
    goal["met"] = bool(checks) and all(checks)
    return goal


def heat_maps(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], metric: str = "xte_p95_m"
) -> tuple[list[float], list[float], dict[str, np.ndarray]]:
    """Per controller a (fill, wind) array: the worst cell in each group (seed means)."""
    cells = sorted({str(r["cell"]) for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    fills = sorted({Cell.from_key(c).fill for c in cells}, reverse=True)
    winds = sorted({Cell.from_key(c).wind_mps for c in cells})
    maps = {}
    for name in controllers:
        values = matrix(rows, name, metric, cells, seeds)
        if np.all(np.isnan(values)):
            continue
        grid = np.full((len(fills), len(winds)), np.nan)
        for i, fill in enumerate(fills):
            for j, wind in enumerate(winds):
                chosen = _subset(cells, wind=wind, fill=fill)
                if chosen:
                    grid[i, j] = worst_cell(values[chosen])
        maps[name] = grid
    return fills, winds, maps


def write_figure(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], path: Path) -> Path:
    """Worst-case XTE p95 heat map (fill x wind), one panel per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fills, winds, maps = heat_maps(rows, controllers)
    if not maps:
        raise ValueError("no runs to plot")
    top = max(float(np.nanmax(m)) for m in maps.values())
    fig, axes = plt.subplots(1, len(maps), figsize=(3.2 * len(maps) + 1.2, 3.6), squeeze=False)
    image: Any = None
    for ax, (name, grid) in zip(axes[0], maps.items(), strict=True):
        image = ax.imshow(grid, cmap="viridis_r", vmin=0.0, vmax=top, aspect="auto")
        ax.set_title(name)
        ax.set_xticks(range(len(winds)), [f"{w:g}" for w in winds])
        first = ax is axes[0][0]
        ax.set_yticks(range(len(fills)), [f"{f:.0%}" for f in fills] if first else [])
        ax.set_xlabel("steady wind (m/s, gusty)")
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                if np.isfinite(grid[i, j]):
                    colour = "black" if grid[i, j] < 0.5 * top else "white"  # light: small
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", color=colour)
    axes[0][0].set_ylabel("tank fill")
    fig.colorbar(image, ax=axes[0].tolist(), label="worst-case XTE p95 (m)")
    fig.suptitle("Worst-case cross-track error p95 over the campaign grid")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def format_table(report: Mapping[str, Any]) -> str:
    """The printed summary: one line per controller, then the goal."""
    head = (
        f"{'controller':<12} {'runs':>5} {'XTE p95 med':>11} {'worst':>7} "
        f"{'height p95 worst':>16} {'recovery s worst':>16} {'tilt-rate med':>13} "
        f"{'diverged':>8}"
    )
    lines = [head, "-" * len(head)]

    def fmt(value: Any, width: int) -> str:
        return f"{value:>{width}.3f}" if isinstance(value, int | float) else f"{'-':>{width}}"

    for name, entry in report["controllers"].items():
        lines.append(
            f"{name:<12} {entry['runs']:>5} {fmt(entry['xte_p95_m_median'], 11)} "
            f"{fmt(entry['xte_p95_m_worst'], 7)} {fmt(entry['height_err_p95_m_worst'], 16)} "
            f"{fmt(entry['recovery_s_worst'], 16)} "
            f"{fmt(entry['tilt_rate_rms_radps_median'], 13)} {entry['diverged_runs']:>8}"
        )
    goal = report.get("goal", {})
    if goal:
        lines.append("")
        for fill, entry in goal.get(f"xte_p95_m_worst_at_{GOAL_WIND_MPS:g}mps_by_fill", {}).items():
            lines.append(
                f"goal: {SUBJECT} XTE p95 worst at {GOAL_WIND_MPS:g} m/s, fill {fill}: "
                f"{entry['xte_p95_m_worst']} m (<= {GOAL_XTE_P95_M}) "
                f"{'met' if entry['met'] else 'MISSED'}"
            )
        for base in GOAL_REDUCTION:
            entry = goal.get(f"vs_{base}", {})
            if entry.get("met") is None:
                lines.append(f"goal: vs {base}: {entry.get('note', 'n/a')}")
            else:
                lines.append(
                    f"goal: vs {base}: worst-case reduction {entry['reduction']:.0%} "
                    f"(>= {entry['wanted']:.0%}), CIs separate "
                    f"{entry['cis_separate']}: {'met' if entry['met'] else 'MISSED'}"
                )
        lines.append(
            f"goal: height p95 worst {goal.get('height_err_p95_m_worst')} m "
            f"(<= {GOAL_HEIGHT_P95_M}): {'met' if goal.get('height_met') else 'MISSED'}"
        )
        lines.append(f"goal met: {goal.get('met')}")
    return "\n".join(lines)
