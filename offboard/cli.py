"""``offboard``: fly a vehicle (the mock, PX4 or ArduPilot) with AIPI-SMC.

``offboard --connect URL`` without ``--profile`` asks the vehicle who it is and
flies the matching simulation profile (sim-px4 / sim-ardupilot for the vehicle
mock's sprayer, sim-px4-sih / sim-ardupilot-quad for the firmware's own SITL
quad); field profiles are only ever flown when named. ``offboard report DIR
[DIR2 ...]`` redraws a flight record's report and prints its summary. ``offboard
signing --key-file K [--connect URL]`` makes the MAVLink signing key and sets it on
an ArduPilot.

Exit codes: 0 flight completed (or dry run passed), 2 bad profile/arguments,
3 refused before arming (pre-flight check failed, no autopilot), 4 a failsafe
or the pilot ended the flight (vehicle handed back), 5 stopped before take-off.
"""

from __future__ import annotations

import asyncio
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from offboard.configuration import ConfigError

if TYPE_CHECKING:
    from offboard.profile import Profile

# the shipped profiles (the bare command picks among the simulation ones)
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
# a field profile that arms or takes off from here flies only with this flag
CLEAR_OF_VEHICLE_FLAG = "--i-am-clear-of-the-vehicle"
# the bare command waits this long for an autopilot (a firmware booting with us), unless
# --set connection.connect_timeout_s=... says otherwise
IDENTIFY_TIMEOUT_S = 60.0

app = typer.Typer(add_completion=False, help=__doc__, pretty_exceptions_enable=False)


@app.command()
def run(
    profile: Annotated[
        str | None,
        typer.Option(
            "--profile",
            "-p",
            help="configs/<name>[.toml]; default: the simulation profile of the vehicle heard",
        ),
    ] = None,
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
    clear_of_vehicle: Annotated[
        bool,
        typer.Option(
            CLEAR_OF_VEHICLE_FLAG,
            help="a field profile arms or takes off by itself (flight.arming / "
            "flight.takeoff = 'offboard'): no one is near the vehicle",
        ),
    ] = False,
    controller: Annotated[
        str | None, typer.Option(help="aipi_smc, pid or autopilot_cascade (overrides profile)")
    ] = None,
    record_dir: Annotated[Path | None, typer.Option(help="where flight records go")] = None,
    resume: Annotated[
        Path | None,
        typer.Option(
            help="a field flight's record whose tank ran dry: after the refill, fly to "
            "where it stopped and spray the lines it left"
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live status line")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    state_dir: Annotated[
        Path | None,
        typer.Option(
            "--state-dir",
            help="running as a service: where the marker that tells a restart after a "
            "crash is kept (systemd: ${RUNTIME_DIRECTORY}); needs an [engage] switch",
        ),
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="section.field=VALUE over the profile (TOML value), e.g. "
            "mission.spray_pass.length_m=20; repeatable",
        ),
    ] = None,
) -> None:
    """Connect, check, fly the profile's mission, land, and write the flight record."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    from offboard.app.flight import Flight, FlightOptions
    from offboard.app.supervisor import Outcome
    from offboard.profile import apply_overrides, load_profile

    identity_line: str | None = None
    try:
        if clock not in (None, "wall", "vehicle"):
            raise ConfigError(f"--clock: expected wall or vehicle, got {clock!r}")
        if controller not in (None, "aipi_smc", "pid", "pid_dob", "autopilot_cascade"):
            raise ConfigError(f"--controller: unknown controller {controller!r}")
        if connect is not None:
            from offboard.mavlink import parse_connection_url

            try:
                parse_connection_url(connect)
            except ValueError as exc:
                raise ConfigError(f"--connect: {exc}") from None
        if profile is None:
            identity_line, profile = _identify_or_exit(
                connect, _identify_timeout_s(overrides or []), show_waiting=not quiet
            )
        loaded = apply_overrides(load_profile(profile), overrides or [])
        if not dry_run and not clear_of_vehicle:
            _refuse_unconfirmed_roles(loaded)
        if resume is not None:
            from offboard.app.mission_factory import resume_lines

            if loaded.mission.kind != "field":
                raise ConfigError("--resume: the profile's mission is not a field (mission.kind)")
            resume_lines(resume)  # a record without a breakpoint: refused before the link
        if state_dir is not None and not dry_run and loaded.engage.source == "none":
            raise ConfigError(
                "--state-dir (a service): engage.source is 'none'; a service waits for the "
                "pilot's engage ([engage] source = 'rc', 'gcs' or 'rc_or_gcs'), so that a "
                "restart never takes over by itself"
            )
        options = FlightOptions(
            connect_url=connect,
            resume=resume,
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
    from offboard.app.identify import sizing_text

    sizing = sizing_text(loaded.vehicle.dry_mass_kg, loaded.tank)
    if identity_line is not None:
        typer.echo(f"offboard: {identity_line}; profile {loaded.name}: {sizing}")
    else:
        typer.echo(f"offboard: profile {loaded.name}: {sizing}")
    service = None
    if state_dir is not None:
        from offboard.app.service_state import ServiceState

        service = ServiceState(state_dir)
        try:
            previous = service.begin(loaded.name)
        except OSError as exc:
            typer.echo(f"offboard: --state-dir: {exc}", err=True)
            raise typer.Exit(2) from None
        if previous is not None:
            flight.options.restarted = previous.describe()
            typer.echo(f"offboard: {previous.describe()}; idle until the pilot engages")
    # before the link opens: no deadline may start while the control law compiles
    typer.echo(f"offboard: control kernels ready in {flight.compile_kernels():.1f} s")
    result = asyncio.run(flight.run())
    if service is not None:
        service.end()  # an orderly end, whatever the outcome: no crash for the next start
    tracking = result.summary.get("tracking") or {}
    timing = result.summary.get("timing") or {}
    reason = result.reason
    if result.outcome is Outcome.DRY_RUN_OK and "checks_verdict" in result.summary:
        reason = f"{result.summary['checks_verdict']}; not armed (dry run)"
    typer.echo(f"offboard: {result.outcome.value}: {reason}")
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


def _refuse_unconfirmed_roles(profile: Profile) -> None:
    """A real vehicle that this process arms or lifts off: the operator says it is clear."""
    roles = profile.offboard_flight_roles
    if profile.is_field and roles:
        raise ConfigError(
            f"field profile {profile.name} has {' and '.join(roles)}: the vehicle's motors "
            f"start without the pilot; add {CLEAR_OF_VEHICLE_FLAG} once no one is near it"
        )


def _identify_timeout_s(overrides: list[str]) -> float:
    """How long the bare command listens for an autopilot."""
    from offboard.profile import ConnectionConfig, apply_overrides, load_profile

    if not any(item.startswith("connection.connect_timeout_s") for item in overrides):
        return IDENTIFY_TIMEOUT_S
    # validated as any profile value would be (bounds, one error naming the field)
    only = [item for item in overrides if item.startswith("connection.")]
    connection: ConnectionConfig = apply_overrides(
        load_profile(CONFIGS / "sim-px4"), only
    ).connection
    return connection.connect_timeout_s


def _identify_or_exit(connect: str | None, timeout_s: float, show_waiting: bool) -> tuple[str, str]:
    """``(identity line, profile path)`` of the vehicle on ``connect``; exit 3 if none fits."""
    from offboard.app.console import ConsoleStatus
    from offboard.app.identify import NoProfileMatch, identify_vehicle, pick_simulation_profile
    from offboard.profile import ConnectionConfig

    url = connect or ConnectionConfig().url
    waiting = ConsoleStatus(show_waiting)
    heard = "an autopilot"
    try:
        identity = asyncio.run(identify_vehicle(url, timeout_s, waiting.update_waiting))
        heard = identity.describe()
        picked = pick_simulation_profile(identity)
    except TimeoutError:
        typer.echo(
            f"offboard: no autopilot HEARTBEAT on {url} within {timeout_s:.0f} s",
            err=True,
        )
        raise typer.Exit(3) from None
    except NoProfileMatch as exc:
        typer.echo(f"offboard: {heard}: {exc}", err=True)
        raise typer.Exit(3) from None
    except OSError as exc:
        typer.echo(f"offboard: link: {exc}", err=True)
        raise typer.Exit(3) from None
    finally:
        waiting.stop()
    return identity.describe(), str(CONFIGS / picked) if CONFIGS.is_dir() else picked


def main(argv: list[str] | None = None) -> None:
    args = argv if argv is not None else sys.argv[1:]
    if args and args[0] == "report":
        from offboard.app.report import report_app

        report_app(args=args[1:], prog_name="offboard report")
        return
    if args and args[0] == "signing":
        from offboard.app.signing_setup import signing_app

        signing_app(args=args[1:], prog_name="offboard signing")
        return
    app(args=args, prog_name="offboard")


if __name__ == "__main__":
    main()
