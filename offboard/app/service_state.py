"""Knowing that this start follows a crash: a marker file in the service's state folder.

``begin()`` writes ``running`` (pid, start time, profile) into the folder and returns
what a previous marker said, if one was left: only an orderly end (``end()``, whatever
the flight's outcome) removes it, so a marker found at start means the previous run was
killed, crashed or raised. Under systemd the folder is ``RuntimeDirectory=`` with
``RuntimeDirectoryPreserve=restart`` (deploy/offboard.service): kept across the
service's restarts, emptied by a stop or a reboot. A restarted ``offboard`` comes back
idle: it needs the pilot's engage again ([engage]; a switch left on must be cycled),
and says that it was restarted, on the console, in the record and to the ground station.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

MARKER = "running"


@dataclass(frozen=True)
class PreviousRun:
    pid: int
    started_utc: str
    profile: str

    def describe(self) -> str:
        return (
            f"restarted: the previous run (pid {self.pid}, started {self.started_utc}, "
            f"profile {self.profile}) did not end in order (crashed or killed)"
        )


class ServiceState:
    """The marker in ``directory`` (see the module docstring)."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.path = directory / MARKER

    def begin(self, profile: str) -> PreviousRun | None:
        """Write this run's marker; the previous run's, if it left one."""
        previous = self._read()
        self.directory.mkdir(parents=True, exist_ok=True)
        started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        text = json.dumps({"pid": os.getpid(), "started_utc": started, "profile": profile})
        partial = self.path.with_name(MARKER + ".new")
        partial.write_text(text + "\n")
        os.replace(partial, self.path)
        return previous

    def end(self) -> None:
        """An orderly end: the next start is not one after a crash."""
        self.path.unlink(missing_ok=True)

    def _read(self) -> PreviousRun | None:
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except OSError:
            return PreviousRun(0, "?", "?")
        try:
            data = json.loads(text)
            return PreviousRun(int(data["pid"]), str(data["started_utc"]), str(data["profile"]))
        except (ValueError, KeyError, TypeError):
            return PreviousRun(0, "?", "?")  # a torn marker is still a marker


__all__ = ["MARKER", "PreviousRun", "ServiceState"]
