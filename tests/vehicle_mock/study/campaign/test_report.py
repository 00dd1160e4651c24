"""The report: medians and worst cases per controller, the goal check, the figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vehicle_mock.study.campaign.grid import Cell, quick_grid
from vehicle_mock.study.campaign.report import format_table, heat_maps, summarise, write_figure
from vehicle_mock.study.campaign.run import METRIC_COLUMNS

SCALE = {"aipi_smc": 0.3, "pid": 1.0, "px4_cascade": 2.0}


def _rows(seeds: int = 3) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for cell in quick_grid():
        for seed in range(seeds):
            base = 0.1 + 0.05 * cell.wind_mps / 6.0 + 0.02 * rng.random()
            for name, scale in SCALE.items():
                row = {
                    "controller": name,
                    "cell": cell.key,
                    "seed": seed,
                    **{m: 0.01 for m in METRIC_COLUMNS},
                }
                row["xte_p95_m"] = scale * base
                row["height_err_p95_m"] = 0.05 * scale
                row["recovery_gust_s"] = 1.5
                row["diverged"] = False
                rows.append(row)
    return rows


def test_summary_gives_the_required_keys_and_the_worst_cell():
    rows = _rows()
    report = summarise(rows, list(SCALE), resamples=300)
    assert report["runs"] == len(rows) and report["seeds"] == 3 and report["cells"] == 8
    for name in SCALE:
        entry = report["controllers"][name]
        for key in (
            "xte_p95_m_worst",
            "xte_p95_m_median",
            "height_err_p95_m_worst",
            "recovery_s_worst",
        ):
            assert entry[key] is not None
        assert entry["recovery_s_worst"] == pytest.approx(1.5)
    pid = [r["xte_p95_m"] for r in rows if r["controller"] == "pid"]
    assert report["controllers"]["pid"]["xte_p95_m_worst"] <= max(pid)
    assert report["controllers"]["pid"]["xte_p95_m_median"] == pytest.approx(
        np.median(pid), abs=1e-6
    )
    json.dumps(report, allow_nan=False)  # JSON-ready


def test_goal_check_passes_a_clearly_better_controller_and_fails_a_worse_one():
    report = summarise(_rows(), list(SCALE), resamples=300)
    goal = report["goal"]
    assert goal["vs_pid"]["reduction"] == pytest.approx(0.7)
    assert goal["vs_pid"]["met"] and goal["vs_px4_cascade"]["met"]
    assert all(v["met"] for v in goal["xte_p95_m_worst_at_6mps_by_fill"].values())
    assert goal["met"]
    worse = [
        dict(r, xte_p95_m=r["xte_p95_m"] * (4.0 if r["controller"] == "aipi_smc" else 1.0))
        for r in _rows()
    ]
    assert not summarise(worse, list(SCALE), resamples=300)["goal"]["met"]
    assert "goal met: True" in format_table(report)


def test_heat_map_is_fill_by_wind_and_the_figure_is_written(tmp_path):
    rows = _rows()
    fills, winds, maps = heat_maps(rows, list(SCALE))
    assert fills == [1.0, 0.5, 0.1, 0.03] and winds == [0.0, 6.0]
    assert maps["pid"].shape == (4, 2)
    windy = [
        r["xte_p95_m"]
        for r in rows
        if r["controller"] == "pid" and Cell.from_key(r["cell"]).wind_mps == 6.0
    ]
    assert np.nanmax(maps["pid"][:, 1]) <= max(windy)
    path = write_figure(rows, list(SCALE), tmp_path / "xte.png")
    assert path.stat().st_size > 10_000
