"""The distributed engine: a small campaign on a ``dask.distributed`` LocalCluster with
two workers gets the rows the process pool gets (in process: the same numbers; on
real firmware, where it is found: the same complete rows)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from vehicle_mock.study.campaign.execute import execute
from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.run import RunConfig
from vehicle_mock.study.campaign.table import ResultsTable, row_key

pytestmark = pytest.mark.slow
distributed = pytest.importorskip("dask.distributed")

TIMING = ("wall_time_s", "cpu_time_s")


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A scheduler with two single-threaded worker processes on this machine."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield str(cluster.scheduler_address)


def _by_key(path: Path) -> dict[Any, dict[str, Any]]:
    return {row_key(r): r for r in ResultsTable(path).rows}


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return bool(a == b)


def test_the_cluster_gets_the_process_pools_rows(tmp_path: Path, scheduler: str) -> None:
    config = RunConfig(duration_s=2.0)  # the first 2 s of the mission
    specs = [
        RunSpec("pid", Cell(wind_mps=6.0), 1),
        RunSpec("aipi_smc", Cell(fill=0.1, latency_s=0.05, mass_bias=-0.2, wind_mps=3.0), 2),
        RunSpec("px4_cascade", Cell(fill=0.5, attitude_gain=0.5), 0),
    ]
    pool, cluster = tmp_path / "pool.csv", tmp_path / "dask.csv"
    assert execute(specs, config, ResultsTable(pool), executor="process", workers=2) == 3
    assert execute(specs, config, ResultsTable(cluster), executor="dask", scheduler=scheduler) == 3
    pooled, distributed_rows = _by_key(pool), _by_key(cluster)
    assert pooled.keys() == distributed_rows.keys()
    for key, row in pooled.items():
        other = distributed_rows[key]
        assert list(row) == list(other)
        for name in set(row) - set(TIMING):
            assert _equal(row[name], other[name]), (key, name, row[name], other[name])
    # resumable on the cluster too
    assert execute(specs, config, ResultsTable(cluster), executor="dask", scheduler=scheduler) == 0


@pytest.mark.firmware
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_firmware_run_on_the_cluster(tmp_path: Path, scheduler: str, autopilot: str) -> None:
    from tests.vehicle_mock.firmware.conftest import require_firmware
    from tests.vehicle_mock.firmware.test_firmware_campaign import CONTROLLER
    from vehicle_mock.study.campaign.firmware import FIRMWARE_COLUMNS, FirmwareRunConfig
    from vehicle_mock.study.campaign.firmware_run import firmware_run_row

    require_firmware(autopilot)
    config = FirmwareRunConfig(autopilot)
    spec = RunSpec(CONTROLLER[autopilot], Cell(), 0)
    pool, cluster = tmp_path / "pool.csv", tmp_path / "dask.csv"
    execute([spec], config, ResultsTable(pool), executor="process", workers=1, run=firmware_run_row)
    execute(
        [spec], config, ResultsTable(cluster), executor="dask", scheduler=scheduler,
        run=firmware_run_row,
    )  # fmt: skip
    (a,), (b,) = ResultsTable(pool).rows, ResultsTable(cluster).rows
    # the firmware is not seeded (its own estimator, its timing): the same key, the same
    # complete row, both flights completed; the numbers agree within the flight's spread
    assert row_key(a) == row_key(b)
    assert list(a) == list(b)
    assert a["completed"] is True and b["completed"] is True, (a, b)
    for name in FIRMWARE_COLUMNS:
        assert name in b
    assert abs(float(a["xte_p95_m"]) - float(b["xte_p95_m"])) < 0.5
