"""A file system that fills up: file openers whose files fail after a byte budget."""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Any


class FullDisk:
    """``opener(path, mode)`` for the record; the files named in ``fail`` fill up."""

    def __init__(self, budget_bytes: int, fail: tuple[str, ...] = ("flight.csv",)) -> None:
        self.budget_bytes = budget_bytes
        self.fail = fail
        self.errors = 0

    def __call__(self, path: Path, mode: str) -> Any:
        handle = path.open(mode, newline="") if "b" not in mode else path.open(mode)
        if path.name not in self.fail:
            return handle
        return _FillingFile(handle, self)


class _FillingFile:
    def __init__(self, inner: Any, disk: FullDisk) -> None:
        self._inner = inner
        self._disk = disk
        self._written = 0

    def write(self, data: Any) -> int:
        if self._written + len(data) > self._disk.budget_bytes:
            self._disk.errors += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._written += len(data)
        return self._inner.write(data)

    def __enter__(self) -> _FillingFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)
