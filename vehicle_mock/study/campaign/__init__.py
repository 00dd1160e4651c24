"""The robustness campaign: the evaluation mission flown by every controller over a
grid of perturbations (fill, mass-estimate bias, inertia, autopilot attitude gain,
link latency, wind) with several seeds per cell; see docs/campaign.md."""

from vehicle_mock.study.campaign.grid import Cell, RunSpec, full_grid, quick_grid, runs
from vehicle_mock.study.campaign.run import CONTROLLERS, RunConfig, run_row

__all__ = [
    "CONTROLLERS",
    "Cell",
    "RunConfig",
    "RunSpec",
    "full_grid",
    "quick_grid",
    "run_row",
    "runs",
]
