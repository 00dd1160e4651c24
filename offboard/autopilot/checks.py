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
    """The checks, and which failures refuse: a fatal one always; on a field profile
    (``findings_refuse``) every failure but those ``waived`` by name."""

    checks: list[Check] = field(default_factory=list)
    findings_refuse: bool = False
    waived: frozenset[str] = frozenset()

    def add(self, name: str, ok: bool, detail: str, fatal: bool = True) -> None:
        self.checks.append(Check(name, ok, detail, fatal))
        (logger.info if ok else logger.warning)(
            "check %s: %s (%s)", name, "ok" if ok else "FAIL", detail
        )

    def refuses(self, check: Check) -> bool:
        if check.ok:
            return False
        return check.fatal or (self.findings_refuse and check.name not in self.waived)

    @property
    def refused(self) -> list[Check]:
        return [c for c in self.checks if self.refuses(c)]

    @property
    def findings(self) -> list[Check]:
        """Failed checks the flight goes on with (waived ones, on a field profile)."""
        return [c for c in self.checks if not c.ok and not self.refuses(c)]

    def verdict(self) -> str:
        """One line: all passed, or passed with which findings (never hides a FAIL)."""
        if self.refused:
            return "refused: " + "; ".join(f"{c.name}: {c.detail}" for c in self.refused)
        findings = self.findings
        if not findings:
            return "all checks passed"
        kind = "waived finding" if self.findings_refuse else "finding"
        plural = "s" if len(findings) > 1 else ""
        listed = "; ".join(f"{c.name}: {c.detail}" for c in findings)
        return f"checks passed with {len(findings)} {kind}{plural}: {listed}"
