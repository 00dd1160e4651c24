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
def test_a_firmware_run_on_the_cluster(tmp_path: Path, scheduler: str) -> None:
    # one flight, on ArduCopter (the firmware campaign's tier test flies PX4 through the
    # process pool): the firmware is not seeded, so what the cluster must give is the
    # pool's complete row for the same spec, not the same numbers
    from tests.vehicle_mock.firmware.conftest import require_firmware
    from tests.vehicle_mock.firmware.test_firmware_campaign import CONTROLLER
    from vehicle_mock.study.campaign.firmware import FIRMWARE_COLUMNS, FirmwareRunConfig
    from vehicle_mock.study.campaign.firmware_run import firmware_run_row

    autopilot = "ardupilot"
    require_firmware(autopilot)
    config = FirmwareRunConfig(autopilot)
    spec = RunSpec(CONTROLLER[autopilot], Cell(), 0)
    cluster = tmp_path / "dask.csv"
    done = execute(
        [spec], config, ResultsTable(cluster), executor="dask", scheduler=scheduler,
        run=firmware_run_row,
    )  # fmt: skip
    assert done == 1
    (row,) = ResultsTable(cluster).rows
    assert (row["controller"], row["cell"], int(row["seed"])) == (
        spec.controller,
        spec.cell.key,
        spec.seed,
    )
    assert row["completed"] is True, row
    for name in FIRMWARE_COLUMNS:
        assert name in row
    assert math.isfinite(float(row["xte_p95_m"]))
