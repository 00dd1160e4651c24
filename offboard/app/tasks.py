"""The flight's side tasks (mode, arming, pump, lift-off, the watchdog): spawned so that
a slow COMMAND_ACK never pauses the setpoint stream, and drained before the link closes."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Coroutine
from typing import Any

DRAIN_PATIENCE_S = 2.0


class SideTasks:
    def __init__(self) -> None:
        self._tasks: set[asyncio.Task[Any]] = set()

    def spawn(self, coro: Coroutine[Any, Any, Any]) -> asyncio.Task[Any]:
        task = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def drain(self, patience_s: float = DRAIN_PATIENCE_S) -> None:
        """Let each unfinished task end (a pump-off, a hand-back) for up to ``patience_s``."""
        for task in list(self._tasks):
            if not task.done():
                with contextlib.suppress(TimeoutError, asyncio.CancelledError, Exception):
                    await asyncio.wait_for(asyncio.shield(task), patience_s)
