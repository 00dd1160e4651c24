"""``vehicle-mock``: a SITL-style MAVLink vehicle (PX4 or ArduPilot personality)."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from offboard.configuration import ConfigError
from offboard.mavlink import SigningConfig
from vehicle_mock.profile import LinkSettings, load_profile
from vehicle_mock.runner import VehicleRunner, default_links
from vehicle_mock.vehicle import MockVehicle

app = typer.Typer(add_completion=False, help=__doc__)


class AutopilotChoice(StrEnum):
    px4 = "px4"
    ardupilot = "ardupilot"


def default_params_path(autopilot: str, sysid: int) -> Path:
    state_home = Path(os.environ.get("XDG_STATE_HOME", Path.home() / ".local" / "state"))
    return state_home / "vehicle-mock" / f"{autopilot}-sysid{sysid}-params.json"


@app.command()
def run(
    autopilot: Annotated[AutopilotChoice, typer.Option("--autopilot", help="personality")],
    profile: Annotated[
        str, typer.Option("--profile", help="configs/mock/<vehicle>[.toml]")
    ] = "configs/mock/sprayer-30kg",
    speedup: Annotated[
        float, typer.Option("--speedup", min=0.01, help="sim seconds per wall second")
    ] = 1.0,
    lockstep: Annotated[
        bool,
        typer.Option(
            "--lockstep", help="advance one lockstep period ([sim] lockstep_period_s) per setpoint"
        ),
    ] = False,
    instance: Annotated[
        int, typer.Option("--instance", min=0, max=50, help="SITL instance number")
    ] = 0,
    sysid: Annotated[
        int | None, typer.Option("--sysid", min=1, max=250, help="default 1 + instance")
    ] = None,
    link: Annotated[
        list[str] | None, typer.Option("--link", help="extra GCS-style link URL (repeatable)")
    ] = None,
    onboard_link: Annotated[
        list[str] | None,
        typer.Option("--onboard-link", help="extra API-style link URL, PX4 onboard rates"),
    ] = None,
    no_default_links: Annotated[bool, typer.Option("--no-default-links")] = False,
    forward: Annotated[
        bool,
        typer.Option(
            "--forward",
            help="route other systems' messages between the links (as SITL does): a "
            "companion's STATUSTEXT / NAMED_VALUE_FLOAT reach the GCS link",
        ),
    ] = False,
    params_file: Annotated[
        Path | None, typer.Option("--params-file", help="parameter store (JSON)")
    ] = None,
    wipe_params: Annotated[
        bool, typer.Option("--wipe-params", help="start from the defaults")
    ] = False,
    duration: Annotated[
        float | None, typer.Option("--duration", help="stop after this much sim time (s)")
    ] = None,
    tlog: Annotated[Path | None, typer.Option("--tlog", help="record every frame")] = None,
    stats_json: Annotated[
        Path | None, typer.Option("--stats-json", help="write run statistics at exit")
    ] = None,
    signing_key: Annotated[
        str | None,
        typer.Option(
            "--signing-key", help="MAVLink 2 signing: 32-byte secret key as 64 hex digits"
        ),
    ] = None,
    accept_unsigned: Annotated[
        bool, typer.Option("--accept-unsigned", help="with --signing-key, still accept unsigned")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet")] = False,
    firmware: Annotated[
        str | None,
        typer.Option("--firmware", help="real SITL build DIR (or 'auto') flies the plant"),
    ] = None,
) -> None:
    """Run the vehicle until interrupted."""
    if firmware is not None:  # docs/firmware.md
        from vehicle_mock.firmware.cli import run_firmware

        found = None if firmware == "auto" else firmware
        code = run_firmware(
            autopilot.value, found, profile, instance, speedup, duration, stats_json, quiet=quiet
        )
        raise typer.Exit(code)
    try:
        loaded, profile_path = load_profile(profile)
        system_id = sysid if sysid is not None else 1 + instance
        params_path = params_file or default_params_path(autopilot.value, system_id)
        if wipe_params and params_path.exists():
            params_path.unlink()
        links = (
            []
            if no_default_links
            else list(loaded.links or default_links(autopilot.value, instance))
        )
        links += [LinkSettings(url=url, mode="normal") for url in link or []]
        links += [LinkSettings(url=url, mode="onboard") for url in onboard_link or []]
        if forward:
            links = [settings.model_copy(update={"forward": True}) for settings in links]
        if not links:
            raise ConfigError("no links: give --link/--onboard-link or drop --no-default-links")
        vehicle = MockVehicle(
            autopilot.value,
            loaded,
            sysid=system_id,
            params_path=params_path,
            profile_dir=profile_path.parent,
            lockstep=lockstep,
        )
        signing = None
        if signing_key is not None:
            try:
                key = bytes.fromhex(signing_key)
            except ValueError:
                raise ConfigError("--signing-key: not a hex string") from None
            if len(key) != 32:
                raise ConfigError(f"--signing-key: {len(key)} bytes, need 32 (64 hex digits)")
            signing = SigningConfig(key, link_id=0, accept_unsigned=accept_unsigned)
        for problem in vehicle.ap.params.load_errors:
            typer.echo(f"vehicle-mock: parameter file: {problem}", err=True)
    except ConfigError as exc:
        typer.echo(f"vehicle-mock: {exc}", err=True)
        raise typer.Exit(2) from None
    try:
        asyncio.run(
            _serve(vehicle, links, speedup, lockstep, tlog, stats_json, duration, quiet, signing)
        )
    except ValueError as exc:  # a bad --link URL
        typer.echo(f"vehicle-mock: {exc}", err=True)
        raise typer.Exit(2) from None
    except OSError as exc:
        typer.echo(f"vehicle-mock: cannot open a link: {exc}", err=True)
        raise typer.Exit(1) from None


async def _serve(
    vehicle: MockVehicle,
    links: list[LinkSettings],
    speedup: float,
    lockstep: bool,
    tlog: Path | None,
    stats_json: Path | None,
    duration: float | None,
    quiet: bool,
    signing: SigningConfig | None,
) -> None:
    runner = VehicleRunner(
        vehicle, speedup=speedup, lockstep=lockstep, tlog_path=tlog, signing=signing
    )
    # compiled before the links open: a client must not meet a stalled first tick
    warm_up_s = runner.warm_up()
    if not quiet:
        typer.echo(
            f"vehicle-mock: kernels compiled (or loaded from cache) in {warm_up_s:.2f} s", err=True
        )
    await runner.open_links(links)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, runner.stop)
    if not quiet:
        names = ", ".join(f"{s.url} ({s.mode})" for s in links)
        typer.echo(
            f"vehicle-mock: {vehicle.kind} sysid {vehicle.sysid} "
            f"{'lockstep' if lockstep else f'x{speedup:g}'}; links: {names}",
            err=True,
        )
        sys.stderr.flush()
    try:
        await runner.run(duration)
    finally:
        if stats_json is not None:
            runner.write_stats(stats_json)
        await runner.close()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
