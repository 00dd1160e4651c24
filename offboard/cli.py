"""``offboard``: fly a vehicle (the mock, PX4 or ArduPilot) with AIPI-SMC.

Exit codes: 0 flight completed (or dry run passed), 2 bad profile/arguments,
3 refused before arming (pre-flight check failed, no autopilot), 4 a failsafe
or the pilot ended the flight (vehicle handed back), 5 stopped before take-off.
"""

from __future__ import annotations

import asyncio
import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from offboard.configuration import ConfigError

app = typer.Typer(add_completion=False, help=__doc__, pretty_exceptions_enable=False)


@app.command()
def run(
    profile: Annotated[str, typer.Option("--profile", "-p", help="configs/<name>[.toml]")],
    connect: Annotated[
        str | None,
        typer.Option(
            "--connect", "-c", help="udp:/udpin:/udpout:/tcp:/serial: URL (overrides profile)"
        ),
    ] = None,
    clock: Annotated[
        str | None, typer.Option(help="wall (fixed rate) or vehicle (lockstep with time_boot_ms)")
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="connect and check; never arm")
    ] = False,
    controller: Annotated[
        str | None, typer.Option(help="aipi_smc, pid or autopilot_cascade (overrides profile)")
    ] = None,
    record_dir: Annotated[Path | None, typer.Option(help="where flight records go")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live status line")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
) -> None:
    """Connect, check, fly the profile's mission, land, and write the flight record."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    from offboard.app.flight import Flight, FlightOptions
    from offboard.profile import load_profile

    try:
        if clock not in (None, "wall", "vehicle"):
            raise ConfigError(f"--clock: expected wall or vehicle, got {clock!r}")
        if controller not in (None, "aipi_smc", "pid", "autopilot_cascade"):
            raise ConfigError(f"--controller: unknown controller {controller!r}")
        if connect is not None:
            from offboard.mavlink import parse_connection_url

            try:
                parse_connection_url(connect)
            except ValueError as exc:
                raise ConfigError(f"--connect: {exc}") from None
        loaded = load_profile(profile)
        options = FlightOptions(
            connect_url=connect,
            clock=clock,
            dry_run=dry_run,
            record_dir=record_dir,
            console=False if quiet else None,
            controller=controller,
        )
        flight = Flight(loaded, options)
    except ConfigError as exc:
        typer.echo(f"offboard: {exc}".replace("\n", "; "), err=True)
        raise typer.Exit(2) from None
    # before the link opens: no deadline may start while the control law compiles
    typer.echo(f"offboard: control kernels ready in {flight.compile_kernels():.1f} s")
    result = asyncio.run(flight.run())
    tracking = result.summary.get("tracking") or {}
    timing = result.summary.get("timing") or {}
    typer.echo(f"offboard: {result.outcome.value}: {result.reason}")
    if tracking:
        rms, peak = tracking["rms_pos_m"], tracking["max_pos_m"]
        typer.echo(
            f"offboard: tracking rms {rms:.3f} m, max {peak:.3f} m; "
            f"loop period p50 {timing.get('period_ms_p50', float('nan')):.2f} ms, "
            f"p99 {timing.get('period_ms_p99', float('nan')):.2f} ms"
        )
    if result.record_dir is not None:
        typer.echo(f"offboard: flight record in {result.record_dir}")
    raise typer.Exit(result.exit_code)


def main(argv: list[str] | None = None) -> None:
    app(args=argv if argv is not None else sys.argv[1:], prog_name="offboard")


if __name__ == "__main__":
    main()
