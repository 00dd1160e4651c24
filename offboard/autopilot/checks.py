"""What preparing a vehicle for attitude offboard found: one :class:`Check` per
parameter or capability, gathered in a :class:`PrepareReport`; a vehicle that
cannot be flown safely raises :class:`PreflightRefused`."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

logger = logging.getLogger(__name__)


class PreflightRefused(RuntimeError):
    """The vehicle is not configured so that flying it would be safe."""


@dataclass
class Check:
    name: str
    ok: bool
    detail: str
    fatal: bool = True


@dataclass
class PrepareReport:
    checks: list[Check] = field(default_factory=list)

    def add(self, name: str, ok: bool, detail: str, fatal: bool = True) -> None:
        self.checks.append(Check(name, ok, detail, fatal))
        (logger.info if ok else logger.warning)(
            "check %s: %s (%s)", name, "ok" if ok else "FAIL", detail
        )

    @property
    def refused(self) -> list[Check]:
        return [c for c in self.checks if not c.ok and c.fatal]
