"""The campaign's fast path flies the same run as the plain-numpy inner loops.

Two seconds of campaign runs (the field's tick, the mock's autopilot, the plant,
gusts, latency, a gust step) flown twice: once as the campaign flies them (the
compiled attitude, rate and position loops) and once with the autopilot's loops
swapped for their plain-numpy originals (:mod:`vehicle_mock.autopilot.cascade_reference`).
Every column of the trace agrees to floating-point noise, tick for tick.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from vehicle_mock.autopilot.cascade_reference import (
    ReferenceAttitudeControl,
    ReferencePositionCascade,
    ReferenceRateControl,
)
from vehicle_mock.study.campaign.grid import RunSpec, quick_grid
from vehicle_mock.study.campaign.run import (
    DEFAULT_GAINS_DIR,
    DEFAULT_PROFILE,
    RunConfig,
    configure_autopilot,
    simulate_run,
)

CONFIG = RunConfig(profile=DEFAULT_PROFILE, gains_dir=DEFAULT_GAINS_DIR, duration_s=2.0)


def _with_reference_loops(spec: RunSpec) -> Any:
    """The campaign's autopilot hook, then the plain-numpy loops on the gains it set."""
    cascade_file = CONFIG.gains_file(spec.controller) if spec.controller == "px4_cascade" else None
    campaign_hook = configure_autopilot(spec.cell.attitude_gain, cascade_file)

    def configure(autopilot: Any) -> None:
        campaign_hook(autopilot)
        gains = autopilot.gains
        autopilot.position_ctrl = ReferencePositionCascade(gains)
        autopilot.attitude_ctrl = ReferenceAttitudeControl(gains)
        autopilot.rate_ctrl = ReferenceRateControl(gains, autopilot.torque_scale_nm)

    return configure


@pytest.mark.parametrize(
    ("controller", "cell_index"),
    [("aipi_smc", 1), ("pid_dob", 2), ("px4_cascade", 1)],  # windy: sluggish / twitchy corner
)
def test_fast_loops_fly_the_reference_run(controller: str, cell_index: int) -> None:
    spec = RunSpec(controller, quick_grid()[cell_index], seed=1)
    fast, _ = simulate_run(spec, CONFIG)
    slow, _ = simulate_run(spec, CONFIG, configure_autopilot=_with_reference_loops(spec))
    assert fast.diverged is None and slow.diverged is None
    assert isinstance(slow.autopilot.rate_ctrl, ReferenceRateControl)  # the slow path flew
    assert not isinstance(fast.autopilot.rate_ctrl, ReferenceRateControl)
    assert fast.trace.t_s.size == slow.trace.t_s.size == 200  # 2 s at 100 Hz
    for name in fast.trace.__dataclass_fields__:
        np.testing.assert_allclose(
            getattr(fast.trace, name), getattr(slow.trace, name), rtol=1e-7, atol=1e-9,
            err_msg=name,
        )  # fmt: skip
    # the run moved: the vehicle flew the mission's first line, not a hover
    travelled = np.linalg.norm(fast.trace.position_enu_m[-1] - fast.trace.position_enu_m[0])
    assert travelled > 1.0
