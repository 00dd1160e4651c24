"""The results table resumes (skips done rows, completes a torn table) and a run's
row does not depend on the executor that computed it."""

from __future__ import annotations

import math

import pytest

from vehicle_mock.study.campaign.execute import execute, pending
from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.run import RunConfig, run_row
from vehicle_mock.study.campaign.table import ResultsTable

TIMING = ("wall_time_s", "cpu_time_s")


def _same(row_a: dict, row_b: dict) -> bool:
    keys = set(row_a) - set(TIMING)
    assert keys == set(row_b) - set(TIMING)
    for key in keys:
        a, b = row_a[key], row_b[key]
        if isinstance(a, float) and math.isnan(a):
            if not (isinstance(b, float) and math.isnan(b)):
                return False
        elif a != b:
            return False
    return True


def _fake_row(controller: str, seed: int, value: float) -> dict:
    return {
        "controller": controller,
        "cell": Cell().key,
        "seed": seed,
        "code_version": "v",
        "gains_hash": "h",
        "xte_p95_m": value,
        "diverged": False,
    }


def test_table_skips_rows_already_there_and_reads_back_types(tmp_path):
    path = tmp_path / "runs.csv"
    table = ResultsTable(path)
    assert table.append(_fake_row("pid", 0, 0.1))
    assert not table.append(_fake_row("pid", 0, 0.2))  # same key: not twice
    table.append(_fake_row("pid", 1, float("nan")))
    again = ResultsTable(path)
    assert len(again) == 2
    assert again.rows[0]["seed"] == 0 and again.rows[0]["xte_p95_m"] == 0.1
    assert again.rows[0]["diverged"] is False and math.isnan(again.rows[1]["xte_p95_m"])
    assert ("pid", Cell().key, 1, "v", "h") in again


def test_a_torn_table_is_completed_not_duplicated(tmp_path):
    path = tmp_path / "runs.csv"
    table = ResultsTable(path)
    for seed in range(3):
        table.append(_fake_row("aipi_smc", seed, 0.01 * seed))
    text = path.read_text()
    path.write_text(text[: len(text) - 9])  # killed in the middle of the last write
    resumed = ResultsTable(path)
    assert [r["seed"] for r in resumed.rows] == [0, 1]
    resumed.append(_fake_row("aipi_smc", 2, 0.02))
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 3 and len({line for line in lines}) == 4
    assert [r["seed"] for r in ResultsTable(path).rows] == [0, 1, 2]


@pytest.fixture(scope="module")
def tiny():
    """A 2-s cut of the campaign mission (still inside the first line's run-up)."""
    return RunConfig(duration_s=2.0)


def test_a_rerun_runs_nothing_and_an_interrupted_one_only_the_rest(tmp_path, tiny):
    specs = [RunSpec("pid", Cell(wind_mps=6.0), seed) for seed in range(3)]
    path = tmp_path / "runs.csv"
    table = ResultsTable(path)
    assert execute(specs[:2], tiny, table, executor="serial") == 2  # then interrupted
    table = ResultsTable(path)
    assert [s.seed for s in pending(specs, tiny, table)] == [2]
    assert execute(specs, tiny, table, executor="serial") == 1
    assert execute(specs, tiny, ResultsTable(path), executor="serial") == 0
    assert sorted(r["seed"] for r in ResultsTable(path).rows) == [0, 1, 2]
    # another configuration (gains, mission cut) is another key: its rows are redone
    other = RunConfig(duration_s=2.5)
    assert len(pending(specs, other, ResultsTable(path))) == 3


def test_the_same_row_from_this_process_and_from_a_process_pool(tmp_path, tiny):
    specs = [
        RunSpec("aipi_smc", Cell(fill=0.1, wind_mps=6.0, latency_s=0.03, mass_bias=0.2), 4),
        RunSpec("px4_cascade", Cell(fill=0.5, wind_mps=6.0, attitude_gain=0.5), 4),
    ]
    serial = {r["controller"]: r for r in (run_row(s, tiny) for s in specs)}
    table = ResultsTable(tmp_path / "pool.csv")
    assert execute(specs, tiny, table, executor="process", workers=2) == 2
    pooled = {r["controller"]: r for r in ResultsTable(tmp_path / "pool.csv").rows}
    for name in serial:
        assert _same(serial[name], pooled[name]), name
    # and another seed is another flight (the seed drives the gusts)
    other = run_row(RunSpec("aipi_smc", specs[0].cell, 5), tiny)
    assert other["tilt_rate_rms_radps"] != serial["aipi_smc"]["tilt_rate_rms_radps"]


def test_the_cluster_executor_says_what_to_install_without_dask(tmp_path, tiny, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.startswith("dask"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    specs = [RunSpec("pid", Cell(), 0)]
    with pytest.raises(SystemExit, match=r"sprayer-offboard\[cluster\]"):
        execute(
            specs,
            tiny,
            ResultsTable(tmp_path / "t.csv"),
            executor="dask",
            scheduler="tcp://127.0.0.1:1",
        )
