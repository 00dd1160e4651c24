"""``sprayer-study``: run controllers against the plant in-process and report.

sprayer-study --scenario paper --controller all --out out/study
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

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
    pid_dob = "pid_dob"
    px4_cascade = "px4_cascade"
    reference = "reference"
    autopilot_cascade = "autopilot_cascade"
    all = "all"


class LoopPath(StrEnum):
    torque = "torque"  # the paper's experiment: 6-channel controllers output body torques
    setpoint = "setpoint"  # the field's ControlStep through the mock's attitude/rate loops


def spray_table(table: dict[str, Any]) -> Table:
    """Tracking and spray quality per controller on the setpoint path."""
    out = Table(title=f"setpoint path, scenario {table['scenario']}")
    columns = ("IAE x", "IAE y", "IAE z", "RMS [m]", "XTE RMS [m]", "XTE p95 [m]",
               "|XTE|>0.25 m", "height p95 [m]", "speed p95", "tilt rate RMS", "thrust std [N]",
               "saturated [s]")  # fmt: skip
    out.add_column("controller")
    for name in columns:
        out.add_column(name, justify="right")

    def shown(value: float | None, fmt: str = ".3f") -> str:
        return "-" if value is None else format(value, fmt)

    for controller, run in table["runs"].items():
        iae, spray = run.get("iae_position", {}), run.get("spray_quality", {})
        label = controller + (" (diverged)" if run.get("diverged") else "")
        out.add_row(
            label, *(shown(iae.get(a)) for a in "xyz"), shown(run.get("rms_position_error_m")),
            shown(spray.get("xte_rms_m")), shown(spray.get("xte_p95_m")),
            shown(spray.get("xte_fraction_over_limit"), ".1%"),
            shown(spray.get("height_error_p95_m")), shown(spray.get("speed_error_p95_rel"), ".1%"),
            shown(spray.get("tilt_rate_rms_radps")), shown(spray.get("thrust_std"), ".1f"),
            shown(spray.get("saturated_time_s"), ".2f"),
        )  # fmt: skip
    return out


def _table(comparison: dict[str, Any]) -> Table:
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
    path: Annotated[
        LoopPath,
        typer.Option(
            help="torque: the paper's 6-channel experiment; setpoint: the field's ControlStep "
            "flown through the autopilot's attitude/rate loops (aipi_smc, pid, autopilot_cascade)"
        ),
    ] = LoopPath.torque,
) -> None:
    """Run the study and write per-run reports, plots and a comparison."""
    from vehicle_mock.study.scenario_catalogue import SCENARIOS
    from vehicle_mock.study.study_api import compare, compare_setpoint

    console = Console()
    if path is LoopPath.setpoint:
        from vehicle_mock.study.setpoint_loop import SETPOINT_CONTROLLERS

        chosen = [c.value for c in controller or [ControllerName.all]]
        picked = list(SETPOINT_CONTROLLERS) if "all" in chosen else chosen
        unknown = [c for c in picked if c not in SETPOINT_CONTROLLERS]
        if unknown:
            console.print(f"[red]--path setpoint flies {SETPOINT_CONTROLLERS}, not {unknown}[/red]")
            raise typer.Exit(2)
        kwargs = {} if seed is None else {"seed": seed}
        built = SCENARIOS[scenario.value](**kwargs)
        table = compare_setpoint(built, picked, out_dir=out, duration_s=duration)
        Console(width=max(console.width, 180)).print(spray_table(table))
        console.print(f"comparison in {out / built.name / 'setpoint'}")
        return
    names: list[str] = []
    for item in controller or [ControllerName.all]:
        chosen = list(CONTROLLERS) if item is ControllerName.all else [item.value]
        names += [n for n in chosen if n not in names]
    if "autopilot_cascade" in names:
        console.print("[red]autopilot_cascade flies only on --path setpoint[/red]")
        raise typer.Exit(2)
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
