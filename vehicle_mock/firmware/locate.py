"""Where the real SITL firmware lives, and whether it is safe to start it here.

Both SITL builds bind 0.0.0.0, so they are only ever started inside a private
network namespace (``unshare -n``, loopback up). The firmware is found, in
order, from an explicit directory, an environment variable, or the
``shared/sitl`` folder next to the repository (a developer machine's layout).
"""

from __future__ import annotations

import os
import shlex
import shutil
import socket
import sys
from dataclasses import dataclass
from pathlib import Path

from offboard.configuration import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]
ENV_VARS = {"px4": "SPRAYER_PX4_SITL", "ardupilot": "SPRAYER_ARDUPILOT_SITL"}
# relative to each candidate sitl/ folder
DEFAULT_DIRS = {"px4": "px4-v1.16.0", "ardupilot": "arducopter-4.7-dev"}
# what each build must hold, relative to its directory
REQUIRED = {
    "px4": ("bin/px4", "etc/init.d-posix/rcS"),
    "ardupilot": ("bin/arducopter", "defaults/copter.parm"),
}


@dataclass(frozen=True)
class Firmware:
    """One SITL build on disk."""

    autopilot: str
    root: Path

    @property
    def binary(self) -> Path:
        return self.root / REQUIRED[self.autopilot][0]

    @property
    def px4_etc(self) -> Path:
        return self.root / "etc"

    @property
    def ardupilot_defaults(self) -> Path:
        return self.root / "defaults" / "copter.parm"


def _problem(autopilot: str, root: Path) -> str | None:
    for relative in REQUIRED[autopilot]:
        path = root / relative
        if not path.exists():
            return f"{path} is missing"
    if not os.access(root / REQUIRED[autopilot][0], os.X_OK):
        return f"{root / REQUIRED[autopilot][0]} is not executable"
    return None


def _candidates(autopilot: str, explicit: str | Path | None) -> list[tuple[str, Path]]:
    if explicit is not None:
        return [("--firmware", Path(explicit))]
    env = os.environ.get(ENV_VARS[autopilot])
    if env:
        return [(ENV_VARS[autopilot], Path(env))]
    shared = REPO_ROOT.parent / "shared" / "sitl" / DEFAULT_DIRS[autopilot]
    return [("../shared/sitl", shared)]


def find_firmware(autopilot: str, explicit: str | Path | None = None) -> Firmware:
    """The build for ``autopilot`` (``px4`` or ``ardupilot``); ConfigError names what is
    missing and where it was looked for.

    ``explicit`` may be the build itself or a ``sitl/`` folder holding the default
    build directory name.
    """
    if autopilot not in REQUIRED:
        raise ConfigError(f"autopilot: expected px4 or ardupilot, got {autopilot!r}")
    problems = []
    for source, root in _candidates(autopilot, explicit):
        for candidate in (root, root / DEFAULT_DIRS[autopilot]):
            problem = _problem(autopilot, candidate)
            if problem is None:
                return Firmware(autopilot, candidate.resolve())
        problems.append(f"{source}: {_problem(autopilot, root)}")
    raise ConfigError(
        f"no {autopilot} SITL firmware found ({'; '.join(problems)}); set "
        f"{ENV_VARS[autopilot]} or pass --firmware DIR (docs/firmware.md says how to build it)"
    )


def firmware_missing_reason(autopilot: str) -> str | None:
    """None when the firmware is found; otherwise why not (for a test skip)."""
    try:
        find_firmware(autopilot)
    except ConfigError as exc:
        return str(exc)
    return None


def network_interfaces() -> list[str]:
    """Interfaces of this process's network namespace (/proc/net/dev is per namespace,
    unlike /sys/class/net when sysfs was mounted outside it)."""
    with open("/proc/net/dev", encoding="ascii") as handle:
        lines = handle.read().splitlines()[2:]
    return [line.split(":", 1)[0].strip() for line in lines if ":" in line]


def isolated_network() -> bool:
    """True inside a private network namespace holding nothing but loopback, which is up."""
    try:
        names = network_interfaces()
    except OSError:
        return False
    if names != ["lo"]:
        return False
    # loopback down: 127.0.0.1 cannot be bound
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", 0))
        except OSError:
            return False
    return True


def reexec_in_private_network(program: str) -> None:
    """Run this script again inside ``unshare -n`` with loopback up, unless it already is
    in a private network (the SITL firmware binds 0.0.0.0); exit with a line naming
    ``program`` where that is not possible."""
    if isolated_network() or os.environ.get("SPRAYER_FIRMWARE_NETNS") == "1":
        return
    unshare = shutil.which("unshare")
    if os.geteuid() != 0 or unshare is None:
        sys.exit(
            f"{program}: the SITL firmware binds 0.0.0.0; run as root (the script then "
            "enters 'unshare -n' itself) or inside a private network namespace"
        )
    argv = shlex.join([sys.executable, *sys.argv])
    os.environ["SPRAYER_FIRMWARE_NETNS"] = "1"
    os.execv(unshare, [unshare, "-n", "sh", "-c", f"ip link set lo up && exec {argv}"])


def isolation_missing_reason() -> str | None:
    if isolated_network():
        return None
    try:
        names = ", ".join(network_interfaces())
    except OSError as exc:
        names = f"unreadable ({exc})"
    return (
        "real SITL firmware binds 0.0.0.0: run inside a private network namespace "
        f"(unshare -n, then ip link set lo up); this one has interfaces: {names}"
    )


def require_isolated_network() -> None:
    """Raise ConfigError unless it is safe to start firmware here."""
    reason = isolation_missing_reason()
    if reason is not None:
        raise ConfigError(reason)
