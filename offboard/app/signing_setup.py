"""``offboard signing``: make the link's signing key, set it on the autopilot, check
that both ends sign.

1. The key: 32 random bytes written as 64 hex characters to ``--key-file``, created
   with mode 0600 (readable by the ``offboard`` user only); an existing file is never
   replaced without ``--force`` (``--keep`` uses it as it is).
2. With ``--connect``: the autopilot is heard (unsigned), must be ArduPilot (PX4 v1.16
   has no signing; field guide section 1 says what protects its link) and disarmed
   (ArduPilot ignores SETUP_SIGNING while armed); SETUP_SIGNING sends the key.
3. Our end then signs and accepts only signed frames: a HEARTBEAT from the autopilot
   proves that it signs with the key, and its COMMAND_ACK to our signed request that it
   accepts what we sign.

Exit codes: 0 the key is set and both ends sign (or, without ``--connect``, the key
was written), 2 a bad argument or a key file that exists, 3 refused (no autopilot,
PX4, armed, it does not sign or does not answer signed).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.configuration import ConfigError
from offboard.mavlink import MavlinkEndpoint, SigningConfig, signing_timestamp_now
from offboard.mavlink import mavlink_dialect as mav

KEY_BYTES = 32
# a request every ArduPilot answers (COMMAND_ACK): answered, our signed frames are taken
PROOF_REQUEST = "MAV_CMD_REQUEST_MESSAGE AUTOPILOT_VERSION"

signing_app = typer.Typer(add_completion=False, help=__doc__, pretty_exceptions_enable=False)


class SigningRefused(Exception):
    """The autopilot cannot, or did not, take the key (exit 3)."""


def write_key(path: Path, *, force: bool = False) -> bytes:
    """A new key in ``path`` (mode 0600); ``FileExistsError`` if it exists and not ``force``."""
    key = secrets.token_bytes(KEY_BYTES)
    path.parent.mkdir(parents=True, exist_ok=True)
    target = path.with_name(path.name + ".new") if force else path
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    if force:
        with contextlib.suppress(FileNotFoundError):
            target.unlink()
    fd = os.open(target, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, (key.hex() + "\n").encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    if force:
        os.replace(target, path)
    return key


def read_key(path: Path) -> bytes:
    """The key in ``path`` (64 hex characters); ``ConfigError`` naming what is wrong."""
    try:
        key = bytes.fromhex(path.read_text().strip())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if len(key) != KEY_BYTES:
        raise ConfigError(f"{path}: {len(key)} bytes, a key is 64 hex characters (32 bytes)")
    return key


@dataclass(frozen=True)
class SigningResult:
    autopilot_system: int
    proof: str  # what showed that both ends sign


async def set_key_on_autopilot(
    url: str,
    key: bytes,
    *,
    source_system: int = 1,
    source_component: int = 191,
    link_id: int = 0,
    timeout_s: float = 10.0,
) -> SigningResult:
    """SETUP_SIGNING to the first autopilot on ``url``, then both ends checked signed."""
    # imported here: the link layer pulls in what the key-writing path does not need
    from offboard.autopilot.link import CommandResult, VehicleLink
    from offboard.autopilot.telemetry import MAV_AUTOPILOT_PX4

    endpoint = await MavlinkEndpoint.open(
        url, source_system=source_system, source_component=source_component
    )
    link = VehicleLink(endpoint, TelemetryDecoder(), command_timeout_s=1.0, command_retries=3)
    link.start_heartbeat()
    try:
        try:
            await asyncio.wait_for(link.autopilot_heartbeat.wait(), timeout_s)
        except TimeoutError:
            raise SigningRefused(
                f"no autopilot HEARTBEAT on {url} within {timeout_s:g} s"
            ) from None
        hb = link.heartbeat
        assert hb is not None and link.target_system is not None
        if hb.autopilot == MAV_AUTOPILOT_PX4:
            raise SigningRefused(
                "PX4 does not sign (v1.16 has no MAVLink signing): keep signing off and "
                "protect the link by the cable (docs/field-guide.md section 1)"
            )
        if hb.armed:
            raise SigningRefused(
                "the vehicle is armed: ArduPilot ignores SETUP_SIGNING while armed"
            )
        setup = mav.MAVLink_setup_signing_message(
            link.target_system, link.target_component, list(key), signing_timestamp_now()
        )
        for _ in range(2):  # no answer is defined for it: twice, for a lossy link
            link.send(setup)
            await asyncio.sleep(0.1)
        endpoint.set_signing(SigningConfig(key, link_id=link_id, accept_unsigned=False))
        link.autopilot_heartbeat.clear()
        try:
            await asyncio.wait_for(link.autopilot_heartbeat.wait(), timeout_s)
        except TimeoutError:
            dropped = endpoint.stats.unsigned_rejected.get(link.target_system, 0)
            bad = endpoint.stats.bad_signature
            raise SigningRefused(
                f"the autopilot does not sign with the new key: no signed HEARTBEAT within "
                f"{timeout_s:g} s ({dropped} unsigned frames, {bad} with a wrong signature)"
            ) from None
        answer = await link.command(
            mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        )
        if answer is CommandResult.TIMEOUT:
            raise SigningRefused(
                f"the autopilot signs but does not answer our signed {PROOF_REQUEST}"
            )
        return SigningResult(
            link.target_system,
            f"a signed HEARTBEAT came back and our signed {PROOF_REQUEST} was answered "
            f"({answer.value})",
        )
    finally:
        await link.stop()
        await endpoint.close()


@signing_app.command()
def signing(
    key_file: Annotated[
        Path, typer.Option("--key-file", help="where the key is written (64 hex characters)")
    ],
    connect: Annotated[
        str | None, typer.Option(help="the autopilot's link; without it only the key is made")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="replace an existing key file")] = False,
    keep: Annotated[bool, typer.Option("--keep", help="use the key already in --key-file")] = False,
    source_system: Annotated[int, typer.Option(min=1, max=254)] = 1,
    source_component: Annotated[int, typer.Option(min=1, max=255)] = 191,
    link_id: Annotated[int, typer.Option(min=0, max=255)] = 0,
    timeout_s: Annotated[float, typer.Option("--timeout", min=0.5, max=120.0)] = 10.0,
) -> None:
    """Make the signing key (mode 0600), set it on an ArduPilot, check both ends sign."""
    if force and keep:
        typer.echo("offboard: signing: --force and --keep contradict each other", err=True)
        raise typer.Exit(2)
    try:
        if keep:
            key = read_key(key_file)
            typer.echo(f"offboard: signing key from {key_file}")
        else:
            key = write_key(key_file, force=force)
            typer.echo(f"offboard: signing key written to {key_file} (mode 0600)")
    except FileExistsError:
        typer.echo(
            f"offboard: signing: {key_file} exists; --force replaces it (the autopilot "
            "then needs the new one), --keep uses it",
            err=True,
        )
        raise typer.Exit(2) from None
    except (ConfigError, OSError) as exc:
        typer.echo(f"offboard: signing: {exc}", err=True)
        raise typer.Exit(2) from None
    if connect is None:
        typer.echo("offboard: not sent to an autopilot (no --connect)")
        return
    try:
        result = asyncio.run(
            set_key_on_autopilot(
                connect,
                key,
                source_system=source_system,
                source_component=source_component,
                link_id=link_id,
                timeout_s=timeout_s,
            )
        )
    except SigningRefused as exc:
        typer.echo(f"offboard: signing refused: {exc}", err=True)
        raise typer.Exit(3) from None
    except (OSError, ValueError) as exc:
        typer.echo(f"offboard: signing: link: {exc}", err=True)
        raise typer.Exit(3) from None
    typer.echo(
        f"offboard: signing key set on ArduPilot system {result.autopilot_system}; "
        f"both ends sign: {result.proof}"
    )
    typer.echo(
        "offboard: in the profile: [connection.signing] enabled = true, "
        f'key_file = "{key_file}", accept_unsigned = false'
    )


__all__ = [
    "SigningRefused",
    "SigningResult",
    "read_key",
    "set_key_on_autopilot",
    "signing_app",
    "write_key",
]
