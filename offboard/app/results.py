"""How a flight is asked for and how it ended (what ``offboard`` exits with)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.app.supervisor import Outcome

RECORD_INCOMPLETE_EXIT_CODE = 6


@dataclass
class FlightOptions:
    connect_url: str | None = None
    clock: str | None = None  # "wall" | "vehicle"; None: the profile's
    dry_run: bool = False
    record_dir: Path | None = None
    console: bool | None = None
    controller: str | None = None  # override the profile's
    install_signal_handlers: bool = True
    # without a timerfd (not Linux): the last stretch before each wall-clock deadline
    # slept by the OS timer rather than by asyncio (which wakes up to 1 ms late)
    fine_s: float = 0.0015
    # --clock vehicle: how long (wall) without a fresh position counts as lost; longer
    # than the wall timeout because a loaded simulator may run slower than real time
    vehicle_clock_wall_timeout_s: float = 1.0
    # a field flight's record whose tank ran dry: fly the lines it left (after a refill)
    resume: Path | None = None
    # this start follows a crash (offboard.app.service_state): why, for the record and the
    # ground station; such a flight takes over only on the pilot's fresh engage
    restarted: str | None = None


@dataclass
class FlightResult:
    outcome: Outcome
    reason: str
    record_dir: Path | None
    summary: dict[str, Any] = field(default_factory=dict)
    record_problems: list[str] = field(default_factory=list)  # what of the record is missing

    @property
    def exit_code(self) -> int:
        """The outcome's code; a flight that went well but lost part of its record: 6."""
        code = self.outcome.exit_code
        if code == 0 and self.record_problems:
            return RECORD_INCOMPLETE_EXIT_CODE
        return code
