"""The signals that end an operator's session: each one hands the vehicle back and
closes the record, and the handlers stay until the record is written."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Callable, Iterator

STOP_SIGNALS = tuple(
    getattr(signal, name)
    for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
    if hasattr(signal, name)
)


@contextlib.contextmanager
def stop_signals(handler: Callable[[signal.Signals], None], enabled: bool) -> Iterator[None]:
    """``handler(sig)`` on each stop signal inside the block (nothing when not ``enabled``,
    or where the loop cannot take handlers)."""
    loop = asyncio.get_running_loop()
    installed: list[signal.Signals] = []
    if enabled:
        for sig in STOP_SIGNALS:
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, handler, sig)
                installed.append(sig)
    try:
        yield
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
