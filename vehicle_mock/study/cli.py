"""``sprayer-study``: run controllers against the plant in-process and report.

sprayer-study --scenario paper --controller all --out out/study
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from offboard.configuration import ConfigError
from vehicle_mock.study.registry import CONTROLLERS, EXTRA_CONTROLLERS
from vehicle_mock.study.trace import SUBSYSTEMS

app = typer.Typer(add_completion=False, help=__doc__)


class ScenarioName(StrEnum):
    paper = "paper"
    spray = "spray"
    nominal_paper = "nominal_paper"
    nominal_spray = "nominal_spray"


class ControllerName(StrEnum):
    aipi_smc = "aipi_smc"
    aipi_smc_paper = "aipi_smc_paper"
    pid = "pid"
    px4_cascade = "px4_cascade"
    reference = "reference"
    all = "all"


def _table(comparison: dict) -> Table:
    table = Table(title=f"IAE, scenario {comparison['scenario']}")
    table.add_column("controller")
    for name in SUBSYSTEMS:
        table.add_column(name, justify="right")
    table.add_column("RMS pos [m]", justify="right")
    for controller, values in comparison["iae"].items():
        rms = comparison["rms_position_error_m"][controller]
        diverged = comparison["diverged"][controller]
        label = controller + (" (diverged)" if diverged else "")
        table.add_row(label, *(f"{values[s]:.3f}" for s in SUBSYSTEMS), f"{rms:.3f}")
    reduction = comparison.get("iae_reduction_pct_vs_pid")
    if reduction:
        table.add_row(
            "aipi_smc vs pid [%]",
            *(f"{reduction[s]:+.1f}" if reduction[s] is not None else "-" for s in SUBSYSTEMS),
            "",
        )
    return table


@app.command()
def run(
    scenario: Annotated[ScenarioName, typer.Option(help="scenario to fly")] = ScenarioName.paper,
    controller: Annotated[
        list[ControllerName] | None,
        typer.Option(
            help="controller(s), repeatable; 'all' = aipi_smc, pid, px4_cascade, reference"
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="output directory (JSON and PNG)")] = Path("out/study"),
    duration: Annotated[float | None, typer.Option(min=0.1, help="override duration [s]")] = None,
    plots: Annotated[bool, typer.Option(help="write PNG figures")] = True,
    seed: Annotated[int | None, typer.Option(help="override the disturbance seed")] = None,
) -> None:
    """Run the study and write per-run reports, plots and a comparison."""
    from vehicle_mock.study.scenario_catalogue import SCENARIOS
    from vehicle_mock.study.study_api import compare

    console = Console()
    names: list[str] = []
    for item in controller or [ControllerName.all]:
        chosen = list(CONTROLLERS) if item is ControllerName.all else [item.value]
        names += [n for n in chosen if n not in names]
    assert all(n in CONTROLLERS + EXTRA_CONTROLLERS for n in names)
    try:
        kwargs = {} if seed is None else {"seed": seed}
        built = SCENARIOS[scenario.value](**kwargs)
        result = compare(built, names, out_dir=out, duration_s=duration, make_plots=plots,
                         console=console)  # fmt: skip
    except ConfigError as exc:
        console.print(f"[red]{exc}[/red]")
        raise typer.Exit(2) from None
    console.print(_table(result.comparison))
    console.print(f"reports and figures in {out / built.name}")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
