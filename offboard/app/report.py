"""``offboard report DIR [DIR2 ...]``: a flight record read back, redrawn and compared.

One folder: ``report.png`` is drawn again from ``flight.csv`` and the summary
(outcome, autopilot, profile, tracking, timing, tank) is printed. Several
folders: the same summary per folder and one figure ``compare.png`` (in the
first folder, or ``--out``) with their tracks, tracking errors and mass
estimates over flight time.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from offboard.app.record import NO_PLOTS, FlightRecorder, plotting_available

report_app = typer.Typer(add_completion=False, help=__doc__, pretty_exceptions_enable=False)


def summary_lines(recorder: FlightRecorder) -> list[str]:
    """What a user reads first about one flight."""
    s = recorder.summary
    identity = s.get("autopilot_identity") or {}
    stack = identity.get("stack", s.get("autopilot", "?"))
    version = identity.get("version", "?")
    lines = [
        f"{recorder.folder.name}: {s.get('outcome', '?')}: {s.get('reason', '')}",
        f"  autopilot {stack} {version}, profile {s.get('profile', '?')}, "
        f"controller {s.get('controller', '?')}, clock {s.get('clock', '?')}",
    ]
    params = {**(identity.get("params") or {}), **(s.get("autopilot_params") or {})}
    if params:
        lines.append("  parameters " + ", ".join(f"{k}={v:g}" for k, v in sorted(params.items())))
    tracking = s.get("tracking") or {}
    if tracking:
        lines.append(
            f"  tracking rms {tracking.get('rms_pos_m', math.nan):.3f} m, "
            f"max {tracking.get('max_pos_m', math.nan):.3f} m over "
            f"{tracking.get('duration_s', math.nan):.1f} s"
        )
    timing = s.get("timing") or {}
    if timing:
        lines.append(
            f"  loop period p50 {_num(timing.get('period_ms_p50')):.2f} ms, "
            f"p99 {_num(timing.get('period_ms_p99')):.2f} ms"
        )
    tank = s.get("tank_final") or {}
    if tank:
        lines.append(
            f"  mass at the end {_num(tank.get('total_mass_kg')):.2f} kg, "
            f"liquid {_num(tank.get('liquid_volume_l')):.2f} L ({tank.get('fault', '?')})"
        )
    applied = s.get("as_applied") or {}
    if applied:
        lines.append(
            f"  as applied: {_num(applied.get('mean_l_per_ha')):.1f} L/ha "
            f"(target {_num(applied.get('target_l_per_ha')):.1f}), CV "
            f"{100 * _num(applied.get('cv')):.1f} %, covered {_num(applied.get('covered_m2')):.0f}"
            f" of {_num(applied.get('planned_m2')):.0f} m^2 planned, gaps "
            f"{_num(applied.get('gap_m2')):.0f} m^2, "
            f"overlaps {_num(applied.get('overlap_m2')):.0f} m^2"
        )
    for check in s.get("checks") or []:
        if not check.get("ok", True):
            lines.append(f"  check {check.get('name')}: {check.get('detail')}")
    return lines


def profile_differences(recorders: list[FlightRecorder]) -> list[str]:
    """``section.field: a | b`` for each profile value the flights did not share."""
    flat = [_flatten(r.summary.get("profile_values") or {}) for r in recorders]
    keys = sorted(set().union(*flat))
    lines = []
    for key in keys:
        values = [f.get(key, "-") for f in flat]
        if any(v != values[0] for v in values[1:]):
            lines.append(f"  {key}: " + " | ".join(str(v) for v in values))
    return lines


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def compare_figure(recorders: list[FlightRecorder], path: Path) -> Path:
    """Tracks, position error and mass of several flights in one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    for index, recorder in enumerate(recorders):
        colour = f"C{index % 10}"
        label = recorder.folder.name
        if not recorder.rows:
            continue
        t = recorder.column("t_s")
        axes[0].plot(recorder.column("x_m"), recorder.column("y_m"), colour, lw=1, label=label)
        err = np.linalg.norm(
            np.stack(
                [recorder.column(f"{a}_m") - recorder.column(f"{a}_ref_m") for a in "xyz"], axis=1
            ),
            axis=1,
        )
        axes[1].plot(t, err, colour, lw=0.8, label=label)
        axes[2].plot(t, recorder.column("total_mass_est_kg"), colour, lw=1, label=label)
    axes[0].set_title("track (ENU)")
    axes[0].set_xlabel("east x [m]")
    axes[0].set_ylabel("north y [m]")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set_title("position error |p - p_ref|")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("m")
    axes[2].set_title("mass the controller used")
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("kg")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


@report_app.command()
def report(
    folders: Annotated[list[Path], typer.Argument(help="flight record folders")],
    out: Annotated[Path | None, typer.Option(help="comparison figure (several folders)")] = None,
    no_png: Annotated[bool, typer.Option("--no-png", help="print only")] = False,
) -> None:
    """Print each record's summary, redraw its report.png; compare several in one figure."""
    if not no_png and not plotting_available():
        typer.echo(f"offboard report: {NO_PLOTS}; --no-png prints the summaries", err=True)
        raise typer.Exit(2)
    recorders = []
    for folder in folders:
        try:
            recorder = FlightRecorder.load(folder)
        except (OSError, ValueError) as exc:
            typer.echo(f"offboard report: {folder}: not a flight record ({exc})", err=True)
            raise typer.Exit(2) from None
        recorders.append(recorder)
        # drawn first: a field flight's as-applied figures are computed again with it
        drawn = None if no_png else recorder.redraw()
        for line in summary_lines(recorder):
            typer.echo(line)
        if not no_png:
            if drawn is not None:
                typer.echo(f"  report {drawn}")
            field_map = recorder.folder / "as_applied.png"
            if "field" in recorder.summary and field_map.is_file():
                typer.echo(f"  as-applied map {field_map}")
    if len(recorders) > 1:
        differences = profile_differences(recorders)
        typer.echo("profile differences" + ("" if differences else ": none"))
        for line in differences:
            typer.echo(line)
    if len(recorders) > 1 and not no_png:
        figure = compare_figure(recorders, out or recorders[0].folder / "compare.png")
        typer.echo(f"comparison {figure}")


def _num(value: Any) -> float:
    return math.nan if value is None else float(value)
