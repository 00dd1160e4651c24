"""Run the campaign's runs: in this process, on a local process pool, or on a Dask
cluster; each finished row goes into the results table at once.

A run's row depends on its ``RunSpec`` and the ``RunConfig`` only (every random
source is seeded from the run's seed), so the executor does not change it.

``run`` (default :func:`~.run.run_row`) is what computes a row; the firmware
campaign passes its own (:func:`vehicle_mock.firmware.campaign_run.firmware_run_row`)
with a config that has ``gains_hash(controller)`` and a ``code_version``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from vehicle_mock.study.campaign.grid import RunSpec
from vehicle_mock.study.campaign.run import RunConfig, run_row
from vehicle_mock.study.campaign.table import ResultsTable, RowKey

# rough relative cost of one run (the cascade's loop is the slowest): longest first
_COST = {"px4_cascade": 1.4, "aipi_smc": 1.1, "pid_dob": 1.0, "pid": 1.0}
RunFn = Callable[[RunSpec, Any], dict[str, Any]]


def _code_version(config: Any) -> str:
    from vehicle_mock.study.campaign.run import CODE_VERSION

    return str(getattr(config, "code_version", CODE_VERSION))


def spec_key(spec: RunSpec, config: Any) -> RowKey:
    return (
        spec.controller,
        spec.cell.key,
        spec.seed,
        _code_version(config),
        config.gains_hash(spec.controller),
    )


def pending(specs: Iterable[RunSpec], config: Any, table: ResultsTable) -> list[RunSpec]:
    """The runs not yet in the table, the costliest first (a pool drains evenly)."""
    version = _code_version(config)
    hashes: dict[str, str] = {}
    todo = []
    for spec in specs:
        if spec.controller not in hashes:  # reading the gain files once per controller
            hashes[spec.controller] = config.gains_hash(spec.controller)
        key = (spec.controller, spec.cell.key, spec.seed, version, hashes[spec.controller])
        if key not in table:
            todo.append(spec)
    return sorted(todo, key=lambda s: -_COST.get(s.controller, 1.0))


def _serial(specs: list[RunSpec], config: Any, run: RunFn = run_row) -> Iterator[dict[str, Any]]:
    for spec in specs:
        yield run(spec, config)


def _pool(
    specs: list[RunSpec], config: Any, workers: int, run: RunFn = run_row
) -> Iterator[dict[str, Any]]:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        waiting: set[Future[dict[str, Any]]] = set()
        queue = list(reversed(specs))
        while queue or waiting:
            while queue and len(waiting) < 2 * workers:  # a bounded queue: Ctrl-C is quick
                waiting.add(pool.submit(run, queue.pop(), config))
            done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()


def _dask(
    specs: list[RunSpec], config: Any, address: str, run: RunFn = run_row
) -> Iterator[dict[str, Any]]:
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise SystemExit(
            "--scheduler needs Dask distributed: pip install 'sprayer-offboard[cluster]' "
            f"(or 'dask[distributed]'); {exc}"
        ) from exc
    with Client(address) as client:
        futures = [client.submit(run, spec, config, pure=False) for spec in specs]
        for future in as_completed(futures):
            yield future.result()


def execute(
    specs: Iterable[RunSpec],
    config: RunConfig | Any,
    table: ResultsTable,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    run: RunFn = run_row,
) -> int:
    """Run every spec not yet in ``table`` and append its row; returns how many ran.

    ``executor``: ``serial`` (this process), ``process`` (a local pool of ``workers``,
    default one per core) or ``dask`` (a distributed Client at ``scheduler``)."""
    todo = pending(specs, config, table)
    if not todo:
        return 0
    if executor == "serial":
        rows = _serial(todo, config, run)
    elif executor == "process":
        rows = _pool(todo, config, workers or os.cpu_count() or 1, run)
    elif executor == "dask":
        if not scheduler:
            raise ValueError("the dask executor needs a scheduler address")
        rows = _dask(todo, config, scheduler, run)
    else:
        raise ValueError(f"unknown executor {executor!r}: serial, process or dask")
    count = 0
    for row in rows:
        table.append(row)
        count += 1
        if on_row is not None:
            on_row(row)
    return count
