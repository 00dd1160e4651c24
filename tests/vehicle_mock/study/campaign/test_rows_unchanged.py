"""Campaign rows on a fixed seed set are the slow path's, to floating-point noise.

The campaign flies the stretches between events in the compiled rate ticks
(:mod:`vehicle_mock.study.rate_kernels`, with PX4's position loop in front for the
cascade baseline) and the PID's translational step in floats;
the slow path flies every rate tick through the Python calls one by one
(``compiled_rate_loop=False``) and the PID through its numpy arithmetic. Both are
computed here, in the test, from the same runs: the rows (every metric column) and
the traces (every column, tick by tick) must agree.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from offboard.control.pid import PidController
from vehicle_mock.study.campaign.grid import RunSpec, quick_grid
from vehicle_mock.study.campaign.run import (
    DEFAULT_GAINS_DIR,
    DEFAULT_PROFILE,
    METRIC_COLUMNS,
    RunConfig,
    flat_metrics,
    simulate_run,
)

SHORT = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=4.0)
WHOLE = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=None)


def _fly(spec: RunSpec, config: RunConfig, *, slow: bool, monkeypatch: Any) -> tuple[Any, Any]:
    with monkeypatch.context() as patch:
        if slow:  # the PID's numpy arithmetic
            patch.setattr(PidController, "_step_translational", lambda self, inp: None)
            return simulate_run(spec, config, compiled_rate_loop=False)
        return simulate_run(spec, config)


def _assert_same(spec: RunSpec, config: RunConfig, monkeypatch: Any) -> Any:
    fast, events = _fly(spec, config, slow=False, monkeypatch=monkeypatch)
    slow, _ = _fly(spec, config, slow=True, monkeypatch=monkeypatch)
    assert fast.diverged is None and slow.diverged is None
    assert fast.trace.t_s.size == slow.trace.t_s.size > 0
    for name in fast.trace.__dataclass_fields__:
        np.testing.assert_allclose(
            getattr(fast.trace, name), getattr(slow.trace, name), rtol=1e-9, atol=1e-12,
            err_msg=name,
        )  # fmt: skip
    fast_row, slow_row = flat_metrics(fast, events), flat_metrics(slow, events)
    for column in METRIC_COLUMNS:
        a, b = fast_row[column], slow_row[column]
        if isinstance(a, float) and isinstance(b, float):
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(
                b, rel=1e-9, abs=1e-12
            ), column
        else:
            assert a == b, column
    return fast


@pytest.mark.parametrize(
    ("controller", "cell_index", "seed"),
    [
        ("aipi_smc", 1, 0),
        ("pid", 1, 1),
        ("pid_dob", 2, 0),
        ("aipi_smc_switching", 5, 1),
        ("px4_cascade", 1, 0),  # PX4's own position loop in front of the compiled ticks
    ],
)
def test_short_rows_match_the_slow_path(
    controller: str, cell_index: int, seed: int, monkeypatch: Any
) -> None:
    spec = RunSpec(controller, quick_grid()[cell_index], seed)
    fast = _assert_same(spec, SHORT, monkeypatch)
    # the run moved along the first line, not a hover
    travelled = np.linalg.norm(fast.trace.position_enu_m[-1] - fast.trace.position_enu_m[0])
    assert travelled > 1.0


@pytest.mark.slow
def test_whole_mission_row_matches_the_slow_path(monkeypatch: Any) -> None:
    """The whole mission (the windy, sluggish corner, 50 ms each way): the liquid dump,
    the gust step, the turns and the tank running low pass through both paths alike."""
    spec = RunSpec("pid_dob", quick_grid()[5], 1)
    fast = _assert_same(spec, WHOLE, monkeypatch)
    assert fast.trace.t_s[-1] > 35.0  # past the gust step (30 s)


def test_the_slow_path_is_what_flew(monkeypatch: Any) -> None:
    """The switch reaches the loop: without it the compiled rate ticks fly."""
    from vehicle_mock.study import rate_kernels

    calls = {"n": 0}
    original = rate_kernels.rate_ticks

    def counted(*args: Any) -> None:
        calls["n"] += 1
        original(*args)

    monkeypatch.setattr(rate_kernels, "rate_ticks", counted)
    spec = RunSpec("pid", quick_grid()[1], 0)
    config = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=0.5)
    simulate_run(spec, config, compiled_rate_loop=False)
    assert calls["n"] == 0
    simulate_run(spec, config)
    assert calls["n"] >= 40  # at least one stretch per offboard tick (0.5 s at 100 Hz)
