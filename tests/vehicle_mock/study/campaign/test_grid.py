"""The campaign grid: expansion, cell keys, the quick grid's coverage."""

from __future__ import annotations

import pytest

from vehicle_mock.study.campaign.grid import (
    FILLS,
    Cell,
    expand,
    full_grid,
    quick_grid,
    runs,
)


def test_full_grid_is_the_product_of_every_axis_with_unique_keys():
    cells = full_grid()
    assert len(cells) == 4 * 3 * 3 * 3 * 3 * 3
    assert len({c.key for c in cells}) == len(cells)
    assert {c.fill for c in cells} == set(FILLS)
    assert {c.wind_mps for c in cells} == {0.0, 3.0, 6.0}
    assert {c.latency_s for c in cells} == {0.01, 0.03, 0.05}


def test_cell_key_round_trips_and_rejects_a_partial_key():
    cell = Cell(
        fill=0.03,
        mass_bias=-0.2,
        inertia_scale=1.3,
        attitude_gain=0.5,
        latency_s=0.05,
        wind_mps=6.0,
    )
    assert cell.key == (
        "fill=0.03|mass_bias=-0.2|inertia_scale=1.3|attitude_gain=0.5|latency_s=0.05|wind_mps=6"
    )
    assert Cell.from_key(cell.key) == cell
    assert cell.perturbation == "mass_bias=-0.2,inertia_scale=1.3,attitude_gain=0.5,latency_s=0.05"
    assert Cell().perturbation == "nominal"
    with pytest.raises(ValueError, match="exactly"):
        Cell.from_key("fill=1|wind_mps=0")


def test_expand_keeps_a_fixed_order():
    cells = expand(
        fills=(1.0, 0.5),
        mass_biases=(0.0,),
        inertia_scales=(1.0,),
        attitude_gains=(1.0,),
        latencies_s=(0.01,),
        winds_mps=(0.0, 6.0),
    )
    assert [(c.fill, c.wind_mps) for c in cells] == [(1.0, 0.0), (1.0, 6.0), (0.5, 0.0), (0.5, 6.0)]


def test_quick_grid_covers_every_fill_in_still_air_and_in_gusty_6_mps_with_corners():
    cells = quick_grid()
    for fill in FILLS:
        mine = [c for c in cells if c.fill == fill]
        assert {c.wind_mps for c in mine} == {0.0, 6.0}
        assert any(c.perturbation == "nominal" for c in mine)
    corners = {c.perturbation for c in cells if c.wind_mps == 6.0}
    assert len(corners) == 2 and "nominal" not in corners


def test_runs_pair_every_controller_on_every_cell_and_seed():
    specs = list(runs(["aipi_smc", "pid"], quick_grid()[:2], seeds=3))
    assert len(specs) == 2 * 2 * 3
    assert len({(s.controller, s.cell.key, s.seed) for s in specs}) == len(specs)
    # cells outermost: a table cut short holds whole (cell, seed) pairs first
    assert [s.controller for s in specs[:2]] == ["aipi_smc", "pid"]
