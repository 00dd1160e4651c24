"""Warnings that cannot flood the log: the first at once, then at most one per interval."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable


class ThrottledWarning:
    """``warn(msg, *args)``: logs at most once per ``interval_s``, counting what it held back."""

    def __init__(
        self,
        logger: logging.Logger,
        interval_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self.clock = clock
        self.suppressed = 0
        self.emitted = 0
        self._last_s: float | None = None

    def warn(self, msg: str, *args: object) -> bool:
        """True if this one was logged."""
        now = self.clock()
        last = self._last_s
        if last is not None and now - last < self.interval_s:
            self.suppressed += 1
            return False
        if self.suppressed and last is not None:
            msg = f"{msg} (and {self.suppressed} more like it in {now - last:.0f} s)"
            self.suppressed = 0
        self._last_s = now
        self.emitted += 1
        self.logger.warning(msg, *args)
        return True
